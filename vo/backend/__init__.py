"""Back end of the VO: pose from 2D-3D matches, keyframes, sliding-window bundle adjustment.

``camera``: the rectified stereo camera model (``StereoCamera`` from ``ba``) and vectorised
projection / triangulation. ``pnp``: PnP RANSAC + motion-only refinement per frame. ``window``:
landmarks, keyframes, the sliding window and its culling. ``ba``: the optimiser
(``bundle_adjust``, ``refine_pose``; see docs/optimiser.md).
"""

"""Visual odometry (stereo optical flow, mono + LIDAR, descriptor baseline) and trajectory evaluation.

Importing ``vo`` never imports OpenGL; heavy optional parts are imported lazily where used.
"""

__version__ = "0.1.0"

"""Estimators beside the stereo one (``vo.pipeline``), each its own per-frame state machine.

``vo.estimators.mono_lidar``: one camera + LIDAR with the aged feature set (``--mode mono_lidar``).
They share the front end (``vo.frontend``), the geometry and the optimiser (``vo.backend``) and write
the same outputs through ``vo.pipeline.write_outputs``.
"""

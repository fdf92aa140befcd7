"""Camera and LIDAR mounts: sensor poses, calibration, and the OpenCV <-> OpenGL camera flip.

Frames (CONTRACT.md): camera OpenCV (x right, y down, z forward), pyrender's camera OpenGL (x right,
y up, z backward), LIDAR KITTI Velodyne (x forward, y left, z up). ``T_a_b`` maps points from b to a.

The OpenCV -> OpenGL conversion, including pyrender's pixel-centre convention, lives here and
nowhere else: :func:`T_world_camgl_from_camcv` and :func:`pyrender_intrinsics`.
"""

from __future__ import annotations

import numpy as np

from synth.scene import CameraRig, LidarSpec
from vo.geometry import inv_T
from vo.kitti_format import Calib

T_CAMCV_CAMGL = np.diag([1.0, -1.0, -1.0, 1.0])
"""Pose of the OpenGL camera frame in the OpenCV camera frame (same origin, y and z flipped).
It is its own inverse."""


def T_world_camgl_from_camcv(T_world_camcv: np.ndarray) -> np.ndarray:
    """pyrender camera pose (OpenGL axes) of a camera whose pose is given in OpenCV axes.

    ``T_world_camcv``: (4, 4) or (n, 4, 4). ``p_world = T_world_camgl @ p_camgl`` with
    ``p_camgl = diag(1, -1, -1) p_camcv``.
    """
    return np.asarray(T_world_camcv, dtype=float) @ T_CAMCV_CAMGL


def pyrender_intrinsics(rig: CameraRig, supersample: int = 1) -> tuple[float, float, float, float]:
    """``(fx, fy, cx, cy)`` to give ``pyrender.IntrinsicsCamera`` so that a point projects to the
    OpenCV pixel ``K @ p`` (pixel (0, 0) is the *centre* of the top-left pixel).

    pyrender's projection maps ``u = fx x / z + cx`` to OpenGL window coordinates, whose pixel
    centres sit at ``i + 0.5``; OpenCV's pixel centres sit at ``i``. So the principal point moves by
    half a pixel in both axes (tested in tests/test_render.py with rendered markers and depth).

    ``supersample`` n: the intrinsics of an image n times larger in each axis whose n x n blocks
    tile the pixels, every window coordinate scaled by n (OpenCV's u = fx x / z + cx is at n (u + 0.5)
    there); with n odd the centre of block i's middle sample is pixel i's centre.
    """
    n = float(supersample)
    return n * rig.fx_px, n * rig.fy_px, n * (rig.cx_px + 0.5), n * (rig.cy_px + 0.5)


def camera_poses(rig: CameraRig, T_world_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(T_world_cam0, T_world_cam1)`` in OpenCV axes for body poses (4, 4) or (n, 4, 4).

    Camera 1 is camera 0 moved ``baseline_m`` along camera 0's +x axis.
    """
    T_world_cam0 = np.asarray(T_world_body, dtype=float) @ rig.T_body_cam0
    return T_world_cam0, T_world_cam0 @ rig.T_cam0_cam1


def lidar_pose(lidar: LidarSpec, T_world_body: np.ndarray) -> np.ndarray:
    """``T_world_lidar`` for body poses (4, 4) or (n, 4, 4)."""
    return np.asarray(T_world_body, dtype=float) @ lidar.T_body_lidar


def T_cam0_lidar(rig: CameraRig, lidar: LidarSpec) -> np.ndarray:
    """The calib.txt ``Tr``: LIDAR -> camera 0, ``inv(T_body_cam0) @ T_body_lidar``."""
    return inv_T(rig.T_body_cam0) @ lidar.T_body_lidar


def projection_matrices(rig: CameraRig) -> tuple[np.ndarray, np.ndarray]:
    """``(P0, P1)`` of the rectified pair: ``P0 = K [I | 0]``, ``P1 = K [I | (-baseline, 0, 0)]``,
    so ``P1[0, 3] = -fx * baseline_m``."""
    K = rig.K
    P0 = np.zeros((3, 4))
    P0[:, :3] = K
    P1 = P0.copy()
    P1[0, 3] = -rig.fx_px * rig.baseline_m
    return P0, P1


def build_calib(rig: CameraRig, lidar: LidarSpec | None) -> Calib:
    """Calibration written to calib.txt. The rig is a gray pair only, so ``P2 = P0`` and ``P3 = P1``
    (KITTI's P2/P3 are the colour cameras). ``Tr`` is present when the scene has a LIDAR."""
    P0, P1 = projection_matrices(rig)
    Tr = None if lidar is None else T_cam0_lidar(rig, lidar)
    return Calib(P0=P0, P1=P1, P2=P0.copy(), P3=P1.copy(), T_c0_lidar=Tr)


def ground_truth_poses(T_world_cam0: np.ndarray) -> np.ndarray:
    """Trajectory ``T_c0_ci = inv(T_world_cam0[0]) @ T_world_cam0[i]`` (first pose the identity)."""
    T_world_cam0 = np.asarray(T_world_cam0, dtype=float)
    out = inv_T(T_world_cam0[0]) @ T_world_cam0
    out[0] = np.eye(4)
    return out

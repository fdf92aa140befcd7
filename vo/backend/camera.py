"""The rectified stereo camera model shared by the front end, PnP and bundle adjustment.

``StereoCamera`` is defined by the optimiser module (``vo.backend.ba``); this module re-exports it and
adds the projection helpers the front end needs (vectorised, no per-point Python).
"""

from __future__ import annotations

import numpy as np

from vo.backend.ba import StereoCamera

__all__ = ["StereoCamera", "camera_matrix", "project", "rig_camera", "stereo_camera", "triangulate_rectified"]


def stereo_camera(fx: float, fy: float, cx: float, cy: float, baseline_m: float,
                  right_cx_shift_px: float = 0.0) -> StereoCamera:
    return StereoCamera(fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy), baseline_m=float(baseline_m),
                        right_cx_shift_px=float(right_cx_shift_px))


def rig_camera(calib) -> StereoCamera:
    """The rectified stereo camera of a KITTI calibration (``vo.kitti_format.Calib`` with P1): P0's
    intrinsics, the baseline from ``P1[0, 3]`` and the right principal point's shift ``P1[0, 2] -
    P0[0, 2]`` (``StereoCamera.right_cx_shift_px``; 0 within ``vo.dataset.RECTIFIED_TOL`` of P0's
    scale, the tolerance ``check_rectified`` gives the rest of P1: the digits a calib.txt prints)."""
    from vo.dataset import RECTIFIED_TOL

    P0, P1 = calib.P0, calib.P1
    shift = float(P1[0, 2] - P0[0, 2])
    if abs(shift) <= RECTIFIED_TOL * max(1.0, float(np.abs(P0).max())):
        shift = 0.0
    return stereo_camera(P0[0, 0], P0[1, 1], P0[0, 2], P0[1, 2], calib.baseline_m, shift)


def camera_matrix(cam: StereoCamera) -> np.ndarray:
    """3x3 intrinsic matrix K of the left (and right) camera."""
    return np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])


def project(cam: StereoCamera, points_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project (n, 3) camera-frame points: left pixels (n, 2) and right-image u (n,).

    Points with z <= 0 get NaN.
    """
    p = np.asarray(points_c, dtype=float)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_z = np.where(z > 0, 1.0 / z, np.nan)
    u = cam.fx * p[:, 0] * inv_z + cam.cx
    v = cam.fy * p[:, 1] * inv_z + cam.cy
    u_right = u - cam.fx * cam.baseline_m * inv_z
    return np.stack([u, v], axis=1), u_right


def triangulate_rectified(cam: StereoCamera, uv_left: np.ndarray, u_right: np.ndarray) -> np.ndarray:
    """Camera-frame points (n, 3) from left pixels (n, 2) and right-image u (n,) of a rectified pair.

    ``z = fx * b / (u_left - u_right)``; a non-positive disparity gives NaN.
    """
    uv = np.asarray(uv_left, dtype=float)
    d = uv[:, 0] - np.asarray(u_right, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(d > 0, cam.fx * cam.baseline_m / d, np.nan)
    x = (uv[:, 0] - cam.cx) * z / cam.fx
    y = (uv[:, 1] - cam.cy) * z / cam.fy
    return np.stack([x, y, z], axis=1)

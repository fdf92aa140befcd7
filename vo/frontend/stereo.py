"""Left -> right matching in a rectified stereo pair by Lucas-Kanade, and triangulation.

In a rectified pair a point's right image lies on the same row, to the left: the match is accepted
when the forward-backward check passes, ``|v_right - v_left| <= epipolar_max_dy_px``, the disparity
``u_left - u_right >= min_disparity_px`` and the triangulated depth lies in
``[min_depth_m, max_depth_m]``.
"""

from __future__ import annotations

import numpy as np

from vo.backend.camera import StereoCamera, triangulate_rectified
from vo.config import FrontendConfig, StereoConfig
from vo.frontend.track import Pyramid, track_points


def disparity_bounds_px(cam: StereoCamera, cfg: StereoConfig) -> tuple[float, float]:
    """Disparities accepted by the depth limits and ``min_disparity_px``: (low, high)."""
    fb = cam.fx * cam.baseline_m
    return max(cfg.min_disparity_px, fb / cfg.max_depth_m), fb / cfg.min_depth_m


def check_stereo(
    uv_left: np.ndarray, uv_right: np.ndarray, cam: StereoCamera, cfg: StereoConfig
) -> np.ndarray:
    """Mask of matches that satisfy the rectified epipolar, disparity and depth constraints."""
    d = uv_left[:, 0] - uv_right[:, 0]
    lo, hi = disparity_bounds_px(cam, cfg)
    return (np.abs(uv_right[:, 1] - uv_left[:, 1]) <= cfg.epipolar_max_dy_px) & (d >= lo) & (d <= hi)


def match_stereo_lk(
    left: Pyramid,
    right: Pyramid,
    uv_left: np.ndarray,
    cam: StereoCamera,
    fcfg: FrontendConfig,
    scfg: StereoConfig,
    disparity_guess_px: np.ndarray | None = None,
) -> np.ndarray:
    """Right-image u (n,) of each left point ``uv_left`` (n, 2); NaN where no valid match.

    ``disparity_guess_px`` (n,): expected disparities (e.g. from a landmark's depth), NaN for none.
    """
    uv_left = np.asarray(uv_left, dtype=np.float32).reshape(-1, 2)
    u_right = np.full(uv_left.shape[0], np.nan)
    if uv_left.shape[0] == 0:
        return u_right
    guess = uv_left.copy()
    if disparity_guess_px is not None:
        dg = np.asarray(disparity_guess_px, dtype=np.float32)
        guess[:, 0] -= np.where(np.isfinite(dg), dg, 0.0)
    uv_right, ok = track_points(left, right, uv_left, fcfg, guess)
    ok &= check_stereo(uv_left, uv_right, cam, scfg)
    u_right[ok] = uv_right[ok, 0]
    return u_right


def triangulate(cam: StereoCamera, uv_left: np.ndarray, u_right: np.ndarray) -> np.ndarray:
    """Camera-frame points (n, 3) of stereo matches; rows without a match (NaN) are NaN."""
    return triangulate_rectified(cam, uv_left, u_right)

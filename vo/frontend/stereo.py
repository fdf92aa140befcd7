"""Left -> right matching in a rectified stereo pair (Lucas-Kanade; SAD sub-pixel for descriptors).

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
    Points with a guess are tracked on ``fcfg.stereo_guess_pyramid_levels`` pyramid levels, the
    others (new corners, whose disparity may be anything) on ``fcfg.pyramid_levels``.
    """
    uv_left = np.asarray(uv_left, dtype=np.float32).reshape(-1, 2)
    u_right = np.full(uv_left.shape[0], np.nan)
    if uv_left.shape[0] == 0:
        return u_right
    guess = uv_left.copy()
    guessed = np.zeros(uv_left.shape[0], bool)
    if disparity_guess_px is not None:
        dg = np.asarray(disparity_guess_px, dtype=np.float32)
        guessed = np.isfinite(dg)
        guess[:, 0] -= np.where(guessed, dg, 0.0)
    uv_right = np.empty_like(uv_left)
    ok = np.zeros(uv_left.shape[0], bool)
    levels = min(fcfg.pyramid_levels, fcfg.stereo_guess_pyramid_levels)
    for sel, n_levels in ((guessed, levels), (~guessed, fcfg.pyramid_levels)):
        if sel.any():
            uv_right[sel], ok[sel] = track_points(
                left, right, uv_left[sel], fcfg, guess[sel], fcfg.lk_photometric_stereo, n_levels
            )
    ok &= check_stereo(uv_left, uv_right, cam, scfg)
    u_right[ok] = uv_right[ok, 0]
    return u_right


def triangulate(cam: StereoCamera, uv_left: np.ndarray, u_right: np.ndarray) -> np.ndarray:
    """Camera-frame points (n, 3) of stereo matches; rows without a match (NaN) are NaN."""
    return triangulate_rectified(cam, uv_left, u_right)


def refine_disparity_sad(
    left: np.ndarray, right: np.ndarray, uv_left: np.ndarray, u_right: np.ndarray,
    half_px: int = 5, search_px: int = 2,
) -> np.ndarray:
    """Sub-pixel right-image u of stereo matches by patch correlation along the row, as ORB-SLAM does.

    The sum of absolute differences (SAD) between the (2 half_px + 1)^2 patch around the rounded left
    point and right patches on the same row at integer offsets -search_px..search_px from the matched
    u is computed for all matches at once (no per-point Python); the sub-pixel offset comes from the
    equiangular (V-shaped) fit through the minimum and its two neighbours, which suits SAD's L1 cost
    and is nearly free of pixel-locking (a parabola fit is biased toward integers by up to 0.09 px on
    exact synthetic shifts, the V fit by < 0.01 px: tests/test_frontend_track.py). The result refers
    to the left point's sub-pixel position (the left fraction is added back). Matches whose minimum
    lies on the search border, or whose patches leave the image, are returned NaN.
    """
    n = uv_left.shape[0]
    out = np.full(n, np.nan)
    if n == 0:
        return out
    h, w = left.shape
    ul = np.rint(uv_left[:, 0]).astype(np.int64)
    vl = np.rint(uv_left[:, 1]).astype(np.int64)
    ur = np.rint(u_right).astype(np.int64)
    r = half_px + search_px + 1
    ok = (vl >= half_px) & (vl < h - half_px) & (ul >= half_px) & (ul < w - half_px)
    ok &= (ur >= r) & (ur < w - r)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return out
    k = np.arange(-half_px, half_px + 1)
    rows = vl[idx, None, None] + k[None, :, None]  # (m, p, 1)
    lp = left[rows, ul[idx, None, None] + k[None, None, :]].astype(np.int32)  # (m, p, p)
    offs = np.arange(-search_px - 1, search_px + 2)  # one extra each side for the parabola
    cols = ur[idx, None, None, None] + offs[None, :, None, None] + k[None, None, None, :]
    rp = right[rows[:, None, :, :], cols].astype(np.int32)  # (m, o, p, p)
    sad = np.abs(rp - lp[:, None]).sum(axis=(2, 3)).astype(float)  # (m, o)
    inner = sad[:, 1:-1]
    j = np.argmin(inner, axis=1) + 1
    on_border = (j == 1) | (j == sad.shape[1] - 2)
    c0 = sad[np.arange(idx.size), j - 1]
    c1 = sad[np.arange(idx.size), j]
    c2 = sad[np.arange(idx.size), j + 1]
    slope = np.maximum(c0, c2) - c1  # the steeper side of the V
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(slope > 0, 0.5 * (c0 - c2) / slope, np.nan)
    good = ~on_border & np.isfinite(delta) & (np.abs(delta) <= 0.5)
    frac = uv_left[idx[good], 0] - ul[idx[good]]
    out[idx[good]] = ur[idx[good]] + offs[j[good]] + delta[good] + frac
    return out

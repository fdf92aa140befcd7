"""Left -> right matching in a rectified stereo pair (Lucas-Kanade; SAD sub-pixel for descriptors).

In a rectified pair a point's right image lies on the same row, to the left: the match is accepted
when the forward-backward check passes, ``|v_right - v_left| <= epipolar_max_dy_px``, the disparity
``u_left - u_right >= min_disparity_px`` and the triangulated depth lies in
``[min_depth_m, max_depth_m]`` (``min_depth_for``, ``max_depth_for``: by default the rig's baseline and
60 m).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vo.backend.camera import StereoCamera, triangulate_rectified
from vo.config import FrontendConfig, StereoConfig
from vo.frontend.track import Pyramid, track_points


def min_depth_for(cam: StereoCamera, cfg: StereoConfig) -> float:
    """The nearest depth (m) a stereo match may have: ``cfg.min_depth_m`` when set, else (auto) the
    rig's baseline, as ORB-SLAM2 bounds its stereo search (a disparity of at most fx: the two rays
    meet at 45 degrees or less). A bound in metres is a guess about the data's scale: 1 m (the old
    default) is beyond the reach of a zero-disparity LK start on KITTI's rig (380 px) but a disparity
    of 50 px on a 0.11 m rig, where it threw away every point of a desk or a shelf an arm's length
    away (docs/vo_config.md, the key's row)."""
    return float(cam.baseline_m if cfg.min_depth_m is None else cfg.min_depth_m)


def max_depth_for(cam: StereoCamera, cfg: StereoConfig) -> float:
    """The farthest depth (m) a stereo match may have, and a landmark (the window culls beyond it):
    ``cfg.max_depth_m`` (default 60 m), or with ``auto`` the depth at the disparity floor,
    ``fx b / min_disparity_px`` (380 m on KITTI's rig, 50 m on a 0.11 m one). Auto is not the
    default: it halves the rotation drift on two shipped streets and doubles the error on three other
    rigs (docs/vo_config.md, "Far points")."""
    if cfg.max_depth_m is not None:
        return float(cfg.max_depth_m)
    return float(cam.fx * cam.baseline_m / cfg.min_disparity_px)


def max_stereo_depth_for(cam: StereoCamera, cfg: StereoConfig) -> float:
    """The depth (m) beyond which a point's right-image u is not used (a mono observation):
    ``cfg.max_stereo_depth_m`` (default 60 m), or with ``auto`` ``max_depth_for``: stereo wherever a
    point is triangulated."""
    if cfg.max_stereo_depth_m is not None:
        return float(cfg.max_stereo_depth_m)
    return max_depth_for(cam, cfg)


def disparity_bounds_px(cam: StereoCamera, cfg: StereoConfig) -> tuple[float, float]:
    """Disparities accepted by the depth limits and ``min_disparity_px``: (low, high)."""
    fb = cam.fx * cam.baseline_m
    lo = cfg.min_disparity_px if cfg.max_depth_m is None else max(cfg.min_disparity_px, fb / cfg.max_depth_m)
    return lo, fb / min_depth_for(cam, cfg)


def check_stereo(
    uv_left: np.ndarray, uv_right: np.ndarray, cam: StereoCamera, cfg: StereoConfig, dy_px: float = 0.0
) -> np.ndarray:
    """Mask of matches that satisfy the rectified epipolar, disparity and depth constraints; the
    epipolar one within ``cfg.epipolar_max_dy_px`` of the rig's row offset ``dy_px`` (right v - left v)."""
    d = uv_left[:, 0] - uv_right[:, 0]
    lo, hi = disparity_bounds_px(cam, cfg)
    dy = uv_right[:, 1] - uv_left[:, 1] - dy_px
    return (np.abs(dy) <= cfg.epipolar_max_dy_px) & (d >= lo) & (d <= hi)


def match_stereo_lk(
    left: Pyramid,
    right: Pyramid,
    uv_left: np.ndarray,
    cam: StereoCamera,
    fcfg: FrontendConfig,
    scfg: StereoConfig,
    disparity_guess_px: np.ndarray | None = None,
    gain: float | None = None,
    dy_px: float = 0.0,
    with_dy: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Right-image u (n,) of each left point ``uv_left`` (n, 2); NaN where no valid match.

    ``gain``: the rig's right / left brightness ratio, applied to the left image (the ``"global"``
    model with that gain, ``FlowFrontend.stereo``), instead of ``fcfg.lk_photometric_stereo``;
    without it ``"rig"`` matches as ``"none"`` (the rig's gain is the front end's running estimate).
    ``dy_px``: the rig's row offset (right v - left v of a match, 0 in a perfectly rectified pair):
    the guesses start there and the epipolar check is centred on it. ``with_dy``: also return each
    match's row offset (n,) (NaN where no valid match). The right image's principal point
    (``cam.right_cx_shift_px``) moves every guess by that shift, and the u returned (and checked) is
    the match's minus it: the right-image u of a rig whose two principal points agree.

    ``disparity_guess_px`` (n,): expected disparities (e.g. from a landmark's depth), NaN for none.
    Points with a guess are tracked on ``fcfg.stereo_guess_pyramid_levels`` pyramid levels, the
    others (new corners, whose disparity may be anything) on ``fcfg.pyramid_levels`` with the
    ``lk_window_px`` window on every level (``lk_coarse_window_px`` is for tracks that start from a
    prediction) and at most ``fcfg.stereo_new_lk_max_iters`` LK iterations per level, starting
    (``fcfg.stereo_coarse_guess``) from the disparity of a block matching at quarter resolution
    (``coarse_disparity_guess``).
    """
    uv_left = np.asarray(uv_left, dtype=np.float32).reshape(-1, 2)
    u_right = np.full(uv_left.shape[0], np.nan)
    if uv_left.shape[0] == 0:
        return (u_right, u_right.copy()) if with_dy else u_right
    shift = np.float32(cam.right_cx_shift_px)
    guess = uv_left.copy()
    guess[:, 0] += shift
    if dy_px:
        guess[:, 1] += np.float32(dy_px)
    guessed = np.zeros(uv_left.shape[0], bool)
    if disparity_guess_px is not None:
        dg = np.asarray(disparity_guess_px, dtype=np.float32)
        guessed = np.isfinite(dg)
        guess[:, 0] -= np.where(guessed, dg, 0.0)
    if fcfg.stereo_coarse_guess and not guessed.all():
        new = ~guessed
        coarse = coarse_disparity_guess(left, right, uv_left[new], disparity_bounds_px(cam, scfg)[1])
        # block matching measures u_left - u_right in the images: the shift included
        guess[new, 0] -= np.where(np.isfinite(coarse), coarse + shift, 0.0).astype(np.float32)
    uv_right = np.empty_like(uv_left)
    ok = np.zeros(uv_left.shape[0], bool)
    levels = min(fcfg.pyramid_levels, fcfg.stereo_guess_pyramid_levels)
    # new corners: the full window on every level too, for the reach that a zero start needs
    new_cfg = replace(fcfg, lk_max_iters=fcfg.stereo_new_lk_max_iters, lk_coarse_window_px=fcfg.lk_window_px)

    def epipolar(uv, fwd):  # checked on the forward match, before its backward one
        return check_stereo(uv, fwd - np.array([shift, 0.0], np.float32), cam, scfg, dy_px)

    model = fcfg.lk_photometric_stereo
    if gain is not None or model == "rig":  # "rig" without the front end's estimate: as "none"
        model = "global" if gain is not None else "none"
    for sel, n_levels, cfg in ((guessed, levels, fcfg), (~guessed, fcfg.pyramid_levels, new_cfg)):
        if sel.any():
            uv_right[sel], ok[sel] = track_points(
                left, right, uv_left[sel], cfg, guess[sel], model, n_levels, accept=epipolar, gain=gain,
            )
    u_right[ok] = uv_right[ok, 0] - shift
    if with_dy:
        dy = np.full(uv_left.shape[0], np.nan)
        dy[ok] = uv_right[ok, 1] - uv_left[ok, 1]
        return u_right, dy
    return u_right


COARSE_BLOCK_PX = 7
"""Block side (quarter-resolution px, 28 full-resolution px) of ``coarse_disparity_guess``'s matching."""

COARSE_MAX_DISPARITIES = 32
"""Disparities ``coarse_disparity_guess`` searches (quarter-resolution px: up to 128 full-resolution
px, a depth of 3 m on KITTI's rig); nearer points keep a zero guess."""


def coarse_disparity_guess(left: Pyramid, right: Pyramid, uv_left: np.ndarray,
                           max_disparity_px: float) -> np.ndarray:
    """Disparity guesses (n,) in full-resolution px for the left points ``uv_left`` (n, 2), NaN where
    there is none: OpenCV's block matching (``cv2.StereoBM``, ``COARSE_BLOCK_PX`` blocks, its
    uniqueness and texture tests) on the quarter-resolution pair, read at the nearest quarter-pixel.

    The left -> right LK of a new corner otherwise starts at a zero disparity, and its coarsest level
    (an eighth of the resolution) has to travel an eighth of the disparity: on a textured pair 10
    iterations per level matched half of the points at 61 px and almost none at 91 px
    (tests/test_frontend_track.py), the near points that fix translation best. From a guess a few
    pixels off every level converges in a few iterations. The guess only starts LK, which makes the
    match; where the block matching has no answer (too little texture, not unique, a disparity
    beyond ``max_disparity_px`` or ``COARSE_MAX_DISPARITIES``, the left border that the search
    range hides) the point starts at zero as before. About 1 ms per keyframe at 1241x376.
    """
    import cv2

    uv_left = np.asarray(uv_left, dtype=np.float64).reshape(-1, 2)
    out = np.full(uv_left.shape[0], np.nan)
    lq, rq = left.quarter, right.quarter
    h, w = lq.shape
    n_disp = 16 * int(np.ceil(min(max_disparity_px / 4.0, COARSE_MAX_DISPARITIES) / 16.0))
    n_disp = min(n_disp, 16 * ((w - COARSE_BLOCK_PX) // 16))
    if uv_left.shape[0] == 0 or n_disp < 16 or h < COARSE_BLOCK_PX:
        return out
    d = cv2.StereoBM_create(numDisparities=n_disp, blockSize=COARSE_BLOCK_PX).compute(lq, rq)
    inside = np.isfinite(uv_left).all(axis=1)
    c = np.clip(np.rint(np.where(inside, uv_left[:, 0], 0.0) / 4.0).astype(np.int64), 0, w - 1)
    r = np.clip(np.rint(np.where(inside, uv_left[:, 1], 0.0) / 4.0).astype(np.int64), 0, h - 1)
    dq = d[r, c].astype(np.float64) / 16.0  # StereoBM's fixed point; invalid: < 0
    good = inside & (dq > 0)
    out[good] = 4.0 * dq[good]
    return out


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


PAIR_HINT_MIN_MATCHES = 50
"""Matches ``stereo_pair_hint`` needs before it says anything about a pair."""


def stereo_pair_hint(left: np.ndarray, right: np.ndarray, cam: StereoCamera) -> str | None:
    """What is wrong with a stereo pair on which the stereo VO finds no stereo points, or None: the
    corners of ``left`` (8-bit gray) matched into ``right`` by OpenCV's LK without the disparity and
    epipolar checks of ``match_stereo_lk``. Mostly negative disparities: the images of camera 0 and
    camera 1 swapped. Rows a few pixels apart: a pair that is not rectified (or a calib.txt that is
    not its rectification). A diagnosis for the error line of a run that lost its frames, not part
    of the estimator."""
    import cv2

    corners = cv2.goodFeaturesToTrack(left, 500, 0.01, 10)
    if corners is None or len(corners) < PAIR_HINT_MIN_MATCHES:
        return None
    pts = corners.reshape(-1, 1, 2).astype(np.float32)
    guess = pts.copy()
    guess[:, 0, 0] += np.float32(cam.right_cx_shift_px)
    fwd, st, _ = cv2.calcOpticalFlowPyrLK(left, right, pts, guess, winSize=(21, 21), maxLevel=4,
                                          flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    back, st_b, _ = cv2.calcOpticalFlowPyrLK(right, left, fwd, pts.copy(), winSize=(21, 21), maxLevel=4,
                                             flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm((back - pts).reshape(-1, 2), axis=1) < 0.5)
    if ok.sum() < PAIR_HINT_MIN_MATCHES:
        return None
    d = (pts[ok, 0, 0] - (fwd[ok, 0, 0] - cam.right_cx_shift_px)).astype(float)
    dy = (fwd[ok, 0, 1] - pts[ok, 0, 1]).astype(float)
    if np.median(np.abs(dy)) > 2.0:
        return (f"the pair's matches lie {np.median(np.abs(dy)):.1f} px apart in rows (median of "
                f"{ok.sum()}): the images are not rectified, or calib.txt is not their rectification")
    if np.mean(d < -0.5) > 0.7:
        return (f"the pair's disparities are negative (median {np.median(d):.1f} px over {ok.sum()} "
                "matches): are image_0 and image_1 swapped?")
    return None

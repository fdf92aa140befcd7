"""FAST corners selected per grid cell, as Basalt's optical-flow front end does, and weak corners
where the image has too few, when Lucas-Kanade can track them.

The image is divided into square cells of ``grid_cell_px`` (when left automatic: 30 px, smaller on
small images so that the grid keeps at least ``grid_min_cells`` cells: ``grid_geometry``); cells
that already hold a tracked point are skipped; each empty cell receives its ``corners_per_cell``
strongest FAST corners: those above ``fast_threshold`` when it has some, else the best down to
``fast_min_threshold`` (the threshold lowered in empty cells). Corners closer than
``min_track_distance_px`` to an existing track or than ``border_px`` to the image edge are rejected.

Weak corners: when the image then holds fewer than ``weak_min_corners`` points (tracked and new),
cells still empty take Shi-Tomasi corners (local maxima of the smaller eigenvalue ``lambda_min``
of the structure tensor summed over the LK window: ``min_eigenvalue_image``), but only those whose
Lucas-Kanade displacement is well determined: the predicted standard deviation
``sigma_n * sqrt(2 / lambda_min)`` of an LK track (``track_std_px``; ``sigma_n`` the image's noise,
estimated from the image itself: ``noise_sigma_dn``) must be at most ``weak_max_track_std_px``.
Every cell's best comes first, the best-conditioned first, and no more than the shortfall are
added. The test is scale-free: the peaks of pure white noise predict a median 0.29-0.30 px whatever
its level (1, 3, 8 gray levels; the lowest of 22,000 peaks on a 1241x376 image 0.21-0.23 px), so
noise alone never passes 0.2 px, while a weak but real texture does as soon as it dominates the noise.
An image with enough FAST corners (every KITTI frame, the other shipped scenes at keyframes) never
reaches this pass and detects exactly what it did without it; an image of weak texture (low
contrast, dim light, blur) gets the corners its LK can follow rather than too few to initialise.
Everything is vectorised: one FAST call per image, the distance to existing tracks by a compiled
bucket search (``vo.frontend.kernels.near_any``), plus a few
whole-image filters when weak corners are needed; no per-corner Python.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from vo.config import FrontendConfig
from vo.frontend.kernels import near_any

log = logging.getLogger(__name__)


def _fast(image: np.ndarray, threshold: int) -> tuple[np.ndarray, np.ndarray]:
    """FAST-9 corners with non-maximum suppression: positions (n, 2) float32 and responses (n,)."""
    import cv2

    det = cv2.FastFeatureDetector_create(threshold=int(threshold), nonmaxSuppression=True)
    kps = det.detect(image)
    if not kps:
        return np.empty((0, 2), np.float32), np.empty(0, np.float32)
    pts = cv2.KeyPoint_convert(kps).reshape(-1, 2).astype(np.float32)
    resp = np.fromiter((k.response for k in kps), dtype=np.float32, count=len(kps))
    return pts, resp


QUANTISATION_NOISE_DN = 1.0 / np.sqrt(12.0)
"""Standard deviation of 8-bit rounding (uniform over one gray level): the noise floor of any image."""


def noise_sigma_dn(image: np.ndarray) -> float:
    """Standard deviation of the image's noise in gray levels, estimated from the image alone.

    Immerkaer's operator (the difference of two Laplacians, "Fast noise variance estimation", CVIU
    1996) cancels every linear intensity ramp and leaves 6 sigma of white noise; its median absolute
    response (MAD / 0.6745, on every third row and column) is robust to the edges and corners that
    inflate the mean on textured images. Never below the rounding noise of 8-bit images.
    """
    import cv2

    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    r = cv2.filter2D(np.asarray(image, np.float32), -1, k, borderType=cv2.BORDER_REFLECT)[1:-1:3, 1:-1:3]
    if r.size == 0:
        return float(QUANTISATION_NOISE_DN)
    return max(1.4826 * float(np.median(np.abs(r))) / 6.0, float(QUANTISATION_NOISE_DN))


def min_eigenvalue_image(image: np.ndarray, window_px: int) -> np.ndarray:
    """Smaller eigenvalue (gray levels^2 / px^2, summed over the window) of the structure tensor
    ``sum [Ix^2, IxIy; IxIy, Iy^2]`` over the ``window_px`` square around every pixel, gradients by
    the 3x3 Sobel operator in gray levels per pixel: the Shi-Tomasi score, and the smaller
    eigenvalue of the Gauss-Newton matrix of an LK step with that window. ``cv2.cornerMinEigenVal``
    computes it with the derivatives scaled by 1 / (4 * window * 255) (for 8-bit images): undone here."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = img.astype(np.float32)
    lam = cv2.cornerMinEigenVal(img, int(window_px), ksize=3, borderType=cv2.BORDER_REFLECT)
    unit = 2.0 / (window_px * 255.0) if img.dtype == np.uint8 else 2.0 / window_px  # Sobel/8 over its scale
    return np.maximum(lam, 0.0) / unit**2


def track_std_px(
    image: np.ndarray, uv: np.ndarray, window_px: int, noise_dn: float | None = None
) -> np.ndarray:
    """Predicted standard deviation (px) of an LK track of each point ``uv`` (n, 2) (rounded to the
    pixel), along its worst direction: ``sigma_n * sqrt(2 / lambda_min)``. An LK step solves
    ``G d = sum grad * (I1 - I0)`` with ``G`` the structure tensor (``min_eigenvalue_image``); white
    noise of ``sigma_n`` in both images gives ``d`` the covariance ``2 sigma_n^2 G^-1``.
    ``noise_dn``: ``sigma_n`` (default: ``noise_sigma_dn(image)``). Checked on a standing camera
    (exposure_change's stop, 1.5 gray levels of noise): corners predicted 0.02-0.05 / 0.05-0.1 /
    0.1-0.2 px move by a median 0.029 / 0.065 / 0.11 px between two images of the same view."""
    sigma = noise_sigma_dn(image) if noise_dn is None else float(noise_dn)
    lam = min_eigenvalue_image(image, window_px)
    h, w = lam.shape
    r = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
    c = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
    with np.errstate(divide="ignore"):
        return sigma * np.sqrt(2.0 / lam[r, c])


def grid_shape(width: int, height: int, cell_px: int) -> tuple[int, int]:
    """Columns and cells of the grid of ``cell_px`` cells over a ``width`` x ``height`` image (the
    last row and column may be partial)."""
    n_cols = (width + cell_px - 1) // cell_px
    return n_cols, n_cols * ((height + cell_px - 1) // cell_px)


def cell_index(uv: np.ndarray, cell_px: int, n_cols: int) -> np.ndarray:
    """Row-major grid cell of each point ``uv`` (n, 2) (``grid_shape``'s ``n_cols``)."""
    cols = np.floor(uv[:, 0] / cell_px).astype(np.int64)
    rows = np.floor(uv[:, 1] / cell_px).astype(np.int64)
    return rows * n_cols + cols


AUTO_CELL_PX = 30
"""Cell side of the automatic grid on images big enough for it (Basalt's KITTI value)."""

AUTO_MIN_CELLS = 800
"""Cells the automatic grid keeps at least (``frontend.grid_min_cells`` when that is left auto)."""


def grid_geometry(width: int, height: int, cfg: FrontendConfig) -> tuple[int, float]:
    """Cell side (px) and minimum distance to existing tracks (px) used on a ``width`` x ``height`` image.

    An explicit ``cfg.grid_cell_px`` is used as given, with ``cfg.min_track_distance_px``. Left auto
    (None), the side is ``AUTO_CELL_PX`` when its grid has at least ``cfg.grid_min_cells`` (auto:
    ``AUTO_MIN_CELLS``) cells, else the largest side (>= 4 px) that gives that many, with
    ``min_track_distance_px`` scaled by the same ratio. The number of points, which PnP, the keyframe
    rule (``keyframe_min_tracks``) and re-initialisation count in absolute numbers, then depends on the
    field of view rather than on the resolution: at half KITTI resolution (620x188) 30 px cells leave
    147 cells, fewer than the 80 stereo points that re-initialisation needs after losses; 17 px cells
    give 444, about KITTI's 533 at 30 px.
    """
    if cfg.grid_cell_px is not None:
        return int(cfg.grid_cell_px), float(cfg.min_track_distance_px)
    min_cells = AUTO_MIN_CELLS if cfg.grid_min_cells is None else int(cfg.grid_min_cells)

    def n_cells(c: int) -> int:
        return grid_shape(width, height, c)[1]

    cell = AUTO_CELL_PX
    if n_cells(cell) < min_cells:
        cell = max(4, min(cell, int(np.sqrt(width * height / min_cells))))
        while cell > 4 and n_cells(cell) < min_cells:
            cell -= 1
    return cell, cfg.min_track_distance_px * cell / AUTO_CELL_PX


WEAK_MIN_CELLS = 400
"""Cells of the weak-texture pass's grid (automatic ``grid_cell_px``): one weak corner per cell."""


def weak_grid_geometry(width: int, height: int, cfg: FrontendConfig) -> tuple[int, float]:
    """Cell side (px) and minimum distance (px) of the weak-texture pass (stereo ``detect_grid`` and the
    descriptor's ``weak_keypoints``): one corner per cell of the grid that ``grid_geometry`` gives
    with ``WEAK_MIN_CELLS`` cells (30 px at KITTI size), whatever ``grid_min_cells`` and
    ``corners_per_cell`` are. An image short of corners has little texture, and the finer grid of the
    strong corners would put all of its few weak ones on that little; an explicit ``grid_cell_px``
    is used as given."""
    if cfg.grid_cell_px is not None:
        return grid_geometry(width, height, cfg)
    return grid_geometry(width, height, replace(cfg, grid_min_cells=WEAK_MIN_CELLS))


def grid_summary(width: int, height: int, cfg: FrontendConfig) -> dict:
    """The grid that runs on a ``width`` x ``height`` image, for the stats file: the cell side and
    count, the distance to existing tracks, and whether the side was chosen automatically."""
    cell, dist = grid_geometry(width, height, cfg)
    return {
        "grid_cell_px": cell,
        "grid_cells": grid_shape(width, height, cell)[1],
        "min_track_distance_px": round(float(dist), 4),
        "grid_cell_px_auto": cfg.grid_cell_px is None,
        "image_size_px": [int(width), int(height)],
    }


def detect_grid(
    image: np.ndarray, existing_uv: np.ndarray | None, cfg: FrontendConfig
) -> np.ndarray:
    """New corners (n, 2) float32 in empty grid cells of ``image`` (8-bit gray).

    ``existing_uv`` (m, 2): positions of points already tracked in this image; their cells receive
    only what remains of ``cfg.corners_per_cell`` and new corners keep ``cfg.min_track_distance_px``
    away from them. FAST corners come first, by cell and strongest first within a cell; then, when
    the image holds fewer than ``cfg.weak_min_corners`` points, the weak corners (module docstring),
    best-conditioned first.
    """
    h, w = image.shape[:2]
    cell, min_dist_px = grid_geometry(w, h, cfg)
    n_cols, n_cells = grid_shape(w, h, cell)
    existing = np.empty((0, 2)) if existing_uv is None else np.asarray(existing_uv, float).reshape(-1, 2)
    occupied = _occupancy(existing, w, h, cell)
    free = occupied < cfg.corners_per_cell
    if not free.any():
        return np.empty((0, 2), np.float32)
    # One FAST pass at the lowered threshold, then the strongest corners of each cell: a corner
    # scoring >= fast_threshold beats every weaker one of its cell, so this selects exactly what a
    # pass at fast_threshold followed by a pass at fast_min_threshold in the cells left empty would,
    # at the cost of one detection instead of two.
    pts, resp = _fast(image, cfg.fast_min_threshold)
    b = cfg.border_px
    keep = (pts[:, 0] >= b) & (pts[:, 0] < w - b) & (pts[:, 1] >= b) & (pts[:, 1] < h - b)
    pts, resp = pts[keep], resp[keep]
    cells = cell_index(pts, cell, n_cols)
    keep = free[cells]
    pts, resp, cells = pts[keep], resp[keep], cells[keep]
    if existing.size and min_dist_px > 0 and pts.size:
        keep = ~near_any(existing, pts.astype(np.float64), float(min_dist_px))
        pts, resp, cells = pts[keep], resp[keep], cells[keep]
    if pts.size:
        best, _ = _best_per_cell(cells, -resp, cfg.corners_per_cell - occupied)
        pts = pts[best]
        np.add.at(occupied, cells[best], 1)
    n_have = int(existing.shape[0]) + int(pts.shape[0])
    if cfg.weak_min_corners > n_have:
        taken = pts if not existing.size else np.concatenate([existing, pts]).astype(np.float32)
        wcell, wdist = weak_grid_geometry(w, h, cfg)
        weak = _weak_corners(image, taken, _occupancy(taken, w, h, wcell), wcell, grid_shape(w, h, wcell)[0],
                             wdist, cfg)
        weak = weak[: cfg.weak_min_corners - n_have]
        log.debug("%d points, %d weak corners added", n_have, len(weak))
        pts = np.concatenate([pts, weak])
    return pts.astype(np.float32)


def _occupancy(uv: np.ndarray, width: int, height: int, cell_px: int) -> np.ndarray:
    """Points ``uv`` (n, 2) per cell of the ``cell_px`` grid of a ``width`` x ``height`` image (points
    outside the image left out): (cells,) int64."""
    n_cols, n_cells = grid_shape(width, height, cell_px)
    counts = np.zeros(n_cells, dtype=np.int64)
    if uv.size:
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
        np.add.at(counts, cell_index(uv[inside], cell_px, n_cols), 1)
    return counts


def _best_per_cell(cells: np.ndarray, cost: np.ndarray, room: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the lowest-``cost`` candidates of each cell, at most ``room[cell]`` per cell, by
    cell and best first within it, and each one's rank in its cell (0: its best)."""
    order = np.lexsort((cost, cells))
    c = cells[order]
    start = np.r_[0, np.flatnonzero(np.diff(c)) + 1]
    rank = np.arange(c.size) - np.repeat(start, np.diff(np.r_[start, c.size]))
    keep = rank < room[c]
    return order[keep], rank[keep]


def _weak_corners(
    image: np.ndarray, taken: np.ndarray, occupied: np.ndarray, cell: int, n_cols: int,
    min_dist_px: float, cfg: FrontendConfig,
) -> np.ndarray:
    """Shi-Tomasi corners (local maxima of the structure tensor's smaller eigenvalue over the LK
    window), one in each cell that ``occupied`` counts empty, away from ``taken``, whose predicted
    LK standard deviation is at most ``weak_max_track_std_px``; every cell's best first,
    best-conditioned first."""
    import cv2

    h, w = image.shape[:2]
    lam = min_eigenvalue_image(image, cfg.lk_window_px)
    sigma = noise_sigma_dn(image)
    lam_min = 2.0 * sigma**2 / cfg.weak_max_track_std_px**2  # std <= weak_max_track_std_px
    peak = (lam >= lam_min) & (lam >= cv2.dilate(lam, np.ones((3, 3), np.uint8)))
    b = cfg.border_px
    peak[:b], peak[h - b :], peak[:, :b], peak[:, w - b :] = False, False, False, False
    v, u = np.nonzero(peak)
    pts = np.stack([u, v], axis=1).astype(np.float32)
    score = lam[v, u]
    cells = cell_index(pts, cell, n_cols)
    keep = occupied[cells] == 0
    pts, cells, score = pts[keep], cells[keep], score[keep]
    if taken.size and min_dist_px > 0 and pts.size:
        keep = ~near_any(np.asarray(taken, np.float64), pts.astype(np.float64), float(min_dist_px))
        pts, cells, score = pts[keep], cells[keep], score[keep]
    if pts.size == 0:
        return np.empty((0, 2), np.float32)
    sel, rank = _best_per_cell(cells, -score, 1 - occupied)
    return pts[sel[np.lexsort((-score[sel], rank))]]  # every cell's best first, best-conditioned first

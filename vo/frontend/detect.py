"""FAST corners selected per grid cell, as Basalt's optical-flow front end does.

The image is divided into square cells of ``grid_cell_px`` (when left automatic: 30 px, smaller on
small images so that the grid keeps at least ``grid_min_cells`` cells: ``grid_geometry``); cells
that already hold a tracked point are skipped; each empty cell receives its ``corners_per_cell``
strongest FAST corners: those above ``fast_threshold`` when it has some, else the best down to
``fast_min_threshold`` (the threshold lowered in empty cells). Corners closer than
``min_track_distance_px`` to an existing track or than ``border_px`` to the image edge are rejected.
Everything is vectorised: one FAST call per image, no per-corner Python.
"""

from __future__ import annotations

import numpy as np

from vo.config import FrontendConfig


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


def _cell_index(uv: np.ndarray, cell_px: int, n_cols: int) -> np.ndarray:
    cols = np.floor(uv[:, 0] / cell_px).astype(np.int64)
    rows = np.floor(uv[:, 1] / cell_px).astype(np.int64)
    return rows * n_cols + cols


AUTO_CELL_PX = 30
"""Cell side of the automatic grid on images big enough for it (Basalt's KITTI value)."""

AUTO_MIN_CELLS = 400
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
        return ((width + c - 1) // c) * ((height + c - 1) // c)

    cell = AUTO_CELL_PX
    if n_cells(cell) < min_cells:
        cell = max(4, min(cell, int(np.sqrt(width * height / min_cells))))
        while cell > 4 and n_cells(cell) < min_cells:
            cell -= 1
    return cell, cfg.min_track_distance_px * cell / AUTO_CELL_PX


def grid_summary(width: int, height: int, cfg: FrontendConfig) -> dict:
    """The grid that runs on a ``width`` x ``height`` image, for the stats file: the cell side and
    count, the distance to existing tracks, and whether the side was chosen automatically."""
    cell, dist = grid_geometry(width, height, cfg)
    return {
        "grid_cell_px": cell,
        "grid_cells": ((width + cell - 1) // cell) * ((height + cell - 1) // cell),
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
    away from them.
    """
    h, w = image.shape[:2]
    cell, min_dist_px = grid_geometry(w, h, cfg)
    n_cols = (w + cell - 1) // cell
    n_cells = n_cols * ((h + cell - 1) // cell)
    occupied = np.zeros(n_cells, dtype=np.int64)
    existing = np.empty((0, 2)) if existing_uv is None else np.asarray(existing_uv, float).reshape(-1, 2)
    if existing.size:
        inside = (existing[:, 0] >= 0) & (existing[:, 0] < w) & (existing[:, 1] >= 0) & (existing[:, 1] < h)
        np.add.at(occupied, _cell_index(existing[inside], cell, n_cols), 1)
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
    cells = _cell_index(pts, cell, n_cols)
    keep = free[cells]
    pts, resp, cells = pts[keep], resp[keep], cells[keep]
    if existing.size and min_dist_px > 0 and pts.size:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(existing).query(pts, k=1, distance_upper_bound=min_dist_px)
        keep = ~np.isfinite(d)
        pts, resp, cells = pts[keep], resp[keep], cells[keep]
    if pts.size == 0:
        return np.empty((0, 2), np.float32)
    order = np.lexsort((-resp, cells))  # by cell, strongest first
    c = cells[order]
    start = np.r_[0, np.flatnonzero(np.diff(c)) + 1]
    rank = np.arange(c.size) - np.repeat(start, np.diff(np.r_[start, c.size]))
    best = order[rank < cfg.corners_per_cell - occupied[c]]
    return pts[best].astype(np.float32)

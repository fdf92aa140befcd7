"""Compiled kernels (numba) of the front end's corner selection.

``near_any``: whether each candidate corner lies closer than a radius to any existing track, the
test ``detect_grid`` makes of every FAST corner in an empty cell against the points already tracked
(a few thousand corners against a few hundred tracks per keyframe). scipy's k-d tree answered it in
2.3 ms per keyframe on the KITTI snippet, mostly building the tree and its Python calls; this
bucket grid answers the same question, with the same strict ``<`` on the same squared distance
(``tests/test_detect.py`` checks them against each other).
Compiled on first use and cached (``cache=True``), as ``vo.backend.kernels``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def near_any(existing, pts, radius):
    """``(n,)`` bool: ``pts[i]`` (n, 2) is closer than ``radius`` to some row of ``existing`` (m, 2),
    i.e. ``dx^2 + dy^2 < radius^2`` (scipy's ``cKDTree.query(..., distance_upper_bound=radius)``
    returning a finite distance). Buckets of side ``radius`` (a hair more) over the existing points:
    a point can only be that close to those of its own and the 8 surrounding buckets."""
    n = pts.shape[0]
    m = existing.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    if n == 0 or m == 0 or not radius > 0.0:
        return out
    r2 = radius * radius
    side = radius * (1.0 + 1e-9)  # a hair wider than the radius: rounding cannot skip a bucket
    x0, y0 = existing[0, 0], existing[0, 1]
    x1, y1 = x0, y0
    for e in range(m):
        x0 = min(x0, existing[e, 0])
        x1 = max(x1, existing[e, 0])
        y0 = min(y0, existing[e, 1])
        y1 = max(y1, existing[e, 1])
    nbx = int((x1 - x0) / side) + 1
    nby = int((y1 - y0) / side) + 1
    # counting sort of the existing points by bucket
    start = np.zeros(nbx * nby + 1, dtype=np.int64)
    key = np.empty(m, dtype=np.int64)
    for e in range(m):
        bx = min(int((existing[e, 0] - x0) / side), nbx - 1)
        by = min(int((existing[e, 1] - y0) / side), nby - 1)
        key[e] = by * nbx + bx
        start[key[e] + 1] += 1
    for b in range(nbx * nby):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for e in range(m):
        order[fill[key[e]]] = e
        fill[key[e]] += 1
    for i in range(n):
        px, py = pts[i, 0], pts[i, 1]
        fx = (px - x0) / side
        fy = (py - y0) / side
        if fx < -1.0 or fy < -1.0 or fx >= nbx + 1.0 or fy >= nby + 1.0:
            continue  # farther than a bucket from every existing point
        bx = int(np.floor(fx))
        by = int(np.floor(fy))
        hit = False
        for yy in range(max(by - 1, 0), min(by + 2, nby)):
            for xx in range(max(bx - 1, 0), min(bx + 2, nbx)):
                b = yy * nbx + xx
                for s in range(start[b], start[b + 1]):
                    e = order[s]
                    dx = px - existing[e, 0]
                    dy = py - existing[e, 1]
                    if dx * dx + dy * dy < r2:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[i] = hit
    return out

"""Compiled kernels (numba) of the front end: corner selection and the patch-warp correction of LK.

``near_any``: whether each candidate corner lies closer than a radius to any existing track, the
test ``detect_grid`` makes of every FAST corner in an empty cell against the points already tracked
(a few thousand corners against a few hundred tracks per keyframe). scipy's k-d tree answered it in
2.3 ms per keyframe on the KITTI snippet, mostly building the tree and its Python calls; this
bucket grid answers the same question, with the same strict ``<`` on the same squared distance
(``tests/test_detect.py`` checks them against each other).
``warp_bias``: the shift that a patch's affine warp makes translation-only LK take, per track and
frame (``frontend.lk_warp_correction``, ``vo.frontend.flow.warp_corrected``), about 1 us a point.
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


@njit(cache=True, nogil=True, error_model="numpy")
def warp_bias(image, uv, A, half):
    """``(n, 2)``: where translation-only Lucas-Kanade ends up, relative to the true match, when the
    patch around ``uv[i]`` in ``image`` (the source) reappears in the destination image warped by
    the 2x2 affine map ``A[i]`` (destination offsets = ``A[i]`` source offsets), to first order.

    LK over the ``(2 half + 1)^2`` window minimises ``sum_x (I1(p1 + x) - I0(p0 + x))^2``; with
    ``I1(p1* + A y) = I0(p0 + y)`` and ``I1(p1* + d + x) = I0(p0 + A^-1 (d + x))``, linearised about
    ``p0 + x`` with ``g(x) = grad I0(p0 + x)``, the minimiser is ``d = A e``,
    ``e = -H^-1 sum_x g g^T (A^-1 - I) x``, ``H = sum_x g g^T``: a shift along the patch's
    gradient-energy moment that grows with the warp (a patch that grows by 6 % between frames and
    whose corner sits 2 px from its texture's centroid ends 0.12 px off, every frame, always the
    same way). The gradient is OpenCV's (Scharr, on the bilinearly interpolated patch, which equals
    interpolating the Scharr image); its scale cancels. Rows whose window leaves the image, or whose
    ``H`` is singular, give 0."""
    n = uv.shape[0]
    h, w = image.shape
    side = 2 * half + 3
    out = np.zeros((n, 2))
    patch = np.empty((side, side))
    for i in range(n):
        u = uv[i, 0] - half - 1.0
        v = uv[i, 1] - half - 1.0
        if not (u >= 0.0 and v >= 0.0 and u + side < w - 1 and v + side < h - 1):
            continue
        iu = int(np.floor(u))
        iv = int(np.floor(v))
        a = u - iu
        b = v - iv
        w00 = (1.0 - a) * (1.0 - b)
        w01 = a * (1.0 - b)
        w10 = (1.0 - a) * b
        w11 = a * b
        for y in range(side):
            for x in range(side):
                patch[y, x] = (w00 * image[iv + y, iu + x] + w01 * image[iv + y, iu + x + 1]
                               + w10 * image[iv + y + 1, iu + x] + w11 * image[iv + y + 1, iu + x + 1])
        a00, a01, a10, a11 = A[i, 0, 0], A[i, 0, 1], A[i, 1, 0], A[i, 1, 1]
        det = a00 * a11 - a01 * a10
        if not abs(det) > 1e-12:
            continue
        # B = A^-1 - I
        b00 = a11 / det - 1.0
        b01 = -a01 / det
        b10 = -a10 / det
        b11 = a00 / det - 1.0
        hxx = 0.0
        hxy = 0.0
        hyy = 0.0
        sx = 0.0
        sy = 0.0
        for y in range(1, side - 1):
            oy = y - half - 1.0
            for x in range(1, side - 1):
                ox = x - half - 1.0
                gx = (3.0 * (patch[y - 1, x + 1] - patch[y - 1, x - 1])
                      + 3.0 * (patch[y + 1, x + 1] - patch[y + 1, x - 1])
                      + 10.0 * (patch[y, x + 1] - patch[y, x - 1]))
                gy = (3.0 * (patch[y + 1, x - 1] - patch[y - 1, x - 1])
                      + 3.0 * (patch[y + 1, x + 1] - patch[y - 1, x + 1])
                      + 10.0 * (patch[y + 1, x] - patch[y - 1, x]))
                hxx += gx * gx
                hxy += gx * gy
                hyy += gy * gy
                s = gx * (b00 * ox + b01 * oy) + gy * (b10 * ox + b11 * oy)
                sx += gx * s
                sy += gy * s
        dh = hxx * hyy - hxy * hxy
        if not dh > 1e-9 * (hxx + hyy) * (hxx + hyy):
            continue
        ex = -(hyy * sx - hxy * sy) / dh
        ey = -(hxx * sy - hxy * sx) / dh
        out[i, 0] = a00 * ex + a01 * ey
        out[i, 1] = a10 * ex + a11 * ey
    return out

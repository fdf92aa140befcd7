"""Depth of image features from a LIDAR scan projected into camera 0 (``--mode mono_lidar``).

A scan (LIDAR frame, KITTI Velodyne axes) is moved into camera 0 with ``Tr`` (``T_c0_lidar``) and
projected with ``P0``; the points that land in the image (``ProjectedScan``) are indexed by a k-d tree
over their pixels. A feature's depth comes from its ``neighbours`` nearest projected points within
``max_neighbour_mrad`` (an angle, so that it means the same at any resolution: radius in pixels =
angle * fx):

* ``method="plane"`` (default): a plane fitted to the neighbours, intersected with the feature's ray.
  A plane ``n . p = d`` seen from the camera has an inverse depth that is linear in normalised image
  coordinates, ``1/z = a x + b y + c``, so the fit is a 3-parameter linear least-squares problem per
  feature (batched, no per-feature Python) and its value at the feature is the exact ray-plane
  intersection. This is LIMO's local plane (Graeter et al. 2018) without its foreground segmentation:
  where LIMO keeps the nearest depth cluster, this rejects the feature (see below).
* ``method="nearest"``: the depth of the nearest projected point (the baseline the plane beats).

No depth across a depth discontinuity: a feature gets none when fewer than ``min_neighbours`` points
are found, when they do not surround it (some left and right, some above and below: interpolation,
never extrapolation), when the neighbours' depths deviate from the fitted plane by more than
``plane_max_rms_m + plane_max_rms_rel * z`` (RMS), or when the result leaves the neighbours' depth
range. A FAST corner on an object's silhouette (a pole before a wall) mixes two surfaces and is
rejected; so is one on a kerb step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ProjectedScan:
    """The points of a scan that project into the image of camera 0.

    uv : (m, 2) float64 pixels. z_m : (m,) float64 depth along the optical axis. tree : k-d tree
    over ``uv`` (``scipy.spatial.cKDTree``), or None when no point is in the image.
    """

    uv: np.ndarray
    z_m: np.ndarray
    tree: object | None

    def __len__(self) -> int:
        return int(self.z_m.shape[0])


def project_scan(
    points_l: np.ndarray,
    T_c_l: np.ndarray,
    P0: np.ndarray,
    width: int,
    height: int,
    min_depth_m: float = 0.1,
) -> ProjectedScan:
    """Project LIDAR points (m, >=3) through ``T_c_l`` (4x4, LIDAR -> camera) and ``P0`` (3x4).

    Keeps the points with depth above ``min_depth_m`` that fall inside the ``width`` x ``height``
    image (pixel centres at integer coordinates, as everywhere in this project)."""
    from scipy.spatial import cKDTree

    p = np.asarray(points_l, dtype=np.float32)[:, :3]
    R, t = T_c_l[:3, :3].astype(np.float32), T_c_l[:3, 3].astype(np.float32)
    # Row by row on contiguous columns (a tall (m, 3) @ 3x3 matmul is slow when BLAS threads compete
    # for the cores), depth first so that the points behind the camera are dropped before the rest.
    cols = [np.ascontiguousarray(p[:, k]) for k in range(3)]
    z = cols[0] * R[2, 0] + cols[1] * R[2, 1] + cols[2] * R[2, 2] + t[2]
    front = z > min_depth_m
    c0, c1, c2, z = cols[0][front], cols[1][front], cols[2][front], z[front].astype(np.float64)
    x = (c0 * R[0, 0] + c1 * R[0, 1] + c2 * R[0, 2] + t[0]).astype(np.float64)
    y = (c0 * R[1, 0] + c1 * R[1, 1] + c2 * R[1, 2] + t[1]).astype(np.float64)
    w = P0[2, 0] * x + P0[2, 1] * y + P0[2, 2] * z + P0[2, 3]
    u = (P0[0, 0] * x + P0[0, 1] * y + P0[0, 2] * z + P0[0, 3]) / w
    v = (P0[1, 0] * x + P0[1, 1] * y + P0[1, 2] * z + P0[1, 3]) / w
    inside = (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)
    uv = np.column_stack([u[inside], v[inside]])
    zz = z[inside]
    # An unbalanced tree builds in 1.1 ms instead of 2.8 (16k points) and queries as fast (exact either way).
    tree = cKDTree(uv, balanced_tree=False, compact_nodes=False) if len(zz) else None
    return ProjectedScan(uv, zz, tree)


@dataclass(frozen=True)
class DepthParams:
    """How features get depth from a projected scan (the ``mono_lidar.lidar_*`` configuration keys)."""

    method: str = "plane"
    neighbours: int = 10
    min_neighbours: int = 5
    max_neighbour_px: float = 20.0
    plane_max_rms_m: float = 0.05
    plane_max_rms_rel: float = 0.005
    max_depth_m: float = 80.0


def feature_depth(scan: ProjectedScan, uv: np.ndarray, K: np.ndarray, params: DepthParams) -> np.ndarray:
    """Depth (n,) in metres of features at pixels ``uv`` (n, 2); NaN where none is assigned.

    ``K`` (3x3) turns pixels into normalised coordinates for the plane fit (see the module docstring).
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    out = np.full(n, np.nan)
    if n == 0 or scan.tree is None or len(scan) < params.min_neighbours:
        return out
    k = min(params.neighbours, len(scan))
    dist, idx = scan.tree.query(uv, k=k, distance_upper_bound=params.max_neighbour_px)
    dist = dist.reshape(n, k)
    idx = idx.reshape(n, k)
    found = np.isfinite(dist)
    idx = np.where(found, idx, 0)
    if params.method == "nearest":
        ok = found[:, 0]
        out[ok] = scan.z_m[idx[ok, 0]]
        out[out > params.max_depth_m] = np.nan
        return out
    cnt = found.sum(axis=1)
    nb_uv = scan.uv[idx]  # (n, k, 2)
    nb_z = scan.z_m[idx]  # (n, k)
    d = nb_uv - uv[:, None, :]
    big = 1e9
    left = np.where(found, d[..., 0], big).min(axis=1) < 0
    right = np.where(found, d[..., 0], -big).max(axis=1) > 0
    above = np.where(found, d[..., 1], big).min(axis=1) < 0
    below = np.where(found, d[..., 1], -big).max(axis=1) > 0
    cand = (cnt >= params.min_neighbours) & left & right & above & below
    if not cand.any():
        return out
    ci = np.flatnonzero(cand)
    fx, fy = K[0, 0], K[1, 1]
    wgt = found[ci].astype(np.float64)  # (c, k): 1 for a found neighbour, 0 for padding
    # Design rows (x, y, 1) centred on the feature, target 1/z.
    ax = (nb_uv[ci, :, 0] - uv[ci, None, 0]) / fx
    ay = (nb_uv[ci, :, 1] - uv[ci, None, 1]) / fy
    A = np.stack([ax, ay, np.ones_like(ax)], axis=-1) * wgt[..., None]
    b = (1.0 / nb_z[ci]) * wgt
    AtA = np.einsum("cki,ckj->cij", A, A)
    Atb = np.einsum("cki,ck->ci", A, b)
    det = np.linalg.det(AtA)
    good = np.abs(det) > 1e-18
    coef = np.full((len(ci), 3), np.nan)
    if good.any():
        coef[good] = np.linalg.solve(AtA[good], Atb[good][..., None])[..., 0]
    inv_z = coef[:, 2]  # the plane's inverse depth at the feature (centred coordinates)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = 1.0 / inv_z
        fit_inv = coef[:, 0, None] * ax + coef[:, 1, None] * ay + coef[:, 2, None]
        res = np.where(wgt > 0, nb_z[ci] - 1.0 / fit_inv, 0.0)
        rms = np.sqrt((res * res).sum(axis=1) / wgt.sum(axis=1))
    zmin = np.where(wgt > 0, nb_z[ci], np.inf).min(axis=1)
    zmax = np.where(wgt > 0, nb_z[ci], -np.inf).max(axis=1)
    tol = params.plane_max_rms_m + params.plane_max_rms_rel * z
    ok = (
        np.isfinite(z)
        & (z > 0)
        & (z <= params.max_depth_m)
        & (rms <= tol)
        & (z >= zmin - tol)
        & (z <= zmax + tol)
    )
    out[ci[ok]] = z[ok]
    return out

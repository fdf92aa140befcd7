"""Pose of a frame from 2D-3D matches: PnP with RANSAC, then motion-only refinement.

RANSAC (``cv2.solvePnPRansac`` with a minimal P3P/AP3P/SQPnP/EPnP solver) rejects gross outliers;
the refinement (``vo.backend.ba.refine_pose``) minimises the robust stereo reprojection error of the
RANSAC inliers, using the right-image u of every point that has one, which is what pins the scale
of a stereo rig frame by frame.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from vo.backend.camera import StereoCamera, camera_matrix, project
from vo.config import BackendConfig
from vo.geometry import inv_T, make_T, so3_exp, transform_points

log = logging.getLogger(__name__)

_PNP_FLAGS = {
    "p3p": "SOLVEPNP_P3P",
    "ap3p": "SOLVEPNP_AP3P",
    "sqpnp": "SOLVEPNP_SQPNP",
    "epnp": "SOLVEPNP_EPNP",
}


MAX_REFINE_ROUNDS = 4
"""Rounds of (refine, re-classify the inliers) after RANSAC; most frames settle in two."""


@dataclass(frozen=True)
class PoseEstimate:
    """The outcome of ``estimate_pose``.

    T_w_c : (4, 4) camera -> world (NaN-free; the prior pose when ``ok`` is False).
    inlier : (n,) bool per input match. n_inliers : inlier count. ok : enough inliers were found.
    """

    T_w_c: np.ndarray
    inlier: np.ndarray
    n_inliers: int
    ok: bool


def inlier_threshold_px(cfg: BackendConfig, stereo: bool) -> float:
    """PnP's inlier test on ``reprojection_errors_px``: RANSAC's threshold, times sqrt(1.5) when the
    error norm also holds the right-image u term (three residuals instead of two)."""
    return cfg.pnp_ransac_reproj_px * (np.sqrt(1.5) if stereo else 1.0)


def reprojection_errors_px(
    T_w_c: np.ndarray, points_w: np.ndarray, uv: np.ndarray, u_right: np.ndarray | None, cam: StereoCamera
) -> np.ndarray:
    """Per-point reprojection error norm (n,), px; the right-image u term is added where finite."""
    uv_hat, ur_hat = project(cam, transform_points(inv_T(T_w_c), points_w))
    e2 = np.sum((uv_hat - uv) ** 2, axis=1)
    if u_right is not None:
        er = ur_hat - u_right
        e2 = e2 + np.where(np.isfinite(er), er * er, 0.0)
    e = np.sqrt(e2)
    return np.where(np.isfinite(e), e, np.inf)


def estimate_pose(
    points_w: np.ndarray,
    uv: np.ndarray,
    u_right: np.ndarray | None,
    cam: StereoCamera,
    cfg: BackendConfig,
    T_w_c_prior: np.ndarray,
    rng: np.random.Generator | None = None,
    weight: np.ndarray | None = None,
) -> PoseEstimate:
    """Pose of a camera that sees landmarks ``points_w`` (n, 3) at left pixels ``uv`` (n, 2).

    ``u_right`` (n,) right-image u or NaN, or None. ``T_w_c_prior`` is returned when PnP fails.
    ``rng`` draws RANSAC's samples: OpenCV's RANSAC samples with a fixed internal seed (``RNG(-1)``
    in ptsetreg.cpp; ``cv2.setRNGSeed`` does not reach it), so the matches are handed to it in an
    order shuffled by ``rng``. Without ``rng`` the samples are a fixed function of the input order.
    ``weight`` (n,): each match's weight in the refinement (None: 1); RANSAC and the inlier test
    do not use it.
    """
    import cv2

    points_w = np.asarray(points_w, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    n = points_w.shape[0]
    fail = PoseEstimate(np.asarray(T_w_c_prior, dtype=float).copy(), np.zeros(n, bool), 0, False)
    if n < max(cfg.min_inliers, 6):
        return fail
    K = camera_matrix(cam)
    # RANSAC in the prior camera's frame keeps coordinates small and well conditioned.
    T_c_w_prior = inv_T(T_w_c_prior)
    pts_prior = transform_points(T_c_w_prior, points_w)
    order = np.arange(n) if rng is None else rng.permutation(n)
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            np.ascontiguousarray(pts_prior[order]),
            np.ascontiguousarray(uv[order]),
            K,
            None,
            iterationsCount=cfg.pnp_ransac_iters,
            reprojectionError=cfg.pnp_ransac_reproj_px,
            confidence=cfg.pnp_confidence,
            flags=getattr(cv2, _PNP_FLAGS[cfg.pnp_method]),
        )
    except cv2.error as e:  # degenerate configurations make some minimal solvers throw
        log.debug("solvePnPRansac failed: %s", e)
        return fail
    if not ok or inl is None or len(inl) < cfg.min_inliers:
        return fail
    T_c_prior = make_T(so3_exp(rvec.reshape(3)), tvec.reshape(3))  # maps prior-camera -> camera
    T_w_c = T_w_c_prior @ inv_T(T_c_prior)
    ransac_inl = np.zeros(n, bool)
    ransac_inl[order[inl.reshape(-1)]] = True
    ur = None if u_right is None else np.asarray(u_right, dtype=float).reshape(-1)
    thr = inlier_threshold_px(cfg, ur is not None)
    # Refine on RANSAC's inliers, then again on the inliers of the refined pose until that set no
    # longer changes: the result is a fixed point of (refine, classify), not a function of which
    # minimal sample RANSAC happened to keep (whose inlier set is tested on a noisier pose).
    T_w_c, inlier = _fixed_point(T_w_c, ransac_inl, points_w, uv, ur, cam, cfg, weight, thr)
    n_inl = int(inlier.sum())
    if n_inl < cfg.min_inliers or not np.all(np.isfinite(T_w_c)):
        return fail
    return prefer_prior_group(PoseEstimate(T_w_c, inlier, n_inl, True), points_w, uv, ur, cam, cfg,
                              T_w_c_prior, weight)


def prefer_prior_group(est: PoseEstimate, points_w: np.ndarray, uv: np.ndarray, u_right: np.ndarray | None,
                       cam: StereoCamera, cfg: BackendConfig, T_w_c_prior: np.ndarray,
                       weight: np.ndarray | None = None) -> PoseEstimate:
    """``est`` (a settled pose of the matches ``points_w`` / ``uv`` / ``u_right``), or the pose the
    prior ``T_w_c_prior`` settles on; ``cfg.pnp_prior_group_fraction`` 0: ``est`` as it is.

    RANSAC keeps the largest consensus. When an independently moving object fills much of the view
    (a truck ahead at the camera's speed, a bus passing a standing car), its matches can outnumber
    the static world's, and the largest consensus is the object's motion. Such a frame holds two
    consensus sets: RANSAC's and the one that the constant-velocity prior settles on (``_fixed_point``
    started at the prior). The prior's wins when its own matches (those not in RANSAC's set) are at
    least ``min_inliers`` and cover at least ``cfg.pnp_prior_group_fraction`` of the view that
    RANSAC's own cover (``PRIOR_GROUP_CELL_RAD``), when it is another motion
    (``PRIOR_GROUP_MIN_SHIFT``), and when its pose is nearer the prior (the median image
    displacement of the matches). A prior in the basin of RANSAC's pose settles on the same set,
    and far points alone (inliers of any translation) are a subset of RANSAC's set: both keep
    RANSAC's pose."""
    if cfg.pnp_prior_group_fraction <= 0 or not est.ok:
        return est
    points_w = np.asarray(points_w, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    ur = None if u_right is None else np.asarray(u_right, dtype=float).reshape(-1)
    thr = inlier_threshold_px(cfg, ur is not None)
    T_prior = np.asarray(T_w_c_prior, float)
    start = reprojection_errors_px(T_prior, points_w, uv, ur, cam) <= thr
    if int((start & ~est.inlier).sum()) < cfg.min_inliers:
        return est  # the prior adds no group of its own
    T_b, inl_b = _fixed_point(T_prior, start, points_w, uv, ur, cam, cfg, weight, thr)
    if int(inl_b.sum()) < cfg.min_inliers or not np.all(np.isfinite(T_b)):
        return est
    b_own, a_own = inl_b & ~est.inlier, est.inlier & ~inl_b
    cell_px = cam.fx * PRIOR_GROUP_CELL_RAD
    b_cells, a_cells = _cells_covered(uv[b_own], cell_px), _cells_covered(uv[a_own], cell_px)
    if b_own.sum() < cfg.min_inliers or b_cells < cfg.pnp_prior_group_fraction * a_cells:
        return est
    uv_a, uv_b, uv_prior = (project(cam, transform_points(inv_T(T), points_w))[0]
                            for T in (est.T_w_c, T_b, T_prior))
    disagree = inl_b ^ est.inlier
    if _median_distance_px(uv_b[disagree], uv_a[disagree]) <= PRIOR_GROUP_MIN_SHIFT * thr:
        return est  # two settlings of one motion that differ at the margin of the threshold
    if _median_distance_px(uv_b, uv_prior) >= _median_distance_px(uv_a, uv_prior):
        return est
    log.debug("PnP: the prior's group (%d own matches) over RANSAC's (%d own), another motion",
              int(b_own.sum()), int(a_own.sum()))
    return PoseEstimate(T_b, inl_b, int(inl_b.sum()), True)


def _fixed_point(T_w_c, inlier, points_w, uv, ur, cam, cfg, weight, thr) -> tuple[np.ndarray, np.ndarray]:
    """(refine on ``inlier``, re-classify every match at ``thr``) until the set no longer changes, at
    most ``MAX_REFINE_ROUNDS`` times: the pose and its inlier set."""
    from vo.backend.ba import refine_pose

    for _ in range(MAX_REFINE_ROUNDS):
        T_w_c, _ = refine_pose(
            T_w_c,
            points_w[inlier],
            uv[inlier],
            None if ur is None else ur[inlier],
            cam,
            huber_px=cfg.refine_huber_px,
            max_iters=cfg.refine_max_iters,
            weight=None if weight is None else np.asarray(weight, float)[inlier],
        )
        new = reprojection_errors_px(T_w_c, points_w, uv, ur, cam) <= thr
        if new.sum() < cfg.min_inliers:
            return T_w_c, new
        done = np.array_equal(new, inlier)
        inlier = new
        if done:
            break
    return T_w_c, inlier


PRIOR_GROUP_MIN_SHIFT = 2.0
"""The prior's consensus is another motion only when, at the matches that are in one set and not the
other, its pose moves the images by more than this many inlier thresholds (median) from RANSAC's."""


PRIOR_GROUP_CELL_RAD = 0.08
"""Side (radians of view, about 4.6 degrees) of the cells in which the two consensus sets' own matches
are counted: a set's support is the field of view it covers, not its number of corners, which a
richly textured object would win."""


def _cells_covered(uv: np.ndarray, cell_px: float) -> int:
    """How many square cells of side ``cell_px`` the image points ``uv`` (n, 2) fall in."""
    if not len(uv):
        return 0
    cells = np.floor(np.asarray(uv, float) / cell_px).astype(np.int64)
    return int(np.unique(cells[:, 0] * 1_000_003 + cells[:, 1]).size)


def _median_distance_px(uv_a: np.ndarray, uv_b: np.ndarray) -> float:
    """Median distance (px) between corresponding image points (n, 2); rows with a NaN are left out."""
    d = np.linalg.norm(uv_a - uv_b, axis=1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else np.inf

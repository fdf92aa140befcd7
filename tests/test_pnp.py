"""PnP + refinement on synthetic 2D-3D matches with a known pose, and the sliding-window BA glue."""

from __future__ import annotations

import numpy as np

from vo.backend.camera import project, stereo_camera
from vo.backend.pnp import estimate_pose, reprojection_errors_px
from vo.backend.window import Keyframe, LandmarkMap, SlidingWindow
from vo.config import BackendConfig
from vo.geometry import inv_T, make_T, rotation_angle, so3_exp, transform_points

CAM = stereo_camera(700.0, 700.0, 600.0, 180.0, 0.54)


def scene(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-12, 12, n), rng.uniform(-3, 2, n), rng.uniform(4, 40, n)])


def observe(T_w_c, points_w, rng, noise_px=0.0):
    uv, u_right = project(CAM, transform_points(inv_T(T_w_c), points_w))
    uv = uv + rng.normal(0, noise_px, uv.shape) if noise_px else uv
    u_right = u_right + rng.normal(0, noise_px, u_right.shape) if noise_px else u_right
    return uv, u_right


def test_pnp_recovers_pose_with_outliers_and_noise():
    rng = np.random.default_rng(1)
    pts = scene(rng, 300)
    T_true = make_T(so3_exp([0.02, -0.05, 0.01]), [0.3, -0.05, 1.2])
    uv, u_right = observe(T_true, pts, rng, noise_px=0.3)
    outliers = rng.choice(300, 90, replace=False)
    shift_px = rng.uniform(-60, 60, (90, 2))
    uv[outliers] += shift_px
    est = estimate_pose(pts, uv, u_right, CAM, BackendConfig(), np.eye(4))
    assert est.ok
    assert np.linalg.norm(est.T_w_c[:3, 3] - T_true[:3, 3]) < 0.02
    assert np.degrees(rotation_angle(est.T_w_c[:3, :3].T @ T_true[:3, :3])) < 0.05
    inl = np.ones(300, bool)
    inl[outliers] = False
    assert est.inlier[inl].mean() > 0.97
    assert est.inlier[outliers].mean() < 0.1
    # Every outlier moved well past the inlier threshold (stereo: 2 px * sqrt(1.5)) is rejected; the
    # few moved less than that may fit as well as an inlier does.
    far = np.linalg.norm(shift_px, axis=1) > 2 * BackendConfig().pnp_ransac_reproj_px * np.sqrt(1.5)
    assert far.sum() >= 85
    assert not est.inlier[outliers[far]].any(), np.flatnonzero(est.inlier[outliers[far]])


def test_pnp_exact_without_noise_for_each_solver():
    rng = np.random.default_rng(2)
    pts = scene(rng, 60)
    T_true = make_T(so3_exp([-0.01, 0.2, 0.0]), [-0.5, 0.1, 2.0])
    uv, u_right = observe(T_true, pts, rng)
    for method in ("p3p", "ap3p", "sqpnp", "epnp"):
        est = estimate_pose(pts, uv, u_right, CAM, BackendConfig(pnp_method=method), np.eye(4))
        assert est.ok, method
        assert np.abs(est.T_w_c - T_true).max() < 1e-6, method
        assert reprojection_errors_px(est.T_w_c, pts, uv, u_right, CAM).max() < 1e-4


def test_pnp_fails_cleanly_with_too_few_or_inconsistent_points():
    rng = np.random.default_rng(3)
    pts = scene(rng, 8)
    uv, ur = observe(np.eye(4), pts, rng)
    prior = make_T(np.eye(3), [1.0, 2.0, 3.0])
    est = estimate_pose(pts, uv, ur, CAM, BackendConfig(min_inliers=12), prior)
    assert not est.ok and np.array_equal(est.T_w_c, prior) and est.n_inliers == 0
    pts = scene(rng, 100)
    uv = rng.uniform([0, 0], [1200, 360], (100, 2))  # no consistent pose
    est = estimate_pose(pts, uv, None, CAM, BackendConfig(), np.eye(4))
    assert not est.ok


def test_sliding_window_ba_recovers_perturbed_keyframes_and_culls_outliers():
    rng = np.random.default_rng(4)
    pts = scene(rng, 200)
    lm = LandmarkMap(capacity=8)  # grows
    ids = lm.add(pts + rng.normal(0, 0.05, pts.shape))
    poses = [make_T(so3_exp([0, 0.01 * k, 0]), [0.0, 0.0, 1.0 * k]) for k in range(4)]
    win = SlidingWindow(size=3)
    bad_id = None
    for k, T in enumerate(poses):
        uv, ur = observe(T, pts, rng, noise_px=0.2)
        if k == 3:
            bad_id = ids[7]
            uv[7] += 40.0  # a gross outlier in the newest keyframe
        T_init = T if k == 1 else T @ make_T(so3_exp([0.001, -0.002, 0.001]), [0.03, -0.02, 0.05])
        win.add(Keyframe(k, T_init, ids.copy(), uv, ur))
    assert [kf.frame_index for kf in win.keyframes] == [1, 2, 3]  # oldest dropped
    stats = win.optimise(lm, CAM, huber_px=1.0, max_iters=10, min_observations=1, max_depth_m=100.0)
    assert stats is not None and stats.cost_final < stats.cost_initial
    for kf in win.keyframes:
        assert np.linalg.norm(kf.T_w_c[:3, 3] - poses[kf.frame_index][:3, 3]) < 0.01
        assert np.array_equal(win.final_poses[kf.frame_index], kf.T_w_c)
    assert bad_id not in set(win.latest.ids.tolist())
    # Landmarks start 5 cm off per axis; the close ones (well constrained by stereo) come back.
    close = pts[:, 2] < 15
    err = np.linalg.norm(lm.points_w[ids] - pts, axis=1)
    assert np.median(err[close]) < 0.02


def test_window_culls_ended_short_tracks_and_keeps_fresh_landmarks():
    rng = np.random.default_rng(5)
    pts = scene(rng, 120)
    lm = LandmarkMap()
    ids = lm.add(pts)
    win = SlidingWindow(size=3)
    poses = [make_T(np.eye(3), [0.0, 0.0, 1.0 * k]) for k in range(3)]
    for k, T in enumerate(poses):
        uv, ur = observe(T, pts, rng, noise_px=0.1)
        keep = np.ones(120, bool)
        if k > 0:
            keep[:10] = False  # landmarks 0-9: a track that ended after the first keyframe
        if k < 2:
            keep[110:] = False  # landmarks 110-119: new in the newest keyframe
        win.add(Keyframe(k, T, ids[keep], uv[keep], ur[keep]))
    win.optimise(lm, CAM, huber_px=1.0, max_iters=5, min_observations=2, max_depth_m=100.0)
    assert not lm.alive[ids[:10]].any()  # seen by one keyframe, track ended: culled
    assert lm.alive[ids[110:]].all()  # seen by the newest keyframe only: kept
    assert lm.alive[ids[10:110]].mean() > 0.95
    assert not np.isin(ids[:10], win.keyframes[0].ids).any()


def test_blas_threads_limits_and_restores():
    import scipy.linalg  # noqa: F401  (scipy bundles its own OpenBLAS)

    from vo.pipeline import _openblas_handles, blas_threads

    handles = _openblas_handles()
    before = [get() for _, get in handles]
    with blas_threads(1):
        assert all(get() == 1 for _, get in handles)
    assert [get() for _, get in handles] == before


def test_window_moves_single_view_landmarks_with_their_keyframe():
    # The newest keyframe enters the window with a pose 8 cm off (as a PnP pose the BA corrects);
    # its new landmarks were triangulated from that pose. After the BA they must sit where the
    # corrected keyframe sees them, or the next frame inherits the correction as spurious motion.
    rng = np.random.default_rng(8)
    pts = scene(rng, 150)
    lm = LandmarkMap()
    true = [make_T(np.eye(3), [0.0, 0.0, 1.2 * k]) for k in range(3)]
    shared = np.arange(100)
    ids = lm.add(pts[shared])
    win = SlidingWindow(size=3)
    for k in range(2):
        uv, ur = observe(true[k], pts[shared], rng)
        win.add(Keyframe(k, true[k], ids, uv, ur))
    T_off = true[2] @ make_T(so3_exp([0.0, 0.002, 0.0]), [0.01, 0.0, 0.08])
    cam_new = transform_points(inv_T(true[2]), pts[100:])  # what the keyframe's stereo measures
    new_ids = lm.add(transform_points(T_off, cam_new))  # placed from the erroneous pose
    uv, ur = observe(true[2], pts, rng)
    win.add(Keyframe(2, T_off, np.r_[ids, new_ids], uv, ur))
    win.optimise(lm, CAM, huber_px=1.0, max_iters=10, min_observations=2, max_depth_m=100.0)
    T_ba = win.keyframes[-1].T_w_c
    assert np.linalg.norm(T_ba[:3, 3] - true[2][:3, 3]) < 1e-3  # the BA corrected the keyframe...
    # ...and its single-view landmarks moved with it, back to their true positions.
    assert np.abs(lm.points_w[new_ids] - pts[100:]).max() < 0.05


def _truck_frame(rng, n_world, n_truck):
    """A static world and a truck ahead that moves with the camera: the camera went 1 m forward,
    the truck's matches stand still in the image (its landmarks are where the previous frame, the
    world frame here, saw them). Returns landmarks, observations and the true pose."""
    T_true = make_T(so3_exp([0.0, 0.004, 0.0]), [0.02, 0.0, 1.0])
    world = scene(rng, n_world)
    truck = np.column_stack([rng.uniform(-2, 2, n_truck), rng.uniform(-1.5, 1.0, n_truck),
                             rng.uniform(10, 11, n_truck)])
    uv_w, ur_w = observe(T_true, world, rng)
    uv_t, ur_t = observe(np.eye(4), truck, rng)
    return (np.vstack([world, truck]), np.vstack([uv_w, uv_t]), np.concatenate([ur_w, ur_t]), T_true)


def test_pnp_prefers_the_prior_group_over_an_object_that_outnumbers_the_world():
    """A truck that fills most of the view and moves with the camera gives RANSAC its largest
    consensus (a standing camera); the constant-velocity prior settles on the world's, which wins
    (``backend.pnp_prior_group_fraction``); with the rule off, RANSAC's standing camera comes out."""
    rng = np.random.default_rng(7)
    pts, uv, ur, T_true = _truck_frame(rng, 80, 320)
    T_prior = make_T(so3_exp([0.0, 0.003, 0.0]), [0.01, 0.0, 0.97])  # last step again
    est = estimate_pose(pts, uv, ur, CAM, BackendConfig(), T_prior)
    assert est.ok
    assert np.linalg.norm(est.T_w_c[:3, 3] - T_true[:3, 3]) < 1e-3
    assert est.inlier[:80].all() and not est.inlier[80:].any()
    off = estimate_pose(pts, uv, ur, CAM, BackendConfig(pnp_prior_group_fraction=0.0), T_prior)
    assert off.ok and np.linalg.norm(off.T_w_c[:3, 3]) < 0.1  # the truck's motion: standing still
    assert off.inlier[80:].mean() > 0.95


def test_pnp_weighs_each_group_by_the_view_it_covers_not_by_its_corners():
    """30 world matches spread over the view against 400 on the truck's small, rich patch (13x
    more; a count ratio would need 0.075): the world covers more cells of the view, so its pose wins."""
    rng = np.random.default_rng(9)
    pts, uv, ur, T_true = _truck_frame(rng, 30, 400)
    T_prior = make_T(so3_exp([0.0, 0.003, 0.0]), [0.01, 0.0, 0.97])
    est = estimate_pose(pts, uv, ur, CAM, BackendConfig(), T_prior)
    assert est.ok and np.linalg.norm(est.T_w_c[:3, 3] - T_true[:3, 3]) < 1e-3
    assert est.inlier[:30].all() and not est.inlier[30:].any()


def test_pnp_keeps_ransac_pose_when_a_wrong_prior_agrees_with_far_points_only():
    """A prior 1 m off in translation: far points fit it as well as the truth (they fit any
    translation), near points only the truth. The prior's consensus is a subset of RANSAC's, so
    RANSAC's pose stands; so it does on a static world whatever the prior."""
    rng = np.random.default_rng(8)
    far = np.column_stack([rng.uniform(-400, 400, 240), rng.uniform(-60, 10, 240),
                           rng.uniform(300, 900, 240)])
    near = scene(rng, 60)
    pts = np.vstack([far, near])
    T_true = make_T(so3_exp([0.0, 0.01, 0.0]), [0.0, 0.0, 1.0])
    uv, ur = observe(T_true, pts, rng, noise_px=0.1)
    for T_prior in (make_T(so3_exp([0.0, 0.01, 0.0]), [0.0, 0.0, 2.0]), np.eye(4)):
        est = estimate_pose(pts, uv, ur, CAM, BackendConfig(), T_prior, rng=np.random.default_rng(1))
        assert est.ok
        assert np.linalg.norm(est.T_w_c[:3, 3] - T_true[:3, 3]) < 0.01
        assert est.inlier[240:].mean() > 0.95

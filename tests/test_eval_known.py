"""Alignment, association and metrics on trajectories built in the test, with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vo.errors import InputError
from vo.eval.align import Alignment, align, sim3_scale, umeyama
from vo.eval.associate import associate, matching_time_indices
from vo.eval.metrics import Stats, ate, ate_rot_errors_deg, rpe, rpe_errors, rpe_pairs
from vo.geometry import make_T, so3_exp


def wiggly_trajectory(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """A non-planar path with turning orientation (n, 4, 4), so that every alignment is well posed."""
    s = np.linspace(0.0, 4.0 * np.pi, n)
    pos = np.stack([10.0 * np.cos(s / 2), 3.0 * np.sin(s), 0.5 * s + 0.2 * np.sin(3 * s)], axis=1)
    pos += rng.normal(scale=0.01, size=pos.shape)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(np.stack([0.1 * np.sin(s), s / 2, 0.05 * s], axis=1)).as_matrix()
    T[:, :3, 3] = pos
    return T


@pytest.fixture
def gt():
    return wiggly_trajectory(np.random.default_rng(7))


def left(G: np.ndarray, T: np.ndarray) -> np.ndarray:
    return np.einsum("ij,njk->nik", G, T)


def test_identity_gives_zero_everywhere(gt):
    for kind in ("none", "se3", "sim3", "origin"):
        s = ate(gt, gt, kind)
        assert s.rmse < 1e-12 and s.n == gt.shape[0]
    trans, rot = rpe(gt, gt)
    assert trans.max < 1e-12 and rot.max < 1e-5  # rotation angle of an identity via scipy


def test_pure_offset_is_recovered_exactly(gt):
    offset = np.array([3.0, -2.0, 0.5])
    est = gt.copy()
    est[:, :3, 3] += offset
    s_none = ate(gt, est, "none")
    np.testing.assert_allclose([s_none.min, s_none.max, s_none.rmse], np.linalg.norm(offset), rtol=1e-12)
    assert s_none.std < 1e-12
    a = align(gt, est, "se3")
    np.testing.assert_allclose(a.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(a.t, -offset, atol=1e-10)
    assert a.scale == 1.0
    assert ate(gt, est, "se3").rmse < 1e-10


def test_pure_scale_is_recovered_by_sim3_only(gt):
    est = gt.copy()
    est[:, :3, 3] *= 2.5
    a = align(gt, est, "sim3")
    assert a.scale == pytest.approx(1.0 / 2.5, rel=1e-12)
    np.testing.assert_allclose(a.R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(a.t, 0.0, atol=1e-10)
    assert ate(gt, est, "sim3").rmse < 1e-10
    assert ate(gt, est, "se3").rmse > 1.0  # a rigid fit cannot undo a scale
    # RPE after sim3 is scale-corrected: zero translation error.
    trans, _ = rpe(gt, a.apply(est))
    assert trans.max < 1e-10


@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 0, 0), (1, 1, 1)])
def test_pure_rotation_about_known_axis(gt, axis):
    angle_rad = np.deg2rad(30.0)
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    G = make_T(so3_exp(u * angle_rad), np.zeros(3))
    est = left(G, gt)  # the whole estimate rotated about the origin
    a = align(gt, est, "se3")
    np.testing.assert_allclose(a.R, G[:3, :3].T, atol=1e-12)
    np.testing.assert_allclose(a.t, 0.0, atol=1e-10)
    # Unaligned, every pose is off by exactly 30 degrees in rotation.
    rot = ate_rot_errors_deg(gt, est)
    np.testing.assert_allclose(rot, 30.0, rtol=1e-9)
    assert ate(gt, est, "se3").rmse < 1e-10


def test_general_similarity_round_trip(gt):
    rng = np.random.default_rng(3)
    R = Rotation.random(random_state=4).as_matrix()
    t, s = rng.normal(size=3) * 5, 0.37
    est = gt.copy()
    est[:, :3, :3] = np.einsum("ij,njk->nik", R, gt[:, :3, :3])
    est[:, :3, 3] = s * gt[:, :3, 3] @ R.T + t
    a = align(gt, est, "sim3")
    # est = S(gt) so the alignment is S^-1: scale 1/s, rotation R^T, translation -R^T t / s.
    assert a.scale == pytest.approx(1 / s, rel=1e-10)
    np.testing.assert_allclose(a.R, R.T, atol=1e-10)
    np.testing.assert_allclose(a.t, -R.T @ t / s, atol=1e-9)
    np.testing.assert_allclose(a.apply(est), gt, atol=1e-9)
    np.testing.assert_allclose(a.matrix() @ np.append(est[5, :3, 3], 1.0), np.append(gt[5, :3, 3], 1.0))


def test_origin_alignment_makes_first_poses_equal(gt):
    G = make_T(so3_exp([0.3, -0.2, 1.0]), [5.0, 1.0, -2.0])
    est = left(G, gt)
    est[100:, :3, 3] += 1.0  # later drift must not change an origin alignment
    a = align(gt, est, "origin")
    np.testing.assert_allclose(a.apply(est)[0], gt[0], atol=1e-12)
    np.testing.assert_allclose(a.R, G[:3, :3].T, atol=1e-12)


def test_align_on_first_frames_ignores_later_poses(gt):
    G = make_T(so3_exp([0.0, 0.5, 0.0]), [1.0, 2.0, 3.0])
    est = left(G, gt)
    est[60:, :3, 3] += np.array([4.0, 0.0, 0.0])  # diverges after frame 60
    a = align(gt, est, "se3", n_frames=60)
    np.testing.assert_allclose(a.R, G[:3, :3].T, atol=1e-10)
    aligned = a.apply(est)
    np.testing.assert_allclose(aligned[:60], gt[:60], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(aligned[60:, :3, 3] - gt[60:, :3, 3], axis=1), 4.0, rtol=1e-9)
    with pytest.raises(InputError, match="--align-frames 1"):
        align(gt, est, "se3", n_frames=1)


def test_umeyama_degenerate_points_are_an_input_error():
    x = np.zeros((10, 3))
    x[:, 0] = np.arange(10.0)  # all on a line
    with pytest.raises(InputError, match="degenerate"):
        umeyama(x, x + 1.0, with_scale=True)


def test_sim3_scale_is_umeyamas_and_a_straight_path_still_has_one():
    rng = np.random.default_rng(4)
    y = rng.normal(size=(40, 3)) * [10, 5, 1]
    R = Rotation.from_rotvec([0.2, -0.4, 0.9]).as_matrix()
    x = (y - [3.0, 1.0, 0.0]) @ R / 1.25  # y = 1.25 R x + t
    assert sim3_scale(x, y) == pytest.approx(umeyama(x, y, with_scale=True)[2], rel=1e-12)
    assert sim3_scale(x, y) == pytest.approx(1.25, rel=1e-12)
    line = np.outer(np.linspace(0, 40, 30), [0.0, 0.0, 1.0])  # a straight drive: no rotation fixed
    with pytest.raises(InputError, match="degenerate"):
        umeyama(line / 0.98, line, with_scale=True)
    assert sim3_scale(line / 0.98, line) == pytest.approx(0.98, rel=1e-12)
    assert sim3_scale(np.zeros((5, 3)), line[:5]) is None  # an estimate that never moves


def test_alignment_identity_and_dict():
    a = Alignment.identity()
    d = a.as_dict()
    assert d == {"type": "none", "scale": 1.0, "R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0]}


def test_rpe_known_per_step_error():
    # Ground truth moves 1 m along z a frame; the estimate 1.1 m: every 1-frame RPE is 0.1 m, and
    # every 3-frame RPE is 0.3 m; a constant 2 deg/frame extra yaw gives 2 deg rotation RPE.
    n = 31
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 2, 3] = np.arange(n)
    est = gt.copy()
    est[:, 2, 3] *= 1.1
    trans, rot = rpe(gt, est, 1, "f")
    np.testing.assert_allclose([trans.min, trans.max], 0.1, rtol=1e-9)
    assert trans.n == n - 1 and rot.max < 1e-6
    trans3, _ = rpe(gt, est, 3, "f")
    assert trans3.n == 10
    np.testing.assert_allclose(trans3.mean, 0.3, rtol=1e-9)
    est_rot = gt.copy()
    est_rot[:, :3, :3] = Rotation.from_euler("y", np.deg2rad(2.0) * np.arange(n)[:, None]).as_matrix()
    _, rot = rpe(gt, est_rot, 1, "f")
    np.testing.assert_allclose([rot.min, rot.max], 2.0, rtol=1e-9)


def test_rpe_pairs_in_metres_follow_the_estimate_path():
    # Steps of 0.4 m: the first pose whose path from the last chosen reaches 1 m is 3 frames on.
    n = 20
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = 0.4 * np.arange(n)
    i, j = rpe_pairs(T, 1.0, "m")
    assert i.tolist() == [0, 3, 6, 9, 12, 15] and j.tolist() == [3, 6, 9, 12, 15, 18]
    i, j = rpe_pairs(T, 2, "f")
    assert i.tolist() == list(range(0, 18, 2)) and j.tolist() == list(range(2, 20, 2))
    with pytest.raises(InputError, match="no pose pairs"):
        rpe_pairs(T, 100.0, "m")
    with pytest.raises(InputError, match="whole number"):
        rpe_pairs(T, 1.5, "f")
    with pytest.raises(InputError, match="delta unit"):
        rpe_errors(T, T, 1, "s")


def test_stats_are_evo_statistics():
    s = Stats.of(np.array([3.0, 4.0, 0.0, 1.0]))
    assert s == Stats(
        rmse=np.sqrt(26 / 4), mean=2.0, median=2.0, std=np.std([3, 4, 0, 1]), min=0.0, max=4.0, n=4
    )


def test_association_nearest_within_max_diff():
    ref = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    est = np.array([0.004, 0.195, 0.26, 0.395, 0.9])  # 0.26 is 0.04 from anything: dropped
    i_ref, i_est = associate(ref, est)
    assert i_ref.tolist() == [0, 2, 4] and i_est.tolist() == [0, 1, 3]
    # An offset shifts the estimate's stamps: 0.9 - 0.5 = 0.4 now matches, 0.26 - 0.5 does not.
    i_ref, i_est = associate(ref, est, t_max_diff_s=0.01, t_offset_s=-0.5)
    assert i_ref.tolist() == [4] and i_est.tolist() == [4]
    with pytest.raises(InputError, match="no matching timestamps"):
        associate(ref, est + 100.0)


def test_association_matches_evo_on_random_stamps():
    sync = pytest.importorskip("evo.core.sync", reason="evo is not installed")
    rng = np.random.default_rng(11)
    for trial in range(20):
        s1 = np.sort(rng.uniform(0, 10, rng.integers(5, 300)))
        s2 = np.sort(rng.uniform(-1, 11, rng.integers(5, 300)))
        if trial % 4 == 0:
            s2 = np.round(s2, 2)  # exact ties
        for max_diff, offset in ((0.01, 0.0), (0.05, 0.02), (0.2, -0.3)):
            a1, a2 = matching_time_indices(s1, s2, max_diff, offset)
            b1, b2 = sync.matching_time_indices(s1, s2, max_diff, offset)
            assert a1.tolist() == b1 and a2.tolist() == b2


def test_rotation_angles_match_scipy_rotvec_norm():
    # The definition evo uses: |Rotation.from_matrix(R).as_rotvec()|, also for slightly
    # non-orthonormal matrices (as read from files) and near 0 and pi.
    from vo.eval.metrics import rotation_angles_rad

    rng = np.random.default_rng(9)
    R = Rotation.random(500, random_state=3).as_matrix()
    small = Rotation.from_rotvec(rng.normal(scale=1e-6, size=(500, 3))).as_matrix()
    near_pi = Rotation.from_rotvec(
        np.array([0.0, 0.0, np.pi]) + rng.normal(scale=1e-3, size=(500, 3))
    ).as_matrix()
    for X in (
        R,
        R + rng.normal(scale=1e-6, size=R.shape),
        small,
        small + rng.normal(scale=1e-8, size=R.shape),
        near_pi,
    ):
        expected = np.linalg.norm(Rotation.from_matrix(X).as_rotvec(), axis=1)
        # 1e-14 rad: the rounding of orthogonalising a matrix whose entries carry 1e-16 (SVD or Newton)
        np.testing.assert_allclose(rotation_angles_rad(X), expected, rtol=1e-12, atol=1e-14)
    assert rotation_angles_rad(np.eye(3))[0] == 0.0


def test_rpe_pairs_in_metres_match_evo_filter():
    filters = pytest.importorskip("evo.core.filters", reason="evo is not installed")
    rng = np.random.default_rng(12)
    n = 400
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.cumsum(rng.normal(scale=0.3, size=(n, 3)) * rng.uniform(0, 1, size=(n, 1)), axis=0)
    T[50:60, :3, 3] = T[50, :3, 3]  # standing still for a while
    for delta_m in (0.2, 1.0, 3.7, 25.0):
        i, j = rpe_pairs(T, delta_m, "m")
        theirs = filters.filter_pairs_by_path(list(T), delta_m, 0.1 * delta_m, all_pairs=False)
        assert list(zip(i.tolist(), j.tolist(), strict=True)) == theirs


def test_nearest_rotation_is_the_svd_polar_factor():
    from vo.eval.metrics import nearest_rotation

    rng = np.random.default_rng(13)
    near = Rotation.random(300, random_state=5).as_matrix() + rng.normal(scale=1e-5, size=(300, 3, 3))
    far = rng.normal(size=(50, 3, 3))
    far[np.linalg.det(far) < 0] *= -1.0  # positive determinant, far from any rotation
    for M in (near, far):
        U, _, Vt = np.linalg.svd(M)
        np.testing.assert_allclose(nearest_rotation(M), U @ Vt, atol=1e-13)

"""SE(3)/SO(3) helpers: inverses, exp/log, quaternion conventions (xyzw, w >= 0)."""

from __future__ import annotations

import numpy as np
import pytest

from vo.geometry import (
    R_from_quat_xyzw,
    inv_T,
    is_rotation,
    make_T,
    quat_xyzw_from_R,
    rotation_angle,
    se3_power,
    so3_exp,
    so3_log,
    transform_points,
)


def test_exp_log_round_trip_and_angle():
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, 3.0) / np.linalg.norm(w)
        R = so3_exp(w)
        assert is_rotation(R, 1e-12)
        np.testing.assert_allclose(so3_log(R), w, atol=1e-10)
        assert rotation_angle(R) == pytest.approx(np.linalg.norm(w), abs=1e-7)


def test_inverse_of_stack_and_points():
    rng = np.random.default_rng(4)
    T = np.stack([make_T(so3_exp(rng.normal(size=3)), rng.normal(size=3)) for _ in range(5)])
    np.testing.assert_allclose(inv_T(T) @ T, np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    p = rng.normal(size=(7, 3))
    np.testing.assert_allclose(transform_points(inv_T(T[0]), transform_points(T[0], p)), p, atol=1e-12)


def test_quaternion_order_is_xyzw():
    # 90 degrees about z: q = (0, 0, sin 45, cos 45) in x, y, z, w order.
    R = so3_exp([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(quat_xyzw_from_R(R), [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12)
    np.testing.assert_allclose(R_from_quat_xyzw([0, 0, np.sqrt(0.5), np.sqrt(0.5)]), R, atol=1e-12)
    assert quat_xyzw_from_R(so3_exp([0, 0, 3.0]))[3] >= 0


def test_is_rotation_rejects_scaled_and_reflected():
    assert not is_rotation(np.eye(3) * 1.01)
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))


def test_nearest_rigid_projects_a_drifted_rotation_back_onto_so3():
    """Round-off (or a scale) accumulated in the rotation block is removed; translation is kept, a
    true rotation is returned unchanged, a reflection becomes the nearest proper rotation."""
    from vo.geometry import make_T, nearest_rigid, so3_exp

    R = so3_exp(np.array([0.3, -0.2, 0.1]))
    T = make_T(R, np.array([1.0, 2.0, 3.0]))
    assert np.allclose(nearest_rigid(T), T, atol=1e-15)
    drifted = T.copy()
    drifted[:3, :3] *= 1.001
    drifted[3] = (1e-9, 0.0, 0.0, 1.0)
    out = nearest_rigid(drifted)
    assert np.allclose(out[:3, :3], R, atol=1e-12) and np.allclose(out[:3, 3], T[:3, 3])
    assert np.array_equal(out[3], [0.0, 0.0, 0.0, 1.0])
    flipped = T.copy()
    flipped[:3, 2] *= -1.0
    assert np.linalg.det(nearest_rigid(flipped)[:3, :3]) > 0.999



def test_se3_power_is_the_scaled_screw_motion():
    rng = np.random.default_rng(4)
    for _ in range(10):
        T = make_T(so3_exp(rng.normal(size=3) * 0.5), rng.normal(size=3))
        np.testing.assert_allclose(se3_power(T, 1.0), T, atol=1e-12)
        np.testing.assert_allclose(se3_power(T, 2.0), T @ T, atol=1e-12)
        np.testing.assert_allclose(se3_power(T, 3.0), T @ T @ T, atol=1e-12)
        half = se3_power(T, 0.5)
        np.testing.assert_allclose(half @ half, T, atol=1e-12)
        np.testing.assert_allclose(se3_power(T, 0.0), np.eye(4), atol=1e-12)
    pure = make_T(np.eye(3), np.array([0.3, -0.1, 2.0]))  # a translation scales as it is
    np.testing.assert_allclose(se3_power(pure, 2.5)[:3, 3], 2.5 * pure[:3, 3], atol=1e-12)

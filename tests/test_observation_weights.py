"""Per-observation weights (``frontend.fb_weight_px``): the forward-backward distance of a track
sets the weight of its observation in PnP refinement and bundle adjustment (issue 7)."""

from __future__ import annotations

import numpy as np
import pytest

from vo.backend.ba import bundle_adjust, refine_pose
from vo.backend.ba_synth import make_window, perturb_pose, pose_errors
from vo.config import FrontendConfig, load_config
from vo.errors import InputError
from vo.frontend import Tracks
from vo.frontend.flow import fb_weight
from vo.frontend.track import build_pyramid, track_points


def _biased_window(seed: int, bias_px: float = 0.8, frac: float = 0.2):
    """A noise-free window in which ``frac`` of the landmarks drift: their observations in the
    free keyframes are moved by ``bias_px`` along +v (below the chi-square test, as a drifting
    LK track is): the solution is pulled unless those observations are down-weighted."""
    rng = np.random.default_rng(seed)
    w = make_window(rng, n_kf=5, n_points=400, noise_px=0.0, outlier_frac=0.0, mono_frac=0.0)
    drift = rng.random(len(w.points_w_true)) < frac
    bad = drift[w.obs_pt] & ~w.fixed[w.obs_kf]
    uv = w.obs_uv.copy()
    uv[bad, 1] += bias_px
    return w, uv, bad


def _ba(w, uv, **kw):
    return bundle_adjust(w.T_w_c_init, w.fixed, w.points_w_init, w.obs_kf, w.obs_pt, uv, w.obs_u_right,
                         w.cam, max_iters=20, **kw)


def test_unit_weights_give_the_unweighted_solution_bit_for_bit():
    w, uv, _ = _biased_window(0)
    a = _ba(w, uv)
    b = _ba(w, uv, obs_weight=np.ones(len(uv)))
    assert np.array_equal(a.T_w_c, b.T_w_c) and np.array_equal(a.points_w, b.points_w)
    sel = w.obs_kf == 3
    T0 = perturb_pose(w.T_w_c_true[3], np.random.default_rng(1), 0.05, np.deg2rad(0.5))
    args = (T0, w.points_w_true[w.obs_pt[sel]], uv[sel], w.obs_u_right[sel], w.cam)
    Ta, _ = refine_pose(*args)
    Tb, _ = refine_pose(*args, weight=np.ones(int(sel.sum())))
    assert np.array_equal(Ta, Tb)


def test_down_weighted_drifting_observations_pull_the_window_less():
    w, uv, bad = _biased_window(2)
    assert 0.1 < bad.mean() < 0.3
    plain = _ba(w, uv)
    weights = np.where(bad, 0.01, 1.0)
    weighted = _ba(w, uv, obs_weight=weights)
    t0, r0 = pose_errors(plain.T_w_c, w.T_w_c_true)
    t1, r1 = pose_errors(weighted.T_w_c, w.T_w_c_true)
    assert r0.max() > 1e-4  # the drift really moves the unweighted solution (> 0.006 deg)
    assert r1.max() < r0.max() / 5 and t1.max() < t0.max() / 5
    # the chi-square test is on the unweighted residuals: 0.8 px is an inlier either way
    assert weighted.inlier[bad].all() and plain.inlier[bad].all()


def test_down_weighted_points_pull_the_refined_pose_less():
    w = make_window(np.random.default_rng(3), n_kf=5, n_points=400, noise_px=0.0, outlier_frac=0.0,
                    mono_frac=0.0)
    sel = w.obs_kf == 4
    rng = np.random.default_rng(4)
    drift = rng.random(int(sel.sum())) < 0.3
    uv = w.obs_uv[sel].copy()
    uv[drift] += [0.8, 0.4]
    T_true = w.T_w_c_true[4]
    T0 = perturb_pose(T_true, rng, 0.05, np.deg2rad(0.5))
    args = (T0, w.points_w_true[w.obs_pt[sel]], uv, w.obs_u_right[sel], w.cam)
    T_plain, _ = refine_pose(*args)
    T_w, _ = refine_pose(*args, weight=np.where(drift, 0.01, 1.0))
    t0, r0 = pose_errors(T_plain[None], T_true[None])
    t1, r1 = pose_errors(T_w[None], T_true[None])
    assert r0[0] > 1e-4 or t0[0] > 1e-3  # the drift really moves the unweighted pose
    assert r1[0] < r0[0] / 5 and t1[0] < t0[0] / 5


@pytest.mark.parametrize("bad", [np.zeros(3), -np.ones(3), np.full(3, np.nan), np.ones(2)])
def test_bad_weights_are_refused(bad):
    w, uv, _ = _biased_window(5)
    with pytest.raises(InputError, match="obs_weight"):
        _ba(w, uv, obs_weight=np.resize(bad, len(uv)) if bad.size == 3 else bad)
    sel = np.flatnonzero(w.obs_kf == 2)[:3]
    with pytest.raises(InputError, match="weight"):
        refine_pose(w.T_w_c_true[2], w.points_w_true[w.obs_pt[sel]], uv[sel], None, w.cam, weight=bad)


def test_fb_weight_model():
    fb = np.array([0.0, 0.035, 0.07, 0.2])
    np.testing.assert_allclose(fb_weight(fb, 0.035), [1.0, 0.25, 1.0 / 9.0, (0.035 / 0.235) ** 2])
    assert fb_weight(fb, 0.0) is None
    # monotone: a track that returns worse weighs less
    assert np.all(np.diff(fb_weight(np.linspace(0, 0.2, 50), 0.035)) < 0)


def test_track_points_reports_the_forward_backward_distance():
    import cv2

    rng = np.random.default_rng(9)
    img = cv2.GaussianBlur((rng.random((120, 160)) * 255).astype(np.float32), (0, 0), 1.5)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    M = np.float32([[1, 0, 0.4], [0, 1, -0.3]])
    dst = cv2.warpAffine(img, M, (160, 120), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    cfg = FrontendConfig()
    grid = np.meshgrid(np.arange(30, 130, 12), np.arange(30, 90, 12))
    uv = np.stack(grid, -1).reshape(-1, 2).astype(np.float32)
    a, b = build_pyramid(img, cfg), build_pyramid(dst, cfg)
    uv1, ok = track_points(a, b, uv, cfg)
    uv2, ok2, fb = track_points(a, b, uv, cfg, with_fb=True)
    assert np.array_equal(uv1, uv2) and np.array_equal(ok, ok2)
    assert ok.mean() > 0.9 and np.all(fb[ok] <= cfg.fb_max_px) and np.all(fb >= 0)
    _, _, fb0 = track_points(a, b, uv[:0], cfg, with_fb=True)
    assert fb0.shape == (0,)


def test_weights_follow_subset_and_concat():
    t = Tracks(np.arange(4), np.zeros((4, 2), np.float32), np.zeros(4), None, np.array([1.0, 0.5, 0.25, 0.1]))
    u = Tracks(np.arange(4, 6), np.zeros((2, 2), np.float32), np.zeros(2))
    np.testing.assert_array_equal(t.subset(np.array([3, 1])).weight, [0.1, 0.5])
    np.testing.assert_array_equal(t.concat(u).weight, [1.0, 0.5, 0.25, 0.1, 1.0, 1.0])
    assert u.concat(u).weight is None


def test_config_key():
    assert load_config(None, []).frontend.fb_weight_px == 0.035
    assert load_config(None, ["frontend.fb_weight_px=0"]).frontend.fb_weight_px == 0.0
    with pytest.raises(InputError, match="fb_weight_px"):
        load_config(None, ["frontend.fb_weight_px=-0.1"])

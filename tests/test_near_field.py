"""Stereo on near surfaces: the nearest accepted depth follows the rig (its baseline, as ORB-SLAM2
bounds its stereo search), not a guess in metres about the data.

With the old fixed 1 m a 0.11 m rig (EuRoC's) rejected every match above 50 px of disparity: a desk
or a shelf at an arm's length lost all its stereo points. On the near-field probe of
docs/vo_config.md (a 3 x 2.6 m room, median depth 1.3 m) the ATE was 0.0552 m against VISO2-S's
0.0223 m; with the bound at the baseline 0.0015 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from vo.backend.camera import stereo_camera
from vo.config import FrontendConfig, StereoConfig, VOConfig, config_from_dict
from vo.errors import InputError
from vo.frontend.stereo import disparity_bounds_px, match_stereo_lk, min_depth_for
from vo.frontend.track import build_pyramid

EUROC_LIKE = dict(fx=458.654, fy=457.296, cx=367.215, cy=248.375, baseline_m=0.11)


def _cam(**kw):
    p = {**EUROC_LIKE, **kw}
    return stereo_camera(p["fx"], p["fy"], p["cx"], p["cy"], p["baseline_m"])


def test_the_nearest_depth_is_the_baseline_unless_set():
    cam = _cam()
    assert StereoConfig().min_depth_m is None
    assert min_depth_for(cam, StereoConfig()) == pytest.approx(0.11, abs=1e-15)
    lo, hi = disparity_bounds_px(cam, StereoConfig())
    assert hi == pytest.approx(cam.fx, rel=1e-12)  # rays meeting at 45 degrees at most
    assert min_depth_for(cam, StereoConfig(min_depth_m=1.0)) == 1.0
    assert disparity_bounds_px(cam, StereoConfig(min_depth_m=1.0))[1] == pytest.approx(cam.fx * 0.11)
    kitti = stereo_camera(707.0912, 707.0912, 601.8873, 183.1104, 0.5372)
    assert disparity_bounds_px(kitti, StereoConfig())[1] == pytest.approx(707.0912)


@pytest.mark.parametrize("value,expected", [("auto", None), (None, None), (0.3, 0.3), (2, 2.0)])
def test_min_depth_accepts_auto_or_a_number(value, expected):
    cfg = config_from_dict({"stereo": {"min_depth_m": value}})
    assert cfg.stereo.min_depth_m == expected
    assert VOConfig().to_dict()["stereo"]["min_depth_m"] is None


@pytest.mark.parametrize("value,words", [
    ("near", "expected a number or auto"), (True, "expected a number or auto"), (-1.0, "must be > 0"),
    (0.0, "must be > 0"), (70.0, "min_depth_m < max_depth_m"),
    (float("nan"), "expected a finite number or auto, got nan"), (float("inf"), "expected a finite number"),
])
def test_bad_min_depth_is_one_line_naming_the_key(value, words):
    with pytest.raises(InputError) as e:
        config_from_dict({"stereo": {"min_depth_m": value, "max_depth_m": 60.0}}, source="cfg.yaml")
    msg = str(e.value)
    assert "stereo." in msg and words in msg and "\n" not in msg


def _textured_pair(disparity_px: float, w: int = 320, h: int = 160, seed: int = 3):
    """A fronto-parallel textured plane seen by a rectified pair: right(u - d) = left(u)."""
    import cv2

    rng = np.random.default_rng(seed)
    big = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + 200)).astype(np.float32), (0, 0), 1.6)
    big = cv2.normalize(big, None, 10, 245, cv2.NORM_MINMAX)
    xs = np.arange(w, dtype=np.float32)
    ys = np.arange(h, dtype=np.float32)
    mx, my = np.meshgrid(xs, ys)
    left = cv2.remap(big, mx + 150, my, cv2.INTER_CUBIC)
    right = cv2.remap(big, mx + 150 + disparity_px, my, cv2.INTER_CUBIC)
    return np.rint(left).astype(np.uint8), np.rint(right).astype(np.uint8)


def test_a_surface_at_half_a_metre_keeps_its_stereo_points():
    cam = _cam()
    d = 84.0  # z = 0.60 m: beyond the old 1 m bound (50 px); a whole pixel, so no resampling
    left, right = _textured_pair(d)
    lp, rp = build_pyramid(left, FrontendConfig()), build_pyramid(right, FrontendConfig())
    g = np.stack(np.meshgrid(np.arange(120, 300, 12.0), np.arange(30, 130, 12.0)), -1).reshape(-1, 2)
    guess = np.full(len(g), d + 1.5)  # a landmark's depth, 1.5 px off
    u_auto = match_stereo_lk(lp, rp, g, cam, FrontendConfig(), StereoConfig(), guess)
    ok = np.isfinite(u_auto)
    assert ok.mean() > 0.9
    assert np.abs((g[ok, 0] - u_auto[ok]) - d).max() < 0.02  # the true disparity, to 0.02 px
    u_1m = match_stereo_lk(lp, rp, g, cam, FrontendConfig(), StereoConfig(min_depth_m=1.0), guess)
    assert not np.isfinite(u_1m).any()  # a metric bound about the data rejects every one


NEAR_ROOM = [
    "lidar.enabled=false",
    "world.room_size_m=[3.0, 2.6, 2.4]",
    "world.n_shelves=3",
    "world.n_boxes=10",
    "world.n_posters=10",
    "world.furniture_clearance_m=0.25",
    "trajectory.duration_s=20.0",
    "trajectory.center_m=[0.0, 0.0, 1.1]",
    "trajectory.position_amplitude_m=[0.5, 0.4, 0.15]",
    "trajectory.pitch_offset_deg=25.0",
]


@pytest.fixture(scope="module")
def near_room(tmp_path_factory):
    from synth.cli import main as synth_main
    from tests.conftest import SCENES

    root = tmp_path_factory.mktemp("near_room") / "data"
    argv = ["render", str(SCENES / "indoor_handheld.yaml"), "--out", str(root), "--seed", "3", "--quiet",
            "--frames", "60"]
    for s in NEAR_ROOM:
        argv += ["--set", s]
    assert synth_main(argv) == 0
    return root


def test_vo_in_a_small_room_uses_the_near_points(near_room):
    """A hand-held EuRoC-like rig 0.3-2 m from the walls and furniture of a small room, the shipped
    indoor scene made small (the first 60 frames of the probe): with the bound at 1 m the VO cannot
    even start (too few stereo points: the probe's first 50 frames lost), with the default it loses
    nothing and stays within millimetres."""
    import cv2

    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.eval.metrics import ate
    from vo.pipeline import run_sequence

    depth = cv2.imread(str(near_room / "sequences/00/depth_0/000050.png"), cv2.IMREAD_UNCHANGED) / 256.0
    assert (depth[depth > 0] < 1.0).mean() > 0.1  # a tenth of the view nearer than 1 m
    ds = open_sequence(near_room, "00")
    gt = read_kitti_poses(near_room / "poses" / "00.txt")
    auto = run_sequence(ds, VOConfig(), "stereo")
    old = run_sequence(ds, config_from_dict({"stereo": {"min_depth_m": 1.0}}), "stereo")
    assert auto.stats_dict()["effective"]["stereo"]["min_depth_m"] == pytest.approx(0.11)
    assert auto.stats_dict()["effective"]["stereo"]["min_depth_m_auto"] is True
    e_auto = ate(gt, auto.T_c0_ci, align="se3").rmse
    e_old = ate(gt, old.T_c0_ci, align="se3").rmse
    assert not auto.lost.any(), [f.index for f in auto.frames if f.lost]
    assert old.lost[:10].all()  # the old bound: no start
    assert e_auto <= 0.003 and e_auto < 0.1 * e_old, (e_auto, e_old)


def test_the_far_bounds_are_60_m_or_the_disparity_floor():
    from vo.frontend.stereo import max_depth_for, max_stereo_depth_for

    cam = _cam()
    assert (max_depth_for(cam, StereoConfig()), max_stereo_depth_for(cam, StereoConfig())) == (60.0, 60.0)
    auto = config_from_dict({"stereo": {"max_depth_m": "auto", "max_stereo_depth_m": "auto"}}).stereo
    assert max_depth_for(cam, auto) == pytest.approx(cam.fx * 0.11)  # disparity 1 px: 50.5 m
    assert max_stereo_depth_for(cam, auto) == max_depth_for(cam, auto)
    assert disparity_bounds_px(cam, auto)[0] == 1.0
    half = config_from_dict({"stereo": {"max_depth_m": "auto", "min_disparity_px": 2.0}}).stereo
    assert max_depth_for(cam, half) == pytest.approx(cam.fx * 0.11 / 2.0)
    assert max_stereo_depth_for(cam, half) == 60.0


def test_a_nearest_depth_beyond_the_farthest_on_this_rig_is_one_line(tmp_path):
    from vo.pipeline import Estimator

    stereo = {"min_depth_m": 55.0, "max_depth_m": "auto", "max_stereo_depth_m": 70.0}
    cfg = config_from_dict({"stereo": stereo, "descriptor": {"max_stereo_depth_m": 70.0}})  # valid as written
    with pytest.raises(InputError) as e:
        Estimator(cfg, _cam())  # but this rig's disparity floor lies at 50.5 m
    assert "stereo.min_depth_m" in str(e.value) and "stereo.max_depth_m" in str(e.value)
    assert "\n" not in str(e.value)

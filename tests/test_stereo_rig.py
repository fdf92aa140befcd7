"""What the stereo front end measures of the rig at every match and applies to the next ones: the
right / left brightness ratio (``frontend.lk_photometric_stereo: rig``, the default), so that a
right camera darker than the left one does not bias the disparities, and the row offset of the
matches, so that a pair rectified a pixel or two off keeps its stereo points (docs/vo_config.md,
"Left / right gain" and "Row offset")."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_frontend_track import CAM, grid_points, shifted, texture

from vo.config import FrontendConfig, StereoConfig, VOConfig
from vo.dataset import StereoFrame
from vo.frontend import Tracks
from vo.frontend.flow import RIG_DY_DEADBAND_PX, FlowFrontend, FlowView
from vo.frontend.stereo import match_stereo_lk
from vo.frontend.track import build_pyramid

DISPARITY = 12.35


def pair(right_gain: float, seed: int = 9, dy: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A textured left image and its right image at DISPARITY px, the right one times ``right_gain``
    (before 8-bit rounding, as a camera with another gain or exposure would record it) and ``dy`` px
    lower (a pair rectified that far off)."""
    base = texture(np.random.default_rng(seed))
    right = shifted(base, -DISPARITY, dy)
    lo, hi = float(base.min()), float(base.max())

    def u8(img: np.ndarray, gain: float) -> np.ndarray:
        return np.clip(((img - lo) / (hi - lo) * 200 + 30) * gain, 0, 255).round().astype(np.uint8)

    return u8(base, 1.0), u8(right, right_gain)


def match(frontend: FlowFrontend, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The front end's stereo match of the grid points (their disparities, NaN where unmatched)."""
    frame = StereoFrame(index=0, t_s=0.0, left=left, right=right)
    view = FlowView(frame, build_pyramid(left, frontend.cfg.frontend))
    uv = grid_points()
    tracks = Tracks(np.arange(len(uv)), uv, np.full(len(uv), np.nan))
    return uv[:, 0] - frontend.stereo(view, tracks, None).u_right


def frontend(photometric: str = "rig") -> FlowFrontend:
    cfg = VOConfig(frontend=replace(FrontendConfig(), lk_photometric_stereo=photometric),
                   stereo=StereoConfig(min_depth_m=1.0, max_depth_m=60.0))
    return FlowFrontend(cfg, CAM)


@pytest.mark.parametrize("gain", [0.9, 0.95, 1.08])
def test_a_darker_or_brighter_right_camera_does_not_bias_the_disparities(gain):
    left, right = pair(gain)
    rig, plain = frontend("rig"), frontend("none")
    for _ in range(3):  # keyframes: the first measures the gain (and matches again with it)
        d_rig = match(rig, left, right)
    d_plain = match(plain, left, right)
    assert rig.rig_gain == pytest.approx(gain, abs=0.004) and rig.applied_rig_gain() == rig.rig_gain
    assert np.isfinite(d_rig).mean() > 0.9
    err_rig = np.nanmedian(np.abs(d_rig - DISPARITY))
    err_plain = np.nanmedian(np.abs(d_plain - DISPARITY))
    # measured: 0.006-0.009 px with the rig's gain, 0.06-0.14 px without it
    assert err_rig < 0.02
    assert err_plain > 3 * err_rig
    # the same accuracy as a pair without any gain difference
    assert err_rig < np.nanmedian(np.abs(match(frontend("none"), *pair(1.0)) - DISPARITY)) + 0.01


def test_within_the_deadband_the_matches_are_exactly_those_of_none():
    left, right = pair(1.004)
    rig, plain = frontend("rig"), frontend("none")
    for _ in range(2):
        np.testing.assert_array_equal(match(rig, left, right), match(plain, left, right))
    assert rig.rig_gain == pytest.approx(1.004, abs=0.004) and rig.applied_rig_gain() == 1.0


def test_the_running_gain_is_the_median_of_the_last_matches():
    rig = frontend("rig")
    assert rig.rig_gain is None and rig.applied_rig_gain() == 1.0
    rig.rig_gains = [0.5] * 4 + [0.9] * 9  # older outliers fall out of the window
    assert rig.rig_gain == 0.9
    rig.rig_gains = [0.9] * 5 + [2.0] * 4  # a minority of wrong measurements does not move it
    assert rig.rig_gain == 0.9


def test_rig_is_a_stereo_model_only():
    from vo.config import load_config
    from vo.errors import InputError

    assert load_config(None, ["frontend.lk_photometric_stereo=rig"]).frontend.lk_photometric_stereo == "rig"
    with pytest.raises(InputError, match="frontend.lk_photometric"):
        load_config(None, ["frontend.lk_photometric=rig"])


@pytest.mark.parametrize("dy", [1.5, -2.0, 3.25])
def test_a_pair_rectified_pixels_off_keeps_its_stereo_points(dy):
    left, right = pair(1.0, dy=dy)
    fe = frontend()
    first = match(fe, left, right)
    assert fe.rig_dy == pytest.approx(dy, abs=0.02) and fe.applied_rig_dy() == fe.rig_dy
    later = match(fe, left, right)
    for d in (first, later):
        assert np.isfinite(d).mean() > 0.9
        assert np.nanmedian(np.abs(d - DISPARITY)) < 0.02
    # the check around 0 alone (what ran before) loses most of them
    fcfg, scfg = fe.cfg.frontend, fe.cfg.stereo
    u = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), grid_points(), CAM, fcfg, scfg)
    assert np.isfinite(u).mean() < 0.5


def test_on_a_rectified_pair_the_wide_first_match_keeps_exactly_the_points_of_the_check_around_0():
    left, right = pair(1.0)
    fe = frontend("none")
    d = match(fe, left, right)
    assert abs(fe.rig_dy) < RIG_DY_DEADBAND_PX and fe.applied_rig_dy() == 0.0
    fcfg, scfg = fe.cfg.frontend, fe.cfg.stereo
    uv = grid_points()
    u = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), uv, CAM, fcfg, scfg)
    np.testing.assert_array_equal(d, uv[:, 0] - u)


class OnePair:
    """A one-frame sequence of the pair (``left``, ``right``) with a 0.5 m rig, for ``vo.faults``."""

    times_s = np.zeros(1)

    def __init__(self, left: np.ndarray, right: np.ndarray):
        from vo.kitti_format import Calib

        self.left, self.right = left, right
        self.calib = Calib(np.eye(3, 4), np.eye(3, 4) - np.array([[0, 0, 0, 0.5], [0] * 4, [0] * 4]))

    def __len__(self):
        return 1

    def load(self, i):
        return StereoFrame(index=i, t_s=0.0, left=self.left, right=self.right)


def test_the_rig_perturbations_change_only_the_right_image():
    """``Faults.right_gain`` / ``right_row_shift_px`` (benchmarks/bench_rig_faults.py): the right
    image times the gain (rounded, clipped), moved down by whole rows with the edge row repeated."""
    from vo.errors import InputError
    from vo.faults import Faults, apply_faults

    rng = np.random.default_rng(1)
    left = rng.integers(0, 256, (6, 5), dtype=np.uint8)
    right = rng.integers(0, 256, (6, 5), dtype=np.uint8)
    base = OnePair(left, right)
    f = apply_faults(base, Faults(right_gain=0.9, right_row_shift_px=2)).load(0)
    np.testing.assert_array_equal(f.left, left)
    scaled = np.clip(np.rint(right * 0.9), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(f.right[2:], scaled[:-2])
    np.testing.assert_array_equal(f.right[:2], np.repeat(scaled[:1], 2, axis=0))
    up = apply_faults(base, Faults(right_row_shift_px=-1)).load(0)
    np.testing.assert_array_equal(up.right[:-1], right[1:])
    np.testing.assert_array_equal(up.right[-1], right[-1])
    for bad in (dict(right_gain=0.0), dict(right_gain=float("nan")), dict(right_row_shift_px=1.5),
                dict(right_col_shift_px=float("nan")), dict(right_col_shift_px=9.0)):
        with pytest.raises(InputError, match="right_"):
            Faults(**bad)


@pytest.mark.parametrize("px", [0.3, -0.5, 1.0])
def test_the_column_shift_fault_adds_exactly_its_pixels_to_every_disparity(px):
    """``Faults.right_col_shift_px`` (a disparity offset, ``bench_rig_faults.py --cols``): the right
    image moved left by ``px``, so the measured disparities grow by ``px`` (within the 0.02 px that
    LK's own sub-pixel bias moves between the two phases), and on band-limited content the shifted
    image is the content sampled at ``u + px`` (to rounding)."""
    from vo.faults import Faults, apply_faults

    left, right = pair(1.0)
    base = OnePair(left, right)
    f = apply_faults(base, Faults(right_col_shift_px=px)).load(0)
    np.testing.assert_array_equal(f.left, left)
    d0, d = match(frontend("none"), left, right), match(frontend("none"), left, f.right)
    ok = np.isfinite(d0) & np.isfinite(d)
    assert ok.mean() > 0.9
    assert np.median(d[ok] - d0[ok]) == pytest.approx(px, abs=0.02)
    assert apply_faults(base, Faults(right_col_shift_px=0.0)).load(0).right is right

    from vo.faults import shift_cols

    rng = np.random.default_rng(2)
    u, v = np.arange(200.0)[None, :], np.arange(40.0)[:, None]
    waves = [(rng.uniform(0.01, 0.3), rng.uniform(0.0, 0.2), rng.uniform(0, 2 * np.pi)) for _ in range(20)]

    def content(du):
        return 128 + sum(10.0 * np.cos(2 * np.pi * (fu * (u + du) + fv * v) + ph) for fu, fv, ph in waves)

    moved = shift_cols(np.rint(content(0.0)).astype(np.uint8), px).astype(float)
    err = (moved - content(px))[:, 20:-20]  # away from the mirrored edges
    assert np.sqrt(np.mean(err**2)) < 0.45  # 8-bit rounding twice: 0.41 rms (OpenCV's bicubic: 0.79-0.87)


def test_bench_rig_faults_refuses_an_unknown_key(capsys):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_rig_faults

    assert bench_rig_faults.main(["nowhere", "--set", "frontend.no_such_key=1"]) == 2
    assert "frontend.no_such_key" in capsys.readouterr().err

"""The constant-velocity prediction (``vo.pipeline.KeyframeRelativeTrajectory``) counts time, not
frames, when the timestamps say that frames were dropped or the rate changed, and is exactly the
whole-step prediction when they do not (every render, KITTI's jittered camera clock)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from vo.geometry import make_T, se3_power, so3_exp
from vo.pipeline import PREDICT_TIME_TOL, KeyframeRelativeTrajectory


def stepped(times_s) -> tuple[KeyframeRelativeTrajectory, np.ndarray]:
    """A trajectory model that saw good frames 0, 1 at ``times_s`` moving by one step ``V``."""
    V = make_T(so3_exp([0.01, 0.05, -0.002]), np.array([0.02, -0.01, 1.1]))
    traj = KeyframeRelativeTrajectory()
    traj._init_trajectory()
    T0 = make_T(so3_exp([0.0, 0.3, 0.0]), np.array([1.0, 0.0, 2.0]))
    traj._step_to(0, T0, times_s[0])
    traj._step_to(1, T0 @ V, times_s[1])
    return traj, V


def test_whole_steps_predict_exactly_as_frame_counts():
    traj, V = stepped([0.0, 0.1])
    for index, t in ((2, 0.2), (3, 0.3), (2, 0.1 + 0.1 * (1 + 0.9 * PREDICT_TIME_TOL))):
        want = traj.T_w_last @ np.linalg.matrix_power(traj.V, index - 1)
        assert np.array_equal(traj._predict(index, t), want)
    # Without timestamps (NaN): frame counts, as before timestamps were used.
    assert np.array_equal(traj._predict(3), traj.T_w_last @ np.linalg.matrix_power(traj.V, 2))


@pytest.mark.parametrize("t_next,steps", [(0.3, 2.0), (0.45, 3.5), (0.15, 0.5)])
def test_a_dropped_frame_or_a_rate_change_scales_the_step_by_time(t_next, steps):
    """The next frame (index 2) comes ``steps`` steps of time after frame 1: frames dropped by the
    camera (or a slower rate), or a faster rate."""
    traj, V = stepped([0.0, 0.1])
    got = traj._predict(2, t_next)
    np.testing.assert_allclose(got, traj.T_w_last @ se3_power(traj.V, steps), atol=1e-12)
    if steps == 2.0:
        np.testing.assert_allclose(got, traj.T_w_last @ V @ V, atol=1e-12)
    assert not np.allclose(got, traj.T_w_last @ traj.V, atol=1e-6)


def test_the_step_keeps_the_time_it_took():
    """A step measured over two frames' time (a frame missing between consecutive indices) predicts
    the next single step as half of it."""
    traj, V = stepped([0.0, 0.2])
    np.testing.assert_allclose(traj._predict(2, 0.3), traj.T_w_last @ se3_power(V, 0.5), atol=1e-12)
    np.testing.assert_allclose(traj._predict(2, 0.4), traj.T_w_last @ V, atol=1e-12)


@pytest.fixture(scope="module")
def fast_swings(tmp_path_factory) -> Path:
    """80 frames (2.7 s) of fast_rotation_blur's swings (1.8-2.4 rad/s), at half resolution."""
    from conftest import SCENES

    from synth.cli import main as synth_main

    sys.path.insert(0, str(Path(__file__).parent))
    from test_vo_scenes import half_resolution

    root = tmp_path_factory.mktemp("swings") / "data"
    argv = ["render", str(SCENES / "fast_rotation_blur.yaml"), "--out", str(root), "--frames", "80",
            "--quiet"]
    for s in half_resolution("fast_rotation_blur"):
        argv += ["--set", s]
    assert synth_main(argv) == 0
    return root


def test_fast_swings_with_dropped_frames_lose_no_frame(fast_swings):
    """A quarter of the frames dropped (seeded), up to 4 in a row: with the prediction counted in
    frames, frame 16 was lost and the ATE was 0.0541 m; counted in time, no frame is lost and the ATE
    is 0.0104 m (0.0082-0.0109 m over drop seeds 1-4; bound: the worst x 1.3)."""
    from bench_dropped_frames import kept_frames  # benchmarks/: which frames a seeded camera keeps
    from bench_stability import Frames

    from vo.config import VOConfig
    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.eval.metrics import ate
    from vo.pipeline import run_sequence

    ds = open_sequence(fast_swings, "00")
    n = len(ds)
    keep = kept_frames(n, 0.25, 2)
    assert np.diff(keep).max() >= 3 and len(keep) < 0.8 * n
    res = run_sequence(Frames(ds, keep), VOConfig(), "stereo")
    assert not res.lost.any(), [f.index for f in res.frames if f.lost]
    gt = read_kitti_poses(fast_swings / "poses" / "00.txt")[keep]
    e = ate(gt, res.T_c0_ci, align="se3").rmse
    assert e <= 1.3 * 0.0109, f"ATE {e:.4f} m"


def test_a_swing_beyond_the_prediction_is_tracked_again_from_the_image_shift(fast_swings):
    """Every 4th frame of the swings (7.5 Hz, up to 0.3 rad between frames, and the first step
    predicted as no motion): the prediction keeps 2 of 480 tracks at frame 1, which was lost, and
    the run gave 0.1053 m. Tracked again from the image's global shift (``track_retry_fraction``),
    no frame is lost and the ATE is 0.0089 m (bound: x 1.3)."""
    from bench_stability import Frames

    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.eval.metrics import ate
    from vo.pipeline import run_sequence

    ds = open_sequence(fast_swings, "00")
    keep = np.arange(0, len(ds), 4)
    gt = read_kitti_poses(fast_swings / "poses" / "00.txt")[keep]
    res = run_sequence(Frames(ds, keep), load_config(None), "stereo")
    assert not res.lost.any(), [f.index for f in res.frames if f.lost]
    e = ate(gt, res.T_c0_ci, align="se3").rmse
    assert e <= 1.3 * 0.0089, f"ATE {e:.4f} m"
    off = run_sequence(Frames(ds, keep), load_config(None, ["backend.track_retry_fraction=0"]), "stereo")
    assert off.lost[1]  # what the retry is for: without it the prediction loses frame 1


def test_the_retry_counts_only_the_tracks_predicted_in_view():
    """``_n_in_view``: a prediction that sends tracks out of the image (a street at a low rate)
    expects to lose them; NaN predictions (landmarks behind the camera) count as out of view."""
    from types import SimpleNamespace

    from vo.pipeline import _n_in_view

    view = SimpleNamespace(frame=SimpleNamespace(left=np.zeros((376, 1241), np.uint8)))
    uv = np.array([[0.0, 0.0], [1240.0, 375.0], [620.5, 180.2], [-0.5, 10.0], [1240.5, 10.0],
                   [10.0, 375.5], [np.nan, 5.0]])
    assert _n_in_view(uv, view) == 3
    assert _n_in_view(np.empty((0, 2)), view) == 0


def test_no_retry_where_the_prediction_had_the_image_motion(kitti_snippet, monkeypatch):
    """Every 4th frame of the real snippet (2.5 Hz, about 3 m between frames): the prediction loses
    most tracks of 10 of the 13 frames to the street's looming, not to a wrong motion, and a second
    track from the image's global shift never won there. When that shift is within LK's reach
    (``pyramid_reach_px``, 32 px) of the prediction's own median move, nothing is tracked again:
    the same poses, bit for bit, as with every retry run, for one temporal track per frame."""
    from bench_stability import EveryKth

    import vo.frontend.track as track
    import vo.pipeline as pipeline
    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.frontend.flow import FlowFrontend

    ds = EveryKth(open_sequence(kitti_snippet, "00"), 4)
    calls = []
    real_track = FlowFrontend.track

    def counted(self, *a, **k):
        calls.append(1)
        return real_track(self, *a, **k)

    monkeypatch.setattr(FlowFrontend, "track", counted)
    skipped = pipeline.run_sequence(ds, load_config(None), "stereo")
    n_skipped = len(calls)
    calls.clear()
    monkeypatch.setattr(track, "pyramid_reach_px", lambda cfg: 0.0)  # every retry runs
    every = pipeline.run_sequence(ds, load_config(None), "stereo")
    assert np.array_equal(skipped.T_c0_ci, every.T_c0_ci)
    assert n_skipped == len(ds) - 1  # one track per frame after the first
    assert len(calls) >= n_skipped + 5  # the retries the street's frames set off (10 when written)

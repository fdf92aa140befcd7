"""A rectified pair whose right principal point is shifted along u (``P1[0, 2] != P0[0, 2]``: OpenCV's
stereoRectify without CALIB_ZERO_DISPARITY, a renderer's off-axis frusta): the front ends measure in
the right image and hand on u minus the shift (``StereoCamera.right_cx_shift_px``), so that disparities
are ``fx b / z`` as on a KITTI rig (docs/formats.md)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import cv2
import numpy as np
import pytest
from test_frontend_track import CAM, grid_points, shifted, texture, to_u8

from vo.cli import main as vo_main
from vo.config import FrontendConfig, StereoConfig, VOConfig
from vo.dataset import StereoFrame, open_sequence
from vo.eval.io import read_kitti_poses
from vo.eval.metrics import ate
from vo.frontend import Tracks
from vo.frontend.descriptor import DescriptorFrontend
from vo.frontend.flow import FlowFrontend, FlowView
from vo.frontend.stereo import match_stereo_lk
from vo.frontend.track import build_pyramid
from vo.kitti_format import format_calib, read_calib

DISPARITY = 12.35


def shifted_pair(shift_px: float, gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A textured left image and the right image of a rig whose right principal point lies
    ``shift_px`` further along u: a point at disparity DISPARITY appears at u - DISPARITY + shift_px."""
    base = texture(np.random.default_rng(9))
    left, right = to_u8(base, shifted(base, -DISPARITY + shift_px, 0.0))
    right = np.clip(right.astype(float) * gain, 0, 255).round().astype(np.uint8)
    return left, right


@pytest.mark.parametrize("shift_px", [7.5, -4.25, 0.0])
def test_stereo_lk_hands_on_the_disparity_of_the_depth(shift_px):
    left, right = shifted_pair(shift_px)
    fcfg, scfg = FrontendConfig(), StereoConfig(min_depth_m=1.0, max_depth_m=60.0)
    uv = grid_points()
    cam = replace(CAM, right_cx_shift_px=shift_px)
    u = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), uv, cam, fcfg, scfg)
    ok = np.isfinite(u)
    assert ok.mean() > 0.9
    assert np.median(np.abs(uv[ok, 0] - u[ok] - DISPARITY)) < 0.02
    # with a guess from a landmark's depth (the tracked points' path) the same
    g = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), uv, cam, fcfg, scfg,
                        disparity_guess_px=np.full(len(uv), DISPARITY + 0.4))
    assert np.isfinite(g).mean() > 0.9 and np.nanmedian(np.abs(uv[:, 0] - g - DISPARITY)) < 0.02
    if shift_px:  # the camera of a KITTI rig on the same images measures the shift as disparity
        u0 = match_stereo_lk(build_pyramid(left, fcfg), build_pyramid(right, fcfg), uv, CAM, fcfg, scfg)
        assert np.nanmedian(np.abs(uv[:, 0] - u0 - (DISPARITY - shift_px))) < 0.05


def test_the_rig_gain_is_measured_where_the_matches_lie():
    """``lk_photometric_stereo: rig`` samples the right image at the matches: at u + shift."""
    left, right = shifted_pair(9.0, gain=0.9)
    cfg = VOConfig(stereo=StereoConfig(min_depth_m=1.0, max_depth_m=60.0))
    fe = FlowFrontend(cfg, replace(CAM, right_cx_shift_px=9.0))
    frame = StereoFrame(index=0, t_s=0.0, left=left, right=right)
    uv = grid_points()
    tracks = Tracks(np.arange(len(uv)), uv, np.full(len(uv), np.nan))
    for _ in range(3):
        view = FlowView(frame, build_pyramid(left, cfg.frontend))
        d = uv[:, 0] - fe.stereo(view, tracks, None).u_right
    assert fe.rig_gain == pytest.approx(0.9, abs=0.01)
    assert np.isfinite(d).mean() > 0.9 and np.nanmedian(np.abs(d - DISPARITY)) < 0.02


def test_descriptor_stereo_hands_on_the_disparity_of_the_depth():
    base = texture(np.random.default_rng(3), blur_px=1.0)
    shift = 6.0  # whole pixels: ORB on the shifted image finds the same corners
    cfg = VOConfig(stereo=StereoConfig(min_depth_m=1.0, max_depth_m=60.0))
    out = {}
    for s in (0.0, shift):
        left, right = to_u8(base, shifted(base, -DISPARITY + s, 0.0))
        view = DescriptorFrontend(cfg, replace(CAM, right_cx_shift_px=s)).prepare(
            StereoFrame(index=0, t_s=0.0, left=left, right=right))
        ok = np.isfinite(view.u_right)
        assert ok.sum() > 50
        out[s] = np.median(view.uv[ok, 0] - view.u_right[ok])
    assert out[0.0] == pytest.approx(DISPARITY, abs=0.1)
    assert out[shift] == pytest.approx(out[0.0], abs=0.05)


def test_calib_with_a_shifted_right_principal_point_is_read(tmp_path):
    from test_dataset_vo import make_sequence

    root = make_sequence(tmp_path / "data")
    calib_path = root / "sequences/00/calib.txt"
    calib = read_calib(calib_path)
    P1 = calib.P1.copy()
    P1[0, 2] += 3.5
    calib_path.write_text(format_calib(replace(calib, P1=P1)))
    cam = open_sequence(root, "00").camera
    assert cam.right_cx_shift_px == pytest.approx(3.5) and cam.cx == pytest.approx(calib.P0[0, 2])
    assert cam.baseline_m == pytest.approx(calib.baseline_m)
    P1[0, 2] = calib.P0[0, 2] * (1 + 1e-9)  # a printing difference, not a shift: exactly 0
    calib_path.write_text(format_calib(replace(calib, P1=P1)))
    assert open_sequence(root, "00").camera.right_cx_shift_px == 0.0


def with_shifted_right_images(src, dst, shift_px: int):
    """A copy of the dataset ``src`` as a rig whose right principal point lies ``shift_px`` (whole)
    pixels further along u would record it: every right image moved right by that much (the columns
    it uncovers repeat the edge), P1[0, 2] + shift_px."""
    shutil.copytree(src, dst)
    seq = dst / "sequences" / "00"
    for path in sorted((seq / "image_1").glob("*.png")):
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        out = np.concatenate([np.repeat(img[:, :1], shift_px, axis=1), img[:, :-shift_px]], axis=1)
        cv2.imwrite(str(path), out)
    calib = read_calib(seq / "calib.txt")
    P1 = calib.P1.copy()
    P1[0, 2] += shift_px
    (seq / "calib.txt").write_text(format_calib(replace(calib, P1=P1)))
    return dst


@pytest.mark.parametrize("mode", ["stereo", "descriptor"])
def test_a_rendered_street_through_the_shifted_rig_gives_the_same_trajectory(short_street_half, tmp_path,
                                                                             mode):
    shifted_root = with_shifted_right_images(short_street_half, tmp_path / "shifted", 6)
    gt = read_kitti_poses(short_street_half / "poses" / "00.txt")
    err, lost = {}, {}
    for name, root in (("kitti rig", short_street_half), ("shifted", shifted_root)):
        out = tmp_path / f"{name}-{mode}"
        assert vo_main(["run", str(root), "--mode", mode, "--out", str(out), "--quiet"]) == 0
        err[name] = ate(gt, read_kitti_poses(out / "00.txt"), align="se3").rmse
        stats = json.loads((out / "00_stats.json").read_text())
        said = stats["effective"].get("frontend", {})
        assert said.get("right_cx_shift_px") == (6.0 if name == "shifted" else None)
        lost[name] = stats["totals"]["lost_frames"]
    assert lost == {"kitti rig": 0, "shifted": 0}
    if mode == "stereo":  # the same images, six columns of the right one aside: the same error to mm
        assert err["shifted"] <= 1.25 * err["kitti rig"] + 0.003, err
        return
    # The descriptor baseline's trajectory is chaotic in which ORB features the right image yields
    # (a one-column shift alone moved the 720p probe's ATE 3x, docs/vo_config.md); here 0.118-0.39 m
    # against 0.145 m, so its promise is checked where it is exact: the stereo matches of the frames.
    for i in (0, 20, 40):
        views = [DescriptorFrontend(VOConfig(), open_sequence(r, "00").camera).prepare(
            open_sequence(r, "00").load(i)) for r in (short_street_half, shifted_root)]
        both = np.isfinite(views[0].u_right) & np.isfinite(views[1].u_right)
        assert np.array_equal(views[0].uv, views[1].uv)  # the left image is the same
        # ORB's levels (scale 1.2) see the shifted right image anew, so a tenth of its features
        # differ (89-92 % of the matches are shared, measured); the shared ones are the same match
        assert both.sum() > 0.85 * np.isfinite(views[0].u_right).sum()
        same = np.abs(views[0].u_right[both] - views[1].u_right[both]) < 1e-6
        assert same.mean() > 0.99, same.mean()  # 1.0, 0.9988, 1.0 measured
    assert max(err.values()) < 0.6, err

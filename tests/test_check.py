"""``synth check`` passes on rendered sequences and fails on each deliberately broken variant."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from synth.check import check_sequence, format_results, run_check
from synth.testing import AcceleratingTrajectory, box_world, tiny_scene
from synth.writer import render_sequence, sha256_file
from vo.errors import CheckFailed, InputError
from vo.eval.io import read_kitti_poses, write_kitti_poses
from vo.geometry import inv_T, make_T, so3_exp
from vo.kitti_format import format_calib, read_calib


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("check") / "good"
    scene = tiny_scene(frames=8, width_px=320, height_px=96, n_beams=32, azimuth_steps=1000,
                       range_noise_std_m=0.02)
    # speed varies (stop-and-go-like), so consecutive relative motions differ
    traj = AcceleratingTrajectory(v0_mps=5.0, wobble_mps=3.0)
    render_sequence(scene, root, world=box_world(4), trajectory=traj, quiet=True)
    return root


def _variant(good: Path, tmp_path: Path) -> Path:
    root = tmp_path / "broken"
    shutil.copytree(good, root)
    return root


def _synth(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "synth.cli", *args], capture_output=True, text=True)


def _reseal(root: Path) -> None:
    """Record the edited files' hashes in manifest.json, as a generator that wrote them would: the
    geometric checks, not the manifest check, must catch what follows."""
    manifest = json.loads((root / "manifest.json").read_text())
    files = manifest["sequences"]["00"]["files"]
    for rel in files:
        files[rel] = sha256_file(root / rel)
    (root / "manifest.json").write_text(json.dumps(manifest))


def _status(results) -> dict[str, str]:
    return {r.name: r.status for r in results}


def test_passes_on_a_rendered_sequence(good):
    results = run_check(good)
    assert _status(results) == {"files": "pass", "motion": "pass", "stereo": "pass", "lidar": "pass"}, \
        format_results(results)
    figs = {r.name: r.figures for r in results}
    assert figs["motion"]["ratio"] > 3.0 and figs["motion"]["optimum_offset_px"] < 0.1
    assert abs(figs["stereo"]["best_baseline_scale"] - 1.0) < 0.003
    assert figs["lidar"]["median_abs_mm"] < 20 and figs["lidar"]["within_10cm"] > 0.97


def test_fails_on_poses_shifted_by_one_frame(good, tmp_path):
    root = _variant(good, tmp_path)
    T = read_kitti_poses(root / "poses" / "00.txt")
    n = len(T)
    # frame k gets frame k+1's pose (re-based so the first is still the identity); the last one is
    # extrapolated with the last true motion: a plausible, smooth, one-frame-off trajectory
    shifted = [inv_T(T[1]) @ T[k + 1] for k in range(n - 1)]
    shifted.append(shifted[-1] @ inv_T(T[n - 2]) @ T[n - 1])
    write_kitti_poses(root / "poses" / "00.txt", np.array(shifted))
    _reseal(root)
    with pytest.raises(CheckFailed, match="motion"):
        run_check(root)
    assert _status(check_sequence(root))["motion"] == "FAIL"


def test_fails_on_a_wrong_baseline(good, tmp_path):
    root = _variant(good, tmp_path)
    path = root / "sequences" / "00" / "calib.txt"
    calib = read_calib(path)
    P1 = calib.P1.copy()
    P1[0, 3] = -P1[0, 0] * 0.50  # rendered with 0.54 m
    path.write_text(format_calib(replace(calib, P1=P1, P3=P1)))
    _reseal(root)
    results = check_sequence(root)
    assert _status(results)["stereo"] == "FAIL", format_results(results)
    best = {r.name: r.figures for r in results}["stereo"]["best_baseline_scale"]
    assert abs(best - 0.54 / 0.50) < 0.01  # the check measures the error itself
    with pytest.raises(CheckFailed, match="stereo"):
        run_check(root)


def test_fails_on_a_lidar_frame_off_by_two_degrees_of_yaw(good, tmp_path):
    root = _variant(good, tmp_path)
    path = root / "sequences" / "00" / "calib.txt"
    calib = read_calib(path)
    Tr = calib.T_c0_lidar @ make_T(so3_exp([0.0, 0.0, np.deg2rad(2.0)]), np.zeros(3))
    path.write_text(format_calib(replace(calib, T_c0_lidar=Tr)))
    _reseal(root)
    results = check_sequence(root)
    assert _status(results) == {"files": "pass", "motion": "pass", "stereo": "pass", "lidar": "FAIL"}, \
        format_results(results)
    with pytest.raises(CheckFailed, match="lidar"):
        run_check(root)


def test_fails_when_poses_and_frames_disagree(good, tmp_path):
    root = _variant(good, tmp_path)
    T = read_kitti_poses(root / "poses" / "00.txt")
    write_kitti_poses(root / "poses" / "00.txt", T[:-1])
    _reseal(root)
    assert _status(check_sequence(root))["motion"] == "FAIL"


def test_skips_what_a_sequence_lacks(good, tmp_path):
    root = _variant(good, tmp_path)
    shutil.rmtree(root / "sequences" / "00" / "velodyne")
    shutil.rmtree(root / "sequences" / "00" / "depth_0")
    (root / "manifest.json").unlink()  # as foreign data without depth and scans
    results = check_sequence(root)
    status = _status(results)
    assert status["stereo"] == "skipped" and status["lidar"] == "skipped"
    assert status["motion"] == "pass"  # with depth from stereo matching
    assert "stereo matching" in {r.name: r.note for r in results}["motion"]


def test_real_kitti_snippet(kitti_snippet):
    """Real KITTI (no depth_0, no velodyne, no Tr): the motion check runs on stereo-matched depth and
    passes; the others say why they are skipped."""
    results = run_check(kitti_snippet)
    status = _status(results)
    assert status == {"files": "pass", "motion": "pass", "stereo": "skipped", "lidar": "skipped"}, \
        format_results(results)
    files = {r.name: r for r in results}["files"]
    assert files.figures == {"frames": 51, "files": 102, "problems": 0}  # both images of every frame
    motion = {r.name: r.figures for r in results}["motion"]
    assert motion["ratio"] > 1.5 and motion["pairs"] >= 6


@pytest.mark.parametrize("damage", ["delete", "truncate", "extra", "poses"])
def test_without_a_manifest_every_frame_is_checked_for_presence_and_integrity(good, tmp_path, damage):
    """Foreign data (no manifest.json): a missing or damaged file, a frame beyond times.txt or a pose
    file of another length fails the files check, naming the file; the geometric checks, which
    sample frames, would not see most of them."""
    root = _variant(good, tmp_path)
    (root / "manifest.json").unlink()
    seq = root / "sequences" / "00"
    target = seq / "image_1" / "000002.png"
    if damage == "delete":
        target.unlink()
    elif damage == "truncate":
        target = seq / "depth_0" / "000001.png"
        target.write_bytes(target.read_bytes()[:100])
    elif damage == "extra":
        n = len((seq / "times.txt").read_text().split())
        target = seq / "image_0" / f"{n:06d}.png"
        shutil.copy(seq / "image_0" / "000000.png", target)
    else:
        target = root / "poses" / "00.txt"
        target.write_text("".join(target.read_text().splitlines(True)[:-1]))
    results = check_sequence(root)
    assert [r.name for r in results] == ["files"] and results[0].failed, format_results(results)
    assert str(target) in results[0].note, results[0].note


def test_a_colour_only_root_is_one_problem_that_names_the_colour_pair(good, tmp_path):
    """A root laid out as KITTI's colour download (image_2/ and image_3/, no image_0/ or image_1/):
    one problem naming both missing folders and the colour pair, not one per frame."""
    root = _variant(good, tmp_path)
    (root / "manifest.json").unlink()
    seq = root / "sequences" / "00"
    (seq / "image_0").rename(seq / "image_2")
    (seq / "image_1").rename(seq / "image_3")
    results = check_sequence(root)
    files = results[0]
    assert [r.name for r in results] == ["files"] and files.failed and files.figures["problems"] == 1
    assert f"{seq / 'image_0'} and {seq / 'image_1'}: no such folders" in files.note, files.note
    assert "vo run --cameras 2,3" in files.note


@pytest.mark.parametrize("text", ["{not json", "[]", '{"sequences": []}'])
def test_a_manifest_that_cannot_be_read_is_bad_input(good, tmp_path, text):
    """A damaged manifest.json is an error naming it (exit 2), not a dataset checked without hashes."""
    root = _variant(good, tmp_path)
    (root / "manifest.json").write_text(text)
    with pytest.raises(InputError, match="manifest.json: "):
        check_sequence(root)
    cli = _synth("check", str(root))
    assert cli.returncode == 2 and "manifest.json" in cli.stderr and len(cli.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("damage", ["truncate", "delete", "add"])
def test_every_file_is_checked_against_the_manifest_first(good, tmp_path, damage):
    root = _variant(good, tmp_path)
    seq = root / "sequences" / "00"
    target = seq / "image_0" / "000005.png"
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:1000])
    elif damage == "delete":
        (root / "poses" / "00_tum.txt").unlink()
        target = root / "poses" / "00_tum.txt"
    else:
        target = seq / "image_1" / "000008.png"
        shutil.copy(seq / "image_1" / "000007.png", target)
    results = check_sequence(root)
    assert [r.name for r in results] == ["files"] and results[0].failed  # no geometric check on it
    with pytest.raises(CheckFailed, match=str(target)):
        run_check(root)
    cli = _synth("check", str(root))
    assert cli.returncode == 1 and str(target) in cli.stderr, cli.stderr


def test_an_interrupted_render_is_reported_with_how_to_resume_it(tmp_path):
    root = tmp_path / "partial"
    scene = tiny_scene(frames=6, lidar=False)
    render_sequence(scene, root, world=box_world(1), trajectory=AcceleratingTrajectory(), quiet=True,
                    max_new_frames=3)
    with pytest.raises(CheckFailed, match=r"incomplete: 3 of 6 frames written.*--resume"):
        run_check(root)
    cli = _synth("check", str(root))
    assert cli.returncode == 1
    scene_yaml = root / "sequences" / "00" / "scene.yaml"
    assert f"synth render {scene_yaml} --out {root} --sequence 00 --resume" in cli.stderr


def test_each_check_says_what_it_compared_with_threshold_and_margin(good, tmp_path):
    out = _synth("check", str(good), "--json", str(tmp_path / "c.json"))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["files", "motion", "stereo", "lidar"]
    for line in lines:
        assert "needs" in line and "=" not in line, line  # words and a threshold, no raw key=value
    assert all("margin" in line for line in lines[1:])
    report = json.loads((tmp_path / "c.json").read_text())
    assert report["passed"] is True
    assert [c["name"] for c in report["checks"]] == ["files", "motion", "stereo", "lidar"]
    motion = report["checks"][1]
    assert motion["figures"]["ratio"] > motion["thresholds"]["ratio_min"] == 1.5
    to_stdout = _synth("check", str(good), "--json", "-")
    assert json.loads(to_stdout.stdout)["checks"][3]["figures"] == report["checks"][3]["figures"]

"""The ``synth`` command line: --help, exit codes 0/1/2 with one-line messages, and ``synth check``
passing on a short, small render of every shipped scene."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from synth.cli import main

REPO = Path(__file__).resolve().parents[1]
SCENES = sorted((REPO / "scenes").glob("*.yaml"))


def run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:  # argparse (--help, usage errors)
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_console_script_help():
    for args in (["--help"], ["render", "--help"], ["check", "--help"]):
        proc = subprocess.run([sys.executable, "-m", "synth.cli", *args], capture_output=True, text=True,
                              cwd=REPO, timeout=60)
        assert proc.returncode == 0 and "usage: synth" in proc.stdout


def test_no_arguments_prints_the_usage():
    proc = subprocess.run([sys.executable, "-m", "synth.cli"], capture_output=True, text=True, cwd=REPO,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.startswith("usage: synth") and "render" in proc.stderr and "check" in proc.stderr


def small_overrides(scene_path: Path, factor: int = 4) -> list[str]:
    """--set assignments shrinking a scene's images (and LIDAR pattern) by ``factor``, intrinsics with it."""
    from synth.scene import load_scene

    scene = load_scene(scene_path, frames=4)
    r = scene.rig
    w, h = r.width_px // factor, r.height_px // factor
    sx, sy = w / r.width_px, h / r.height_px
    sets = [f"rig.resolution_px=[{w}, {h}]", f"rig.fx_px={r.fx_px * sx}", f"rig.fy_px={r.fy_px * sy}",
            f"rig.cx_px={(r.cx_px + 0.5) * sx - 0.5}", f"rig.cy_px={(r.cy_px + 0.5) * sy - 0.5}"]
    if scene.lidar is not None:
        sets.append(f"lidar.azimuth_steps={max(90, scene.lidar.azimuth_steps // factor)}")
    return [a for s in sets for a in ("--set", s)]


@pytest.mark.parametrize("scene_path", SCENES, ids=[p.stem for p in SCENES])
def test_check_passes_on_every_shipped_scene(scene_path, tmp_path, capsys):
    root = tmp_path / "data"
    code, _, err = run(["render", scene_path, "--out", root, "--frames", 4, "--quiet",
                        *small_overrides(scene_path)], capsys)
    assert code == 0, err
    code, out, err = run(["check", root], capsys)
    assert code == 0, out + err
    assert "FAIL" not in out and out.count("pass") >= 2, out


@pytest.fixture(scope="module")
def scene_file() -> Path:
    if not (REPO / "scenes" / "kitti_urban.yaml").exists():
        pytest.skip("scenes/kitti_urban.yaml is not there")
    return REPO / "scenes" / "kitti_urban.yaml"


def _one_line_error(code, err, *needles):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]


def test_bad_inputs_exit_2_with_one_line(scene_file, tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = run(["render", tmp_path / "missing.yaml", "--out", out], capsys)
    _one_line_error(code, err, "missing.yaml")
    code, _, err = run(["render", scene_file, "--out", out, "--set", "rig.no_such_key=1"], capsys)
    _one_line_error(code, err, "kitti_urban.yaml", "rig.no_such_key")
    code, _, err = run(["render", scene_file, "--out", out, "--set", "rig.baseline_m=0"], capsys)
    _one_line_error(code, err, "rig.baseline_m")
    # a camera under the road: the scene's geometric validation (synth.scene_check) runs before rendering
    code, _, err = run(["render", scene_file, "--out", out, "--frames", 2,
                        "--set", "rig.cam0_mount.xyz_m=[0.27, 0.0, -0.5]"], capsys)
    _one_line_error(code, err, "kitti_urban.yaml", "inside geometry")
    code, _, err = run(["render", scene_file, "--out", out, "--sequence", "7"], capsys)
    _one_line_error(code, err, "--sequence")
    code, _, err = run(["render", scene_file, "--out", out, "--workers", "0"], capsys)
    _one_line_error(code, err, "--workers")
    code, _, err = run(["render", scene_file, "--out", out, "--frames", "x"], capsys)
    _one_line_error(code, err, "--frames")
    code, _, err = run(["render", scene_file, "--out", out, "--resume", "--force"], capsys)
    _one_line_error(code, err, "--resume")
    code, _, err = run(["render", scene_file, "--out", out, "--set", "rig.resolution_px=[320,"], capsys)
    _one_line_error(code, err, "--set rig.resolution_px: cannot parse value")  # YAML's error folded
    (tmp_path / "binary.yaml").write_bytes(b"\x89PNG\x00\x01garbage")
    code, _, err = run(["render", tmp_path / "binary.yaml", "--out", out], capsys)
    _one_line_error(code, err, "binary.yaml: not a text file")
    code, _, err = run(["render", tmp_path, "--out", out], capsys)
    _one_line_error(code, err, "a folder, not a scene file")
    code, _, err = run(["check", tmp_path / "nothing"], capsys)
    _one_line_error(code, err, "nothing", "expected the KITTI layout")
    (tmp_path / "other" / "sequences" / "05").mkdir(parents=True)
    code, _, err = run(["check", tmp_path / "other"], capsys)
    _one_line_error(code, err, "sequences/00", "holds 05: pass --sequence 05")
    assert not out.exists()


def test_existing_sequence_needs_force_and_check_exit_codes(scene_file, tmp_path, capsys):
    root = tmp_path / "d"
    args = ["render", scene_file, "--out", root, "--frames", 2, "--quiet", *small_overrides(scene_file, 8)]
    assert run(args, capsys)[0] == 0
    code, _, err = run(args, capsys)
    _one_line_error(code, err, "--force")
    assert run([*args, "--force"], capsys)[0] == 0
    assert run(["check", root], capsys)[0] == 0
    # break the calibration: check exits 1 and prints the figures
    calib = root / "sequences" / "00" / "calib.txt"
    lines = calib.read_text().splitlines()
    p1 = lines[1].split()
    p1[4] = str(float(p1[4]) * 1.1)  # P1[0, 3]: a 10 % longer baseline
    lines[1] = " ".join(p1)
    calib.write_text("\n".join(lines) + "\n")
    code, out, err = run(["check", root], capsys)
    assert code == 1 and "files   FAIL" in out and f"{calib}: SHA-256 differs from manifest.json" in err
    (root / "manifest.json").unlink()  # as foreign data: the geometric checks catch it
    code, out, err = run(["check", root], capsys)
    assert code == 1 and "stereo  FAIL" in out and "best-fitting baseline is 0.909" in err
    calib.write_text("P0: 1 2 3\n")
    code, _, err = run(["check", root], capsys)
    _one_line_error(code, err, "calib.txt", "P0")

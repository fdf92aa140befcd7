"""Byte-identical renders of the shipped scenes, as users get them: `python -m synth.cli render` in
separate processes (each with its own object ids, so its own order of pyrender's node set), with
--workers 2, and interrupted by a kill then --resume'd. 60 frames at half resolution (intrinsics
scaled with it, as tests/conftest.py HALF_KITTI does), the LIDAR pattern thinned to keep it cheap.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FRAMES = 60


def _half(scene: str) -> list[str]:
    """--set assignments: half the scene's resolution (pixel centres kept), LIDAR azimuths / 8."""
    from synth.scene import load_scene

    s = load_scene(REPO / "scenes" / f"{scene}.yaml", frames=2)
    r = s.rig
    sets = [f"rig.resolution_px=[{r.width_px // 2}, {r.height_px // 2}]", f"rig.fx_px={r.fx_px / 2}",
            f"rig.fy_px={r.fy_px / 2}", f"rig.cx_px={(r.cx_px + 0.5) / 2 - 0.5}",
            f"rig.cy_px={(r.cy_px + 0.5) / 2 - 0.5}", f"lidar.azimuth_steps={s.lidar.azimuth_steps // 8}"]
    return [a for x in sets for a in ("--set", x)]


def _command(scene: str, root: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "synth.cli", "render", str(REPO / "scenes" / f"{scene}.yaml"), "--out",
            str(root), "--frames", str(FRAMES), "--quiet", *_half(scene), *extra]


def _render(scene: str, root: Path, *extra: str) -> None:
    proc = subprocess.run(_command(scene, root, *extra), capture_output=True, text=True, cwd=REPO,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr


def digests(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root``, by relative path."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _differing(a: dict[str, str], b: dict[str, str]) -> list[str]:
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


SCENES = ["kitti_urban", "indoor_handheld"]


@pytest.fixture(scope="module", params=SCENES)
def reference(request, tmp_path_factory) -> tuple[str, dict[str, str]]:
    scene = request.param
    root = tmp_path_factory.mktemp(f"ref_{scene}") / "data"
    _render(scene, root)
    ref = digests(root)
    assert sum(k.startswith("sequences/00/image_0/") for k in ref) == FRAMES
    assert "manifest.json" in ref and f"sequences/00/velodyne/{FRAMES - 1:06d}.bin" in ref
    return scene, ref


def test_a_render_in_another_process_gives_the_same_bytes(reference, tmp_path):
    scene, ref = reference
    _render(scene, tmp_path / "again")
    diff = _differing(ref, digests(tmp_path / "again"))
    assert not diff, f"{len(diff)} of {len(ref)} files differ, e.g. {diff[:4]}"


def test_two_workers_give_the_bytes_of_one(reference, tmp_path):
    scene, ref = reference
    _render(scene, tmp_path / "w2", "--workers", "2")
    diff = _differing(ref, digests(tmp_path / "w2"))
    assert not diff, f"{len(diff)} of {len(ref)} files differ, e.g. {diff[:4]}"


def test_a_killed_render_resumed_gives_the_same_bytes(reference, tmp_path):
    """SIGKILL (no clean-up of any kind) once a third of the frames are there, then the --resume
    command that ``synth check`` gives for it."""
    scene, ref = reference
    root = tmp_path / "killed"
    image_0 = root / "sequences" / "00" / "image_0"
    proc = subprocess.Popen(_command(scene, root), cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while proc.poll() is None and time.monotonic() < deadline:
            if image_0.is_dir() and len(list(image_0.iterdir())) >= FRAMES // 3:
                break
            time.sleep(0.02)  # waiting on the other process's progress, not on time
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the render and any process it started
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the render ended before it could be interrupted"
    assert not (root / "manifest.json").exists()
    assert len(list(image_0.glob("*.png"))) < FRAMES
    # synth check says the render is unfinished and gives the command that finishes it: run that
    check = subprocess.run([sys.executable, "-m", "synth.cli", "check", str(root)], capture_output=True,
                           text=True, cwd=REPO, timeout=600)
    assert check.returncode == 1 and "the render is incomplete" in check.stderr, check.stderr
    command = check.stderr.split("`")[1].split()
    assert command[:2] == ["synth", "render"] and "--resume" in command
    resumed = subprocess.run([sys.executable, "-m", "synth.cli", *command[1:], "--quiet"],
                             capture_output=True, text=True, cwd=REPO, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    diff = _differing(ref, digests(root))
    assert not diff, f"{len(diff)} of {len(ref)} files differ, e.g. {diff[:4]}"

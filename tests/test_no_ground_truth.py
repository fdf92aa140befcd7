"""The estimator never reads ground truth (the outside contract): ``vo run`` gives the same poses,
byte for byte, on a rendered sequence and on a copy of it from which everything the mode may not read
is deleted: ``poses/`` and ``depth_0/`` always, and ``velodyne/`` too for the modes that do not take
LIDAR as input. A mode that read any of them would crash or give other poses without them.
"""

from __future__ import annotations

import json
import shutil

import pytest

from vo.cli import main as vo_main

MODES = ["stereo", "descriptor", "mono_lidar"]
"""Every mode ``vo run`` has; mono_lidar keeps ``velodyne/``."""

LIDAR_INPUT_MODES = {"mono_lidar"}
"""Modes whose input includes the LIDAR scans."""

GROUND_TRUTH = ("poses", "sequences/00/depth_0")
LIDAR = "sequences/00/velodyne"


def _run(root, out, mode) -> dict:
    assert vo_main(["run", str(root), "--mode", mode, "--out", str(out), "--quiet"]) == 0
    stats = json.loads((out / "00_stats.json").read_text())
    for frame in stats["frames"]:
        del frame["ms"]  # wall-clock times: the only part of the output that may differ
    return {
        "00.txt": (out / "00.txt").read_bytes(),
        "00_tum.txt": (out / "00_tum.txt").read_bytes(),
        "frames": stats["frames"],
        "config": stats["config"],
    }


@pytest.mark.parametrize("mode", MODES)
def test_vo_run_gives_the_same_bytes_without_ground_truth(short_street_half, tmp_path, mode):
    stripped = tmp_path / "stripped"
    shutil.copytree(short_street_half, stripped)  # the rendered sequence is shared by other tests
    removed = [*GROUND_TRUTH, *([] if mode in LIDAR_INPUT_MODES else [LIDAR])]
    for rel in removed:
        assert (stripped / rel).is_dir(), rel  # the render wrote it, so deleting it means something
        shutil.rmtree(stripped / rel)
    with_gt = _run(short_street_half, tmp_path / "with", mode)
    without = _run(stripped, tmp_path / "without", mode)
    assert len(with_gt["00.txt"].splitlines()) == len(list((stripped / "sequences/00/image_0").iterdir()))
    for key in with_gt:
        assert without[key] == with_gt[key], f"{mode}: {key} differs once {', '.join(removed)} are deleted"

"""``vo run`` as a user meets it: a non-empty --out needs --force, the three outputs are written as one
set (a failed write leaves the folder as it was), and a run that loses more than --max-lost-fraction
of its frames writes every pose and exits 1 with one line saying how many were lost and unreadable."""

from __future__ import annotations

import errno
import json

import numpy as np
import pytest
from test_dataset_vo import make_sequence

from vo.cli import main

OUTPUTS = ("00.txt", "00_tum.txt", "00_stats.json")


@pytest.fixture
def still(tmp_path):
    """Six frames of a still camera that the stereo VO tracks (no frame lost)."""
    return make_sequence(tmp_path / "data", n=6, size=(320, 240), disparity_px=25)


def vo_run(root, out, *extra) -> int:
    return main(["run", str(root), "--mode", "stereo", "--out", str(out), "--quiet", *map(str, extra)])


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("argv", [
    ["validate", "x.yaml", "--max-ate-m", "abc"],
    ["ablate", "x.yaml"],
    ["run", "ROOT", "--mode", "fancy", "--out", "o"],
    ["eval", "--gt", "g.txt", "--align", "foo"],
    [],
])
def test_argument_errors_are_one_line(capsys, argv):
    """As every other bad input, and as synth's: one line and exit 2, no usage block."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and ": error: " in err[0], err


def test_non_empty_out_is_refused_unless_force(still, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    assert vo_run(still, out) == 0  # an empty folder is fine
    first = {name: (out / name).read_bytes() for name in OUTPUTS}
    (out / "notes.txt").write_text("mine\n")
    assert vo_run(still, out) == 2
    line = one_line(capsys)
    assert str(out) in line and "not empty" in line and "--force" in line
    assert {name: (out / name).read_bytes() for name in OUTPUTS} == first
    (out / "00.txt").write_text("old\n")
    assert vo_run(still, out, "--force") == 0
    assert (out / "00.txt").read_bytes() == first["00.txt"]  # replaced
    assert (out / "notes.txt").read_text() == "mine\n"  # other files are left alone
    assert sorted(p.name for p in out.iterdir()) == sorted([*OUTPUTS, "notes.txt"])  # no staging left
    (tmp_path / "file").write_text("x")
    assert vo_run(still, tmp_path / "file", "--force") == 2
    assert "not a folder" in one_line(capsys)


@pytest.mark.parametrize("fresh", [True, False])
def test_failed_write_leaves_no_half_written_set(still, tmp_path, capsys, monkeypatch, fresh):
    from pathlib import Path

    import vo.eval.io
    import vo.pipeline

    out = tmp_path / "out"
    if not fresh:  # a previous set, replaced with --force
        out.mkdir()
        for name in OUTPUTS:
            (out / name).write_text(f"old {name}\n")

    def disk_full_after_the_pose_file(result, out_dir, sequence):  # the writer fails half-way
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        vo.eval.io.write_kitti_poses(Path(out_dir) / f"{sequence}.txt", result.T_c0_ci)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(vo.pipeline, "write_outputs", disk_full_after_the_pose_file)
    assert vo_run(still, out, *([] if fresh else ["--force"])) == 2
    line = one_line(capsys)
    assert str(out) in line and "No space left on device" in line
    if fresh:
        assert not out.exists()
    else:  # the previous set is intact and nothing else was left behind
        assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)
        assert all((out / name).read_text() == f"old {name}\n" for name in OUTPUTS)


def test_too_many_lost_frames_exit_1_but_every_pose_is_written(still, tmp_path, capsys):
    seq = still / "sequences/00"
    for i in (1, 2, 3, 4):
        (seq / f"image_0/{i:06d}.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    assert vo_run(still, out) == 1  # 4 of 6 lost > 50 %
    line = capsys.readouterr().err.strip().splitlines()[-1]  # after one warning per unreadable image
    assert line.startswith("vo: check failed: 4 of 6 frames lost") and "4 unreadable images" in line
    assert "--max-lost-fraction 0.5" in line
    assert np.loadtxt(out / "00.txt").shape == (6, 12)
    totals = json.loads((out / "00_stats.json").read_text())["totals"]
    assert totals["lost_frames"] == 4 and totals["unreadable_frames"] == 4
    assert vo_run(still, out, "--force", "--max-lost-fraction", "0.7") == 0
    assert vo_run(still, out, "--force", "--max-lost-fraction", "0.6") == 1
    assert vo_run(still, out, "--force", "--max-lost-fraction", "1.5") == 2
    assert "--max-lost-fraction 1.5" in capsys.readouterr().err


def test_every_frame_lost_without_unreadable_images_exit_1(tmp_path, capsys):
    root = make_sequence(tmp_path / "data", n=4)  # unrelated noise images: nothing to track
    out = tmp_path / "out"
    assert vo_run(root, out) == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "4 of 4 frames lost (100 %" in line and "0 unreadable images" in line
    assert np.loadtxt(out / "00.txt").shape == (4, 12)
    assert vo_run(root, out, "--force", "--max-lost-fraction", "1") == 0


def documented_names() -> set[str]:
    """Every identifier written in backticks in docs/formats.md (`totals.lost_frames` gives both)."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    doc = re.sub(r"```.*?```", "", doc, flags=re.S)  # code blocks: the layouts, not key names
    return {w for code in re.findall(r"`([^`]+)`", doc) for w in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", code)}


def json_keys(x, skip=()) -> set[str]:
    if isinstance(x, dict):
        return {k for k in x if k not in skip} | {
            n for k, v in x.items() if k not in skip for n in json_keys(v, skip)
        }
    if isinstance(x, list):
        return {n for v in x for n in json_keys(v, skip)}
    return set()


def test_every_stats_key_is_documented_in_formats_md(still, tmp_path, capsys):
    out = tmp_path / "out"
    assert vo_run(still, out) == 0
    stats = json.loads((out / "00_stats.json").read_text())
    keys = json_keys(stats, skip=("config",))  # the configuration: docs/vo_config.md
    missing = keys - documented_names()
    assert not missing, f"SS_stats.json keys not in docs/formats.md: {sorted(missing)}"

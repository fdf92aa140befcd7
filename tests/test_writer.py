"""The KITTI-layout writer: layout and contents, determinism, resume == uninterrupted, workers == 1,
no overwrite without --force."""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
import yaml

from synth.rig import camera_poses
from synth.scene import EffectsSpec
from synth.testing import AcceleratingTrajectory, box_world, tiny_scene
from synth.writer import frame_chunks, render_sequence, sha256_file
from vo.errors import InputError
from vo.eval.io import read_kitti_poses, read_tum
from vo.geometry import inv_T
from vo.kitti_format import read_calib, read_depth, read_gray, read_times, read_velodyne

FRAMES = 5
# noise, blur and a LIDAR with range noise: every seeded stream takes part in the byte comparisons
EFFECTS = EffectsSpec(noise_std_dn=2.0, motion_blur_exposure_s=0.01, motion_blur_subframes=2,
                      vignetting_strength=0.2)


@pytest.fixture(scope="module")
def inputs():
    return box_world(2), AcceleratingTrajectory()


def _scene(**kw):
    return tiny_scene(frames=FRAMES, effects=EFFECTS, range_noise_std_m=0.02, **kw)


def _render(root, inputs, **kw):
    world, traj = inputs
    return render_sequence(_scene(), root, "00", world=world, trajectory=traj, quiet=True, **kw)


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, inputs):
    root = tmp_path_factory.mktemp("ref")
    _render(root, inputs)
    return root


def test_layout_and_contents(reference, inputs):
    root = reference
    seq = root / "sequences" / "00"
    for d, ext in (("image_0", "png"), ("image_1", "png"), ("depth_0", "png"), ("velodyne", "bin")):
        assert sorted(p.name for p in (seq / d).iterdir()) == [f"{i:06d}.{ext}" for i in range(FRAMES)]
    scene = _scene()
    img = read_gray(seq / "image_0" / "000000.png")
    assert img.shape == (scene.rig.height_px, scene.rig.width_px) and img.dtype == np.uint8
    depth = read_depth(seq / "depth_0" / "000002.png")
    assert (depth > 0).mean() > 0.5 and depth.max() < 120
    scan = read_velodyne(seq / "velodyne" / "000001.bin")
    assert scan.shape[1] == 4 and len(scan) > 100
    calib = read_calib(seq / "calib.txt")
    assert abs(calib.baseline_m - 0.54) < 1e-12
    np.testing.assert_allclose(calib.K, scene.rig.K)
    np.testing.assert_allclose(calib.P2, calib.P0)
    np.testing.assert_allclose(calib.T_c0_lidar, inv_T(scene.rig.T_body_cam0) @ scene.lidar.T_body_lidar)
    times = read_times(seq / "times.txt")
    np.testing.assert_allclose(times, np.arange(FRAMES) / 10.0)
    # ground truth: T_c0_ci of camera 0 from the trajectory, first pose the identity
    _, traj = inputs
    T_world_cam0, _ = camera_poses(scene.rig, traj.poses_at(times))
    expected = inv_T(T_world_cam0[0]) @ T_world_cam0
    poses = read_kitti_poses(root / "poses" / "00.txt")
    np.testing.assert_allclose(poses, expected, atol=1e-12)
    np.testing.assert_array_equal(poses[0], np.eye(4))
    stamps, poses_tum = read_tum(root / "poses" / "00_tum.txt")
    np.testing.assert_allclose(stamps, times)
    np.testing.assert_allclose(poses_tum, expected, atol=1e-9)
    assert yaml.safe_load((seq / "scene.yaml").read_text()) == scene.resolved
    # manifest: version, seed, frames, the SHA-256 of every file written (and only those)
    manifest = json.loads((root / "manifest.json").read_text())
    entry = manifest["sequences"]["00"]
    assert manifest["version"] and entry["seed"] == scene.seed and entry["frames"] == FRAMES
    files = {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()} - {"manifest.json"}
    assert set(entry["files"]) == files
    for rel, digest in entry["files"].items():
        assert sha256_file(root / rel) == digest
    assert not list(root.rglob(".*.tmp"))


def test_same_scene_same_seed_same_bytes_and_other_seed_differs(tmp_path, reference, inputs):
    _render(tmp_path / "again", inputs)
    assert tree_bytes(tmp_path / "again") == tree_bytes(reference)
    world, traj = inputs
    other = tiny_scene(frames=FRAMES, effects=EFFECTS, range_noise_std_m=0.02, seed=99)
    render_sequence(other, tmp_path / "seed99", world=world, trajectory=traj, quiet=True)
    a, b = tree_bytes(reference), tree_bytes(tmp_path / "seed99")
    assert a["sequences/00/image_0/000001.png"] != b["sequences/00/image_0/000001.png"]  # noise
    assert a["sequences/00/velodyne/000001.bin"] != b["sequences/00/velodyne/000001.bin"]  # range noise
    assert a["poses/00.txt"] == b["poses/00.txt"]


def test_resume_after_interruption_gives_the_same_bytes(tmp_path, reference, inputs):
    root = tmp_path / "resumed"
    _render(root, inputs, max_new_frames=2)  # "interrupted" after two frames: no poses, no manifest
    assert not (root / "manifest.json").exists() and not (root / "poses" / "00.txt").exists()
    seq = root / "sequences" / "00"
    assert len(list((seq / "image_0").iterdir())) == 2
    # what a kill in the middle of frame 2 leaves: some of its files and a temporary file
    (seq / "depth_0" / "000002.png").write_bytes(b"partial")
    (seq / "image_1" / ".000002.png.tmp").write_bytes(b"half")
    with pytest.raises(InputError, match="exists"):
        _render(root, inputs)
    _render(root, inputs, resume=True)
    assert tree_bytes(root) == tree_bytes(reference)


@pytest.mark.parametrize("stray", ["image_1/000099.png", "notes.txt"])
def test_resume_refuses_files_this_render_does_not_write(tmp_path, reference, inputs, stray):
    """A file in the sequence folder that the render would not write (a frame beyond its count, a
    note) is refused by name instead of being listed in the manifest as the render's own, where
    synth check would vouch for it and vo run refuse the sequence."""
    root = tmp_path / "r"
    shutil.copytree(reference, root)
    path = root / "sequences" / "00" / stray
    path.write_bytes(b"x")
    manifest = (root / "manifest.json").read_bytes()
    with pytest.raises(InputError, match=f"{path}: not a file of this render"):
        _render(root, inputs, resume=True)
    assert (root / "manifest.json").read_bytes() == manifest
    path.unlink()
    _render(root, inputs, resume=True)
    assert tree_bytes(root) == tree_bytes(reference)


def test_resume_refuses_a_different_scene(tmp_path, inputs):
    root = tmp_path / "r"
    _render(root, inputs, max_new_frames=1)
    world, traj = inputs
    other = tiny_scene(frames=FRAMES, effects=EFFECTS, range_noise_std_m=0.02, seed=6)
    with pytest.raises(InputError, match="cannot resume: .*differs: seed is 5 there, 6 now"):
        render_sequence(other, root, world=world, trajectory=traj, quiet=True, resume=True)


def test_two_workers_give_the_same_bytes_as_one(tmp_path, reference, inputs):
    _render(tmp_path / "w2", inputs, workers=2)
    assert tree_bytes(tmp_path / "w2") == tree_bytes(reference)


def test_no_overwrite_without_force(tmp_path, reference, inputs):
    root = tmp_path / "f"
    _render(root, inputs, max_new_frames=1)
    before = tree_bytes(root)
    with pytest.raises(InputError, match="--force"):
        _render(root, inputs)
    assert tree_bytes(root) == before
    (root / "sequences" / "00" / "image_0" / "stale.png").write_bytes(b"x")
    _render(root, inputs, force=True)
    assert tree_bytes(root) == tree_bytes(reference)


def test_second_sequence_keeps_the_first_in_the_manifest(tmp_path, inputs):
    world, traj = inputs
    root = tmp_path / "two"
    scene = tiny_scene(frames=2, lidar=False)
    render_sequence(scene, root, "00", world=world, trajectory=traj, quiet=True)
    render_sequence(scene, root, "01", world=world, trajectory=traj, quiet=True)
    manifest = json.loads((root / "manifest.json").read_text())
    assert set(manifest["sequences"]) == {"00", "01"}
    assert "sequences/01/image_0/000001.png" in manifest["sequences"]["01"]["files"]
    assert not (root / "sequences" / "00" / "velodyne").exists()


def test_frame_chunks_cover_every_frame_once():
    frames = list(range(3, 40))
    chunks = frame_chunks(frames, 3)
    assert [i for c in chunks for i in c] == frames
    assert all(c == list(range(c[0], c[-1] + 1)) for c in chunks)  # contiguous ranges


def test_helper_process_gives_the_same_bytes(tmp_path, reference, inputs):
    _render(tmp_path / "lp", inputs, helper_process=True)
    assert tree_bytes(tmp_path / "lp") == tree_bytes(reference)


def test_interrupt_mid_render_then_resume(tmp_path, reference, inputs):
    """A KeyboardInterrupt after two complete frames (as Ctrl-C would) leaves only complete frames;
    --resume finishes to the bytes of an uninterrupted run."""
    root = tmp_path / "ctrl_c"

    def interrupt(i):
        if i == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _render(root, inputs, on_frame=interrupt)
    seq = root / "sequences" / "00"
    assert not (root / "manifest.json").exists()
    frames = sorted(p.name for p in (seq / "image_0").iterdir())
    assert 2 <= len(frames) < FRAMES
    for name in frames:  # every visible frame is complete
        assert (seq / "depth_0" / name).exists() and (seq / "image_1" / name).exists()
    _render(root, inputs, resume=True)
    assert tree_bytes(root) == tree_bytes(reference)


def test_forced_rerender_drops_the_stale_manifest_entry_until_done(tmp_path, reference, inputs):
    root = tmp_path / "m"
    _render(root, inputs)
    assert json.loads((root / "manifest.json").read_text())["sequences"]["00"]
    _render(root, inputs, force=True, max_new_frames=1)  # interrupted re-render
    assert not (root / "manifest.json").exists()
    _render(root, inputs, resume=True)
    assert tree_bytes(root) == tree_bytes(reference)


def test_resume_redoes_a_frame_damaged_since_it_was_written(tmp_path, reference, inputs):
    """A kept frame is checked against its record: a truncated PNG, a changed scan or a deleted file
    is rendered again, not carried into the manifest."""
    root = tmp_path / "damaged"
    _render(root, inputs, max_new_frames=3)
    seq = root / "sequences" / "00"
    png = seq / "image_0" / "000001.png"
    png.write_bytes(png.read_bytes()[:1000])
    scan = seq / "velodyne" / "000000.bin"
    scan.write_bytes(scan.read_bytes()[:-16] + bytes(16))
    (seq / "depth_0" / "000002.png").unlink()
    _render(root, inputs, resume=True)
    assert tree_bytes(root) == tree_bytes(reference)


def test_resume_of_a_finished_render_keeps_its_frames_unless_damaged(tmp_path, reference, inputs):
    root = tmp_path / "finished"
    _render(root, inputs)
    seq = root / "sequences" / "00"
    (seq / "image_1" / "000003.png").write_bytes(b"not a png")
    rendered = []
    _render(root, inputs, resume=True, on_frame=rendered.append)
    assert rendered == [3]  # the manifest's hashes vouch for the others
    assert tree_bytes(root) == tree_bytes(reference)


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_files_and_folders_get_the_mode_of_a_plain_write_under_the_umask(tmp_path, inputs, umask):
    """Atomic writes must not leave the temporary file's 0600: a dataset is as readable as any file
    the user writes (0644 and 0755 under umask 022; 0600 and 0700 under 077)."""
    from vo.eval.io import write_bytes_atomic

    old = os.umask(umask)
    try:
        plain = tmp_path / "plain"
        plain.write_bytes(b"x")
        write_bytes_atomic(tmp_path / "atomic", b"x")
        write_bytes_atomic(plain, b"y")  # replacing an existing file
        world, traj = inputs
        root = tmp_path / "data"
        render_sequence(tiny_scene(frames=2), root, world=world, trajectory=traj, quiet=True)
    finally:
        os.umask(old)
    file_mode, dir_mode = 0o666 & ~umask, 0o777 & ~umask
    assert stat.S_IMODE((tmp_path / "atomic").stat().st_mode) == file_mode
    assert stat.S_IMODE(plain.stat().st_mode) == file_mode
    paths = [root, *root.rglob("*")]
    assert len(paths) > 10
    for p in paths:
        assert stat.S_IMODE(p.stat().st_mode) == (dir_mode if p.is_dir() else file_mode), p

"""benchmarks/blender_street.py without Blender: the poses, the calibration and the layout it writes
are what ``vo run`` reads (bpy itself runs only in its own environment, see the script)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from vo.eval.io import read_kitti_poses
from vo.kitti_format import encode_depth, read_calib

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "blender_street.py"


def _module():
    spec = importlib.util.spec_from_file_location("blender_street", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_poses_are_opencv_cameras_looking_along_the_road():
    B = _module()
    poses = B.camera_poses(60, 10.0, 10.0)
    for T in poses:
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        assert R[2, 1] < -0.99  # the camera's y axis points down (world z is up)
    step = np.diff(poses[:, :3, 3], axis=0)
    fwd = poses[:-1, :3, 2]
    assert np.all(np.einsum("ij,ij->i", step, fwd) / np.linalg.norm(step, axis=1) > 0.99)
    assert 0.7 < np.linalg.norm(step, axis=1).min() and np.linalg.norm(step, axis=1).max() < 1.3


def test_blender_camera_axes():
    B = _module()
    # A point ahead of the OpenCV camera (z > 0), right (x > 0) and below (y > 0) sits in Blender's
    # camera frame at -z (Blender cameras look down -z), x > 0 and y < 0 (y up).
    p_cv = np.array([1.0, 2.0, 5.0, 1.0])
    p_bl = np.linalg.inv(B.BLENDER_FROM_CV) @ p_cv
    assert np.allclose(p_bl[:3], [1.0, -2.0, -5.0])


def test_written_layout_reads_back(tmp_path):
    B = _module()
    poses = B.camera_poses(12, 10.0, 10.0)
    (tmp_path / "sequences" / "00").mkdir(parents=True)
    K = B.intrinsics(1241, 376)
    B.write_kitti(tmp_path, K, poses, 10.0)
    seq = tmp_path / "sequences" / "00"
    calib = read_calib(seq / "calib.txt")
    assert np.allclose(calib.P0[:, :3], K, rtol=0, atol=1e-9)
    assert calib.P0[0, 2] == 1241 / 2 - 0.5 and calib.P0[1, 2] == 376 / 2 - 0.5
    assert np.isclose(-calib.P1[0, 3] / calib.P1[0, 0], B.BASELINE_M, rtol=1e-12)
    times = np.loadtxt(seq / "times.txt")
    assert np.allclose(times, np.arange(12) / 10.0)
    gt = read_kitti_poses(tmp_path / "poses" / "00.txt")
    assert np.allclose(gt[0], np.eye(4), atol=1e-12)
    want = np.linalg.inv(poses[0]) @ poses
    assert np.allclose(gt, want, rtol=0, atol=1e-9)


def test_depth_is_written_in_synths_depth_encoding():
    B = _module()
    assert B.encode_depth is encode_depth  # the layout's one encoder, not a copy
    z = np.array([[1.0, 10.5, 255.99], [256.0, np.inf, 0.0]], dtype=np.float32)
    q = B.encode_depth(z)
    assert q.dtype == np.uint16
    assert q[0].tolist() == [256, 2688, 65533]  # metres * 256, rounded
    assert q[1].tolist() == [0, 0, 0]  # beyond the encoding, no surface, none

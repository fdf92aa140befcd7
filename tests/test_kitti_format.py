"""The KITTI layout conventions in vo.kitti_format: exact round trips and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from vo.errors import InputError
from vo.kitti_format import (
    DEPTH_MAX_M,
    Calib,
    decode_depth,
    encode_depth,
    format_calib,
    format_times,
    frame_name,
    read_calib,
    read_gray,
    read_times,
    read_velodyne,
    velodyne_bytes,
)


def _calib(with_tr: bool = True) -> Calib:
    fx, cx, cy, b = 718.856, 607.1928, 185.2157, 0.54
    P0 = np.array([[fx, 0, cx, 0], [0, fx, cy, 0], [0, 0, 1, 0]], dtype=float)
    P1 = P0.copy()
    P1[0, 3] = -fx * b
    T = None
    if with_tr:
        T = np.array([[0, -1, 0, 0.0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1]], dtype=float)
    return Calib(P0, P1, P0.copy(), P1.copy(), T)


def test_frame_name_is_six_digits():
    assert frame_name(0) == "000000"
    assert frame_name(1234) == "001234"


def test_calib_round_trip_is_exact(tmp_path):
    calib = _calib()
    path = tmp_path / "calib.txt"
    path.write_text(format_calib(calib))
    back = read_calib(path)
    for key in ("P0", "P1", "P2", "P3", "T_c0_lidar"):
        np.testing.assert_array_equal(getattr(back, key), getattr(calib, key))
    assert back.baseline_m == pytest.approx(0.54, abs=1e-12)
    assert path.read_text().splitlines()[0].startswith("P0: ")
    assert path.read_text().splitlines()[-1].startswith("Tr: ")


def test_real_kitti_calib_without_tr(tmp_path):
    calib = _calib(with_tr=False)
    path = tmp_path / "calib.txt"
    text = "".join(line + "\n" for line in format_calib(calib).splitlines() if line[:2] in ("P0", "P1"))
    path.write_text(text)
    back = read_calib(path)
    assert back.P2 is None and back.T_c0_lidar is None
    np.testing.assert_array_equal(back.K, calib.P0[:, :3])
    path.write_text("# rectified, from the rig's calibration\n" + text.replace("P1", "  # P1 follows\nP1"))
    again = read_calib(path)  # comment lines are skipped
    np.testing.assert_array_equal(again.P1, back.P1)
    T = _calib(with_tr=True).T_c0_lidar
    path.write_text(text + "Tr: " + " ".join(repr(float(v)) for v in T.ravel()) + "\n")  # Tr as 4x4
    np.testing.assert_array_equal(read_calib(path).T_c0_lidar, T)
    T_bad = T.copy()
    T_bad[3, 0] = 0.5
    path.write_text(text + "Tr: " + " ".join(repr(float(v)) for v in T_bad.ravel()) + "\n")
    with pytest.raises(InputError, match="key Tr: a 4x4 transform's last row must be 0 0 0 1"):
        read_calib(path)


def test_a_single_camera_calib_has_no_p1_and_no_baseline(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text("P0: 700 0 600 0 0 700 180 0 0 0 1 0\n")
    calib = read_calib(path)
    assert calib.P1 is None and calib.K[0, 0] == 700.0
    with pytest.raises(ValueError, match="no P1"):
        _ = calib.baseline_m
    again = tmp_path / "again.txt"
    again.write_text(format_calib(calib))  # the absent keys stay absent
    back = read_calib(again)
    assert back.P1 is None and np.array_equal(back.P0, calib.P0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("P0: 1 2 3\n", "key P0: expected 12 numbers, got 3"),
        ("P1: " + "1 " * 12 + "\n", "missing key P0"),
        ("P0: " + "1 " * 12 + "\nP1: " + "x " * 12 + "\n", "key P1: not a list of numbers"),
        ("P0: " + "1 " * 12 + "\nP9: " + "1 " * 12 + "\n", "unknown key 'P9'"),
        ("P0: " + "1 " * 12 + "\nP0: " + "1 " * 12 + "\n", "duplicate key P0"),
        ("P0: " + "nan " * 12 + "\n", "non-finite"),
    ],
)
def test_bad_calib_names_file_and_key(tmp_path, text, message):
    path = tmp_path / "calib.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as err:
        read_calib(path)
    assert str(path) in str(err.value)


def test_missing_calib_is_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read calibration"):
        read_calib(tmp_path / "nope.txt")


def test_depth_encoding_is_round_half_metres_times_256():
    d = np.array([[0.0, 1.0, 1.0 + 1 / 512 + 1e-9, np.nan], [-1.0, DEPTH_MAX_M, DEPTH_MAX_M + 0.01, np.inf]])
    enc = encode_depth(d)
    assert enc.dtype == np.uint16
    np.testing.assert_array_equal(enc, [[0, 256, 257, 0], [0, 65535, 0, 0]])
    dec = decode_depth(enc)
    # Quantisation error is at most half a step (1/512 m, under 2 mm) for every valid depth.
    valid = enc > 0
    assert np.abs(dec[valid] - d[valid]).max() <= 1 / 512 + 1e-6


def test_times_round_trip_and_errors(tmp_path):
    t = np.arange(5) * 0.1
    path = tmp_path / "times.txt"
    path.write_text(format_times(t))
    np.testing.assert_allclose(read_times(path), t, rtol=0, atol=1e-9)
    path.write_text("0.0\n0.1\n0.1\n")
    with pytest.raises(InputError, match=r"times.txt:3: timestamps not strictly increasing"):
        read_times(path)
    path.write_text("\n\n0.0\r\n0.1\n\n0.1\n\n")  # blank lines skipped, the error on its own line
    with pytest.raises(InputError, match=r"times.txt:6: timestamps not strictly increasing"):
        read_times(path)
    path.write_text("0 0.0\n1 0.1\n")  # an index column is not a second frame
    with pytest.raises(InputError, match=r"times.txt:1: expected one timestamp a line, got 2 values"):
        read_times(path)
    path.write_text("0.0\n0.1s\n")
    with pytest.raises(InputError, match=r"times.txt:2: not a number"):
        read_times(path)
    path.write_text("0.0\nnan\n")
    with pytest.raises(InputError, match=r"times.txt:2: non-finite timestamp"):
        read_times(path)
    path.write_text("1.0e-1\n2.0E-1\n\n")
    np.testing.assert_allclose(read_times(path), [0.1, 0.2], rtol=0, atol=0)
    path.write_text("".join(f"{1317384506000000000 + i * 100000000}\n" for i in range(4)))  # nanoseconds
    with pytest.raises(InputError, match=r"times.txt: frames 1e\+08 s apart .median.: timestamps in nano"):
        read_times(path)
    path.write_text("".join(f"{1317384506.0 + i * 0.1:.6f}\n" for i in range(4)))  # epoch seconds
    assert read_times(path)[0] == 1317384506.0


def test_velodyne_round_trip_and_truncated_file(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(100, 4)).astype(np.float32)
    path = tmp_path / "000000.bin"
    path.write_bytes(velodyne_bytes(pts))
    np.testing.assert_array_equal(read_velodyne(path), pts)
    path.write_bytes(velodyne_bytes(pts)[:-3])
    with pytest.raises(InputError, match="not a multiple of 16"):
        read_velodyne(path)


def test_corrupt_image_is_input_error(tmp_path):
    path = tmp_path / "000000.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(InputError, match="000000.png: cannot read image"):
        read_gray(path)

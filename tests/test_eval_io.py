"""Pose-file readers and writers (vo.eval.io): exact round trips and one-line errors naming file:line."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vo.errors import InputError
from vo.eval import io


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T[:, :3, 3] = rng.normal(scale=100.0, size=(n, 3))
    return T


def test_kitti_round_trip_is_exact(tmp_path):
    T = random_poses(np.random.default_rng(1), 50)
    path = tmp_path / "p.txt"
    io.write_kitti_poses(path, T)
    assert np.array_equal(io.read_kitti_poses(path), T)
    assert io.format_kitti_poses(T).count("\n") == 50
    assert not list(tmp_path.glob(".*tmp"))  # no temporary left behind


def test_tum_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    T = random_poses(rng, 40)
    stamps_s = 1.6e9 + np.cumsum(rng.uniform(0.01, 0.1, 40))
    path = tmp_path / "p_tum.txt"
    io.write_tum_poses(path, stamps_s, T)
    s2, T2 = io.read_tum(path)
    assert np.array_equal(s2, stamps_s)
    np.testing.assert_allclose(T2, T, atol=1e-12)
    first = path.read_text().splitlines()[0].split()
    assert len(first) == 8 and float(first[7]) >= 0.0  # qw last, w >= 0


def test_tum_quaternion_order(tmp_path):
    # 90 degrees about z: qx qy qz qw = 0 0 sin45 cos45
    path = tmp_path / "q.txt"
    path.write_text(f"# comment\n0.0 1 2 3 0 0 {float(np.sin(np.pi / 4))!r} {float(np.cos(np.pi / 4))!r}\n")
    stamps_s, T = io.read_tum(path)
    np.testing.assert_allclose(T[0, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_array_equal(T[0, :3, 3], [1, 2, 3])


def test_euroc_csv_w_first_and_ns(tmp_path):
    path = tmp_path / "gt.csv"
    c, s = float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4))
    path.write_text(
        "#timestamp, p_x, p_y, p_z, q_w, q_x, q_y, q_z, v\n"
        f"1403715524907143168,1,2,3,{c!r},0,0,{s!r},9\n"
        f"1403715524912143104,1,2,3,1,0,0,0,9\n"
    )
    stamps_s, T = io.read_euroc_csv(path)
    np.testing.assert_allclose(stamps_s, [1403715524.907143168, 1403715524.912143104], rtol=0, atol=1e-6)
    np.testing.assert_allclose(T[0, :3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


KITTI_BAD = [
    ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n", ":2: expected 12 numbers"),
    ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 x 0 0 1 0\n", ":2: not a number: 'x'"),
    ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 nan 0 1 0 0 0 0 1 0\n", ":2: non-finite"),
    ("\n# header\n1 0 0 0 0 1.01 0 0 0 0 1 0\n", ":3: rotation is not orthonormal"),
    ("1 0 0 0 0 1 0 0 0 0 -1 0\n", ":1: rotation is not orthonormal"),  # reflection, det -1
    ("# only a comment\n", "no poses"),
]
TUM_BAD = [
    ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", ":2: duplicate timestamp"),
    ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n1.5 0 0 0 0 0 0 1\n", ":3: unsorted timestamp"),
    ("1 0 0 0 0 0 0 1.1\n", ":1: quaternion norm"),
    ("1 0 0 0 0 0 0 1 5\n", ":1: expected 8 numbers"),
    ("1 0 0 0 0 0 0 inf\n", ":1: non-finite"),
]


@pytest.mark.parametrize(
    "reader, content, message",
    [(io.read_kitti_poses, c, m) for c, m in KITTI_BAD] + [(io.read_tum, c, m) for c, m in TUM_BAD],
)
def test_errors_name_file_and_line(tmp_path, reader, content, message):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(InputError, match="bad.txt") as e:
        reader(path)
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_duplicates_kept_on_request(tmp_path):
    path = tmp_path / "dup.txt"
    path.write_text("1 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n")
    stamps_s, T = io.read_tum(path, keep_duplicates=True)
    assert stamps_s.tolist() == [1.0, 1.0, 2.0] and T[1, 0, 3] == 1.0
    path.write_text("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=":2: unsorted"):
        io.read_tum(path, keep_duplicates=True)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="nope.txt: no such file"):
        io.read_kitti_poses(tmp_path / "nope.txt")


def test_inline_comments_and_line_numbers_after_comments(tmp_path):
    path = tmp_path / "c.txt"
    path.write_text("# header\n\n0.0 0 0 0 0 0 0 1  # start\n1.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=r"c.txt:5: duplicate timestamp 1.0 \(line 4"):
        io.read_tum(path)
    stamps_s, _ = io.read_tum(path, keep_duplicates=True)
    assert stamps_s.tolist() == [0.0, 1.0, 1.0]


def test_euroc_short_row_names_its_line(tmp_path):
    path = tmp_path / "gt.csv"
    path.write_text("#t,px,py,pz,qw,qx,qy,qz\n1,0,0,0,1,0,0,0,5\n2,0,0,0,1,0,0\n")
    with pytest.raises(InputError, match=r"gt.csv:3: expected at least 8 numbers"):
        io.read_euroc_csv(path)

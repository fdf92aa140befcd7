"""The KITTI-layout reader and ``vo run`` on bad input: every case exits 2 with a message naming the
file or key; the VO configuration (YAML + --set) is typed and validated."""

from __future__ import annotations

import numpy as np
import pytest

from vo.cli import main
from vo.config import VOConfig, config_from_dict, load_config
from vo.dataset import open_sequence
from vo.errors import InputError
from vo.kitti_format import Calib, format_calib, format_times

FX, CX, CY, B = 400.0, 80.0, 60.0, 0.5


def P(tx: float = 0.0) -> np.ndarray:
    return np.array([[FX, 0, CX, tx], [0, FX, CY, 0], [0, 0, 1, 0]], dtype=float)


def make_sequence(root, n=3, size=(160, 120), right_size=None, calib=None, seed=0, disparity_px=None):
    """A sequence of ``n`` frames. Default: unrelated noise images (nothing can be tracked, every frame
    is lost). With ``disparity_px``: a still camera in front of a textured fronto-parallel plane at
    ``FX * B / disparity_px`` metres, the same pair at every frame (VO tracks it; the true poses are
    the identity)."""
    import cv2

    rng = np.random.default_rng(seed)
    seq = root / "sequences" / "00"
    (seq / "image_0").mkdir(parents=True)
    (seq / "image_1").mkdir()
    if disparity_px is not None:
        w, h = size
        plane = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + disparity_px)).astype(np.float32), (0, 0), 1.5)
        plane = cv2.normalize(plane, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        left, right = plane[:, :w], plane[:, disparity_px : disparity_px + w]  # u_right = u_left - d
    for i in range(n):
        w, h = size
        img = left if disparity_px is not None else rng.integers(0, 255, (h, w), dtype=np.uint8)
        cv2.imwrite(str(seq / "image_0" / f"{i:06d}.png"), img)
        w, h = right_size or size
        img = right if disparity_px is not None else rng.integers(0, 255, (h, w), dtype=np.uint8)
        cv2.imwrite(str(seq / "image_1" / f"{i:06d}.png"), img)
    (seq / "times.txt").write_text(format_times(np.arange(n) * 0.1))
    (seq / "calib.txt").write_text(calib if calib is not None else format_calib(Calib(P(), P(-FX * B))))
    return root


def test_open_good_sequence(tmp_path):
    ds = open_sequence(make_sequence(tmp_path), "00")
    assert len(ds) == 3 and ds.image_size == (160, 120)
    cam = ds.camera
    assert (cam.fx, cam.cx, cam.cy) == (FX, CX, CY) and cam.baseline_m == pytest.approx(B)
    f = ds.load(2)
    assert f.left.shape == (120, 160) and f.left.dtype == np.uint8 and f.t_s == pytest.approx(0.2)


@pytest.mark.parametrize(
    "case, needle",
    [
        ("missing_image", "000001.png"),
        ("jpeg_images", "times.txt; 000000.jpg is there: the layout's images are PNG"),
        ("size_mismatch", "differs from the left image"),
        ("no_P1", "missing key P1"),
        ("not_rectified", "not the rectified partner"),
        ("negative_baseline", "baseline"),
        ("no_sequence", "sequence folder not found"),
        ("short_times", "image_0/000002.png: 1 image beyond the 2 frames of"),
        ("times_two_columns", "times.txt:1: expected one timestamp a line, got 2 values"),
        ("sixteen_bit", "image_0/000000.png: a 16-bit PNG"),
        ("calib_of_another_size", "outside the 160x120 image 000000.png: a calibration of another image"),
    ],
)
def test_bad_sequences_raise_input_error_and_exit_2(tmp_path, capsys, case, needle):
    root = tmp_path / "data"
    if case == "missing_image":
        make_sequence(root)
        (root / "sequences/00/image_1/000001.png").unlink()
    elif case == "jpeg_images":
        make_sequence(root)
        for p in (root / "sequences/00/image_1").iterdir():
            p.rename(p.with_suffix(".jpg"))
    elif case == "size_mismatch":
        make_sequence(root, right_size=(150, 120))
    elif case == "no_P1":
        make_sequence(root, calib="P0: " + " ".join(map(str, P().ravel())) + "\n")
    elif case == "not_rectified":
        P1 = P(-FX * B)
        P1[1, 2] += 3.0  # right principal point moved: not a rectified pair
        make_sequence(root, calib=format_calib(Calib(P(), P1)))
    elif case == "negative_baseline":
        make_sequence(root, calib=format_calib(Calib(P(), P(+FX * B))))
    elif case == "no_sequence":
        root.mkdir()
    elif case == "short_times":  # a times.txt shorter than the images would cut the run short
        make_sequence(root)
        (root / "sequences/00/times.txt").write_text(format_times(np.arange(2) * 0.1))
    elif case == "sixteen_bit":  # every frame would be lost to it: refused at open
        import cv2

        make_sequence(root)
        for p in sorted((root / "sequences/00/image_0").iterdir()):
            cv2.imwrite(str(p), cv2.imread(str(p), cv2.IMREAD_UNCHANGED).astype(np.uint16) * 256)
    elif case == "calib_of_another_size":  # the images halved, calib.txt left as it was
        K2 = P()
        K2[0, 2] = 2 * CX
        make_sequence(root, calib=format_calib(Calib(K2, K2 + [[0, 0, 0, -FX * B], [0] * 4, [0] * 4])))
    elif case == "times_two_columns":
        make_sequence(root)
        (root / "sequences/00/times.txt").write_text("".join(f"{i} {i * 0.1}\n" for i in range(3)))
    with pytest.raises(InputError, match=needle):
        open_sequence(root, "00")
    rc = main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "out"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1


# KITTI odometry's colour pair (P2, P3 of sequences 04-12's calib.txt), each K [I | t] with its own
# translation from the reference camera 0: written as P0 / P1 to run VO on image_2 / image_3.
KITTI_P2 = [707.0912, 0.0, 601.8873, 46.88783, 0.0, 707.0912, 183.1104, 0.1178601, 0.0, 0.0, 1.0, 0.006203223]
KITTI_P3 = [707.0912, 0.0, 601.8873, -333.4597, 0.0, 707.0912, 183.1104, 1.93013, 0.0, 0.0, 1.0, 0.003318498]


def test_a_colour_pair_with_its_own_translations_is_a_rectified_rig(tmp_path, capsys):
    """Projection matrices that both carry a translation (KITTI's P2 / P3) are a rectified pair when
    camera 1's centre lies along x of camera 0's (here 3.3 mm off over 0.535 m): the baseline is the
    difference of the two centres, not -P1[0,3] / fx (0.4716 m, 12 % short). Further off the x axis
    (5 % of the baseline) is not a rectified pair."""
    P2, P3 = (np.array(v).reshape(3, 4) for v in (KITTI_P2, KITTI_P3))
    size = (1226, 370)
    ds = open_sequence(make_sequence(tmp_path / "a", n=2, size=size, calib=format_calib(Calib(P2, P3))), "00")
    t2, t3 = (np.linalg.solve(P[:, :3], P[:, 3]) for P in (P2, P3))
    assert ds.camera.baseline_m == pytest.approx(t2[0] - t3[0], abs=1e-12)
    assert ds.camera.baseline_m == pytest.approx(0.53545, abs=1e-5)
    off = P3.copy()
    off[1, 3] += 0.05 * 0.5354 * 707.0912  # camera 1 5 % of the baseline below camera 0
    root = make_sequence(tmp_path / "b", n=2, size=size, calib=format_calib(Calib(P2, off)))
    assert main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not the rectified partner" in err[0] and "off the x axis" in err[0], err


def test_a_principal_point_far_from_the_centre_is_a_warning(tmp_path, caplog):
    """Near a corner, inside the image (the images downscaled, calib.txt left as it was; also what
    an unusual rig could have): a warning naming calib.txt, and the sequence opens."""
    Pc = P()
    Pc[:2, 2] = [150.0, 110.0]
    root = make_sequence(tmp_path, calib=format_calib(Calib(Pc, Pc + [[0, 0, 0, -FX * B], [0] * 4, [0] * 4])))
    with caplog.at_level("WARNING", logger="vo.dataset"):
        open_sequence(root, "00")
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1, msgs
    assert "calib.txt: key P0: principal point (150, 110) far from the centre" in msgs[0], msgs
    caplog.clear()
    with caplog.at_level("WARNING", logger="vo.dataset"):
        open_sequence(make_sequence(tmp_path / "centred"), "00")
    assert not caplog.records


def test_a_missing_sequence_names_the_ones_there(tmp_path, capsys):
    root = tmp_path / "data"
    make_sequence(root)
    (root / "sequences" / "00").rename(root / "sequences" / "07")
    rc = main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert "sequences/00: sequence folder not found" in err[0] and "holds 07: pass --sequence 07" in err[0]
    assert main(["run", str(root), "--sequence", "07", "--mode", "stereo", "--out", str(tmp_path / "out"),
                 "--quiet"]) in (0, 1)  # runs (noise images: every frame is lost, exit 1)
    with pytest.raises(InputError, match="expected the KITTI layout"):
        open_sequence(tmp_path / "elsewhere", "00")
    # ROOT given as the sequence folder: the hint names the dataset root above it
    with pytest.raises(InputError, match=r"sequences/07 is a sequence folder itself: ROOT is the dataset"):
        open_sequence(root / "sequences" / "07", "00")
    # folders not named as sequences: no hint to pass a --sequence that would be refused
    (root / "sequences" / "07").rename(root / "sequences" / "7")
    with pytest.raises(InputError, match=r"holds 7; sequence folders are named by two digits, 00-99: "
                                         r"rename 7 to 07\)"):
        open_sequence(root, "00")


def test_bad_arguments_exit_2(tmp_path, capsys):
    root = make_sequence(tmp_path / "data")
    out = str(tmp_path / "out")
    assert main(["run", str(root), "--mode", "mono_lidar", "--out", out]) == 2
    assert "missing key Tr" in capsys.readouterr().err  # make_sequence writes neither Tr nor scans
    assert main(["run", str(root), "--mode", "stereo", "--set", "frontend.grid_cel_px=3", "--out", out]) == 2
    assert "frontend.grid_cel_px" in capsys.readouterr().err
    bad = ["--set", "frontend.grid_cell_px=abc"]
    assert main(["run", str(root), "--mode", "stereo", *bad, "--out", out]) == 2
    assert "expected an integer" in capsys.readouterr().err
    assert main(["run", str(root), "--sequence", "7", "--mode", "stereo", "--out", out]) == 2
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("backend:\n  pnp_method: dlt\n")
    assert main(["run", str(root), "--mode", "stereo", "--config", str(cfg), "--out", out]) == 2
    assert "backend.pnp_method" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    (tmp_path / "a_file").write_text("")  # OUT that cannot be made: refused before the run, not after it
    assert main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "a_file" / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a_file/out: --out cannot be created" in err[0], err
    assert "a_file is not a folder" in err[0], err
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".vo-run")] == []


def test_corrupt_image_during_run_is_a_lost_frame_not_an_error(tmp_path, capfd):
    """A corrupt and a truncated image in the middle of a run: every pose is written, those two frames
    are flagged lost and unreadable (per frame and in the totals), the others are tracked. A left
    image cut short is ours to report: libpng's own error line does not reach stderr."""
    import json

    root = make_sequence(tmp_path / "data", n=6, size=(320, 240), disparity_px=25)
    seq = root / "sequences/00"
    (seq / "image_0/000002.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    right = seq / "image_1/000003.png"
    right.write_bytes(right.read_bytes()[:1000])  # truncated
    ds = open_sequence(root, "00")  # open-time checks only read headers of the first pair
    with pytest.raises(InputError, match="000002.png"):
        ds.load(2)
    left = seq / "image_0/000004.png"
    cut = left.read_bytes()[:-200]  # a left image cut short: refused before libpng prints its own error
    left.write_bytes(cut)
    with pytest.raises(InputError, match=r"000004.png: cannot read image \(truncated: \d+ bytes, no IEND"):
        ds.load(4)
    capfd.readouterr()
    out = tmp_path / "out"
    assert main(["run", str(root), "--mode", "stereo", "--out", str(out), "--quiet"]) == 0  # 3 of 6 lost
    assert "libpng" not in capfd.readouterr().err
    T = np.loadtxt(out / "00.txt")
    assert T.shape == (6, 12) and np.isfinite(T).all()
    assert len((out / "00_tum.txt").read_text().splitlines()) == 6
    stats = json.loads((out / "00_stats.json").read_text())
    frames = stats["frames"]
    assert [f["unreadable"] for f in frames] == [False, False, True, True, True, False]
    assert [f["lost"] for f in frames] == [False, False, True, True, True, False]
    assert "000002.png" in frames[2]["reason"] and "000003.png" in frames[3]["reason"]
    assert stats["totals"]["unreadable_frames"] == 3 and stats["totals"]["unreadable_indices"] == [2, 3, 4]
    assert stats["totals"]["lost_frames"] == 3
    assert frames[5]["tracked"] > 100  # tracked across the gap from frame 1
    assert np.abs(T[:, [3, 7, 11]]).max() < 0.01  # a still camera: every position within 1 cm of 0


def test_a_run_that_starts_late_says_where_its_trajectory_is_anchored(tmp_path, caplog):
    """Black first frames: nothing ties the frame where tracking starts to frame 0's camera; the
    warning says so, and a run that starts at frame 0 says nothing."""
    import cv2

    root = make_sequence(tmp_path / "data", n=8, size=(320, 240), disparity_px=25)
    for cam in ("image_0", "image_1"):
        for i in (0, 1):
            cv2.imwrite(str(root / "sequences/00" / cam / f"{i:06d}.png"), np.zeros((240, 320), np.uint8))
    with caplog.at_level("WARNING", logger="vo.pipeline"):
        assert main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "out"), "--quiet"]) == 0
    msgs = [r.getMessage() for r in caplog.records if "anchored" in r.getMessage()]
    assert msgs == ["frames 0-1 lost before tracking started at frame 2: the trajectory is anchored at "
                    "frame 2 (frames 0-1 at its pose), not at frame 0"], msgs
    caplog.clear()
    root = make_sequence(tmp_path / "good", n=3, size=(320, 240), disparity_px=25)
    with caplog.at_level("WARNING", logger="vo.pipeline"):
        assert main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "out2"), "--quiet"]) == 0
    assert not [r for r in caplog.records if "anchored" in r.getMessage()]


def test_a_run_lost_to_swapped_or_unrectified_images_says_so(tmp_path, capsys):
    """Every frame lost because image_0 and image_1 are swapped, or the right images sit 6 rows
    lower (not rectified): the check's line says which, from the pair's matches."""
    import cv2

    root = make_sequence(tmp_path / "data", n=4, size=(320, 240), disparity_px=25)
    seq = root / "sequences/00"
    (seq / "image_0").rename(seq / "tmp")
    (seq / "image_1").rename(seq / "image_0")
    (seq / "tmp").rename(seq / "image_1")
    assert main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "o1"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "frames lost" in err and "disparities are negative" in err and "swapped?" in err, err
    root = make_sequence(tmp_path / "shifted", n=4, size=(320, 240), disparity_px=25)
    for p in (root / "sequences/00/image_1").iterdir():
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(p), np.vstack([img[:1].repeat(6, axis=0), img[:-6]]))
    assert main(["run", str(root), "--mode", "descriptor", "--out", str(tmp_path / "o2"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "apart in rows" in err and "not rectified" in err, err


def _bad_deflate(path) -> None:
    """Damage the compressed pixels of the PNG ``path`` and recompute the chunk's CRC: a file whose
    chunks are all whole and check, but which fails to decode."""
    import zlib

    data = bytearray(path.read_bytes())
    pos = 8
    while data[pos + 4:pos + 8] != b"IDAT":
        pos += 12 + int.from_bytes(data[pos:pos + 4], "big")
    length = int.from_bytes(data[pos:pos + 4], "big")
    data[pos + 10:pos + 10 + length // 2] = bytes(length // 2)
    data[pos + 8 + length:pos + 12 + length] = zlib.crc32(data[pos + 4:pos + 8 + length]).to_bytes(4, "big")
    path.write_bytes(bytes(data))


def test_right_images_are_decoded_when_first_needed_and_a_bad_one_then_loses_only_its_frame(tmp_path):
    """The flow front end needs a right image only at keyframes: ``load`` checks it (size, every chunk
    whole) and leaves the decoding to its first use. One that passes the check and still fails to
    decode, at the first frame (which needs it), makes that frame lost and unreadable, naming the
    file; at a frame that never needs it, nothing is lost. Each pose is that of the full decoding."""
    import json

    from vo.kitti_format import read_gray

    root = make_sequence(tmp_path / "data", n=6, size=(320, 240), disparity_px=25)
    seq = root / "sequences/00"
    frame = open_sequence(root, "00").load(2)
    assert not frame.right_decoded
    assert np.array_equal(frame.right, read_gray(seq / "image_1/000002.png")) and frame.right_decoded
    _bad_deflate(seq / "image_1/000000.png")
    _bad_deflate(seq / "image_1/000003.png")
    bad = open_sequence(root, "00").load(0)  # passes load's check
    with pytest.raises(InputError, match="000000.png: cannot read image"):
        bad.right  # noqa: B018
    out = tmp_path / "out"
    assert main(["run", str(root), "--mode", "stereo", "--out", str(out), "--quiet"]) == 0
    stats = json.loads((out / "00_stats.json").read_text())
    frames = stats["frames"]
    assert [f["unreadable"] for f in frames] == [True, False, False, False, False, False]
    assert [f["lost"] for f in frames] == [True, True, False, False, False, False]  # 1 re-initialises
    assert "000000.png" in frames[0]["reason"]
    assert frames[1]["keyframe"] and frames[3]["tracked"] > 100 and not frames[3]["keyframe"]
    assert stats["totals"]["unreadable_indices"] == [0]
    T = np.loadtxt(out / "00.txt")
    assert T.shape == (6, 12) and np.abs(T[:, [3, 7, 11]]).max() < 0.01  # a still camera


def test_a_run_decodes_the_right_images_of_its_keyframes_only(short_street_half):
    """On a rendered street: the right images a flow-stereo run decodes (counted by the frame cache)
    are those of its keyframes, and its poses are those of a run that decodes every right image."""
    from vo.config import load_config
    from vo.dataset import FrameCache, StereoSequence
    from vo.pipeline import run_sequence

    class Eager(StereoSequence):
        def load(self, index):
            frame = super().load(index)
            frame.right  # noqa: B018
            return frame

    cache = FrameCache(1 << 30)
    config = load_config(None, [])
    lazy = run_sequence(open_sequence(short_street_half, "00", cache), config, "stereo")
    eager = run_sequence(Eager(short_street_half, "00"), config, "stereo")
    rights = [k for k in cache._entries if "image_1" in k[0]]
    keyframes = [f.index for f in lazy.frames if f.keyframe]
    assert not any(f.lost for f in lazy.frames) and 0 < len(keyframes) < len(lazy.frames) // 2
    assert sorted(int(k[0][-10:-4]) for k in rights) == keyframes
    assert lazy.T_c0_ci.tobytes() == eager.T_c0_ci.tobytes()


def test_config_defaults_yaml_and_overrides(tmp_path):
    default = VOConfig()
    assert default.frontend.grid_cell_px is None and default.frontend.pyramid_levels == 4  # None: auto
    assert default.frontend.fb_max_px == 0.2
    path = tmp_path / "c.yaml"
    path.write_text("frontend:\n  grid_cell_px: 40\nstereo:\n  max_depth_m: 50\n")
    cfg = load_config(path, ["backend.window_keyframes=5", "frontend.fb_max_px=0.5"])
    assert cfg.frontend.grid_cell_px == 40 and cfg.stereo.max_depth_m == 50.0
    assert isinstance(cfg.stereo.max_depth_m, float)
    assert cfg.backend.window_keyframes == 5 and cfg.frontend.fb_max_px == 0.5
    assert config_from_dict(cfg.to_dict()) == cfg  # serialisable round trip
    with pytest.raises(InputError, match="unknown key 'frontend.nope'"):
        config_from_dict({"frontend": {"nope": 1}})
    with pytest.raises(InputError, match="stereo.max_depth_m"):
        config_from_dict({"stereo": {"min_depth_m": 5.0, "max_depth_m": 2.0}})
    with pytest.raises(InputError, match="expected true or false"):
        load_config(None, ["backend.ba_enabled=1"])
    path.write_text("frontend: [1, 2\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_config(path)


def test_stereo_every_frame_is_auto_by_mode_and_explicit_values_hold_in_every_mode():
    from vo.config import stereo_every_frame_for

    auto = VOConfig().backend
    assert auto.stereo_every_frame is None
    assert stereo_every_frame_for("descriptor", auto) and not stereo_every_frame_for("stereo", auto)
    for text, value in (("true", True), ("false", False), ("auto", None)):
        b = load_config(None, [f"backend.stereo_every_frame={text}"]).backend
        assert b.stereo_every_frame is value
        if value is not None:
            assert stereo_every_frame_for("stereo", b) is value
            assert stereo_every_frame_for("descriptor", b) is value
    with pytest.raises(InputError, match="backend.stereo_every_frame: expected true, false or auto"):
        load_config(None, ["backend.stereo_every_frame=1"])


@pytest.mark.parametrize("value", ["-0.1", "1.5", "2"])
def test_track_retry_fraction_outside_0_1_is_an_error_naming_it(value):
    with pytest.raises(InputError, match=r"backend\.track_retry_fraction: must be in \[0, 1\]"):
        load_config(None, [f"backend.track_retry_fraction={value}"])


def test_shipped_config_file_is_the_defaults_and_every_key_is_documented():
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    assert load_config(repo / "configs" / "stereo_kitti.yaml") == VOConfig()
    doc = (repo / "docs" / "vo_config.md").read_text()
    for section, values in VOConfig().to_dict().items():
        keys = values.keys() if isinstance(values, dict) else [section]
        for key in keys:
            assert f"`{key}`" in doc, f"{section}.{key} is not documented in docs/vo_config.md"


def _colour_layout(src, dst, t2=(0.0598, -0.0003, 0.0027)):
    """``src`` (a KITTI root with image_0/1, P0, P1) as KITTI's colour download lays it out: the same
    images in image_2/ and image_3/ only, and a calib.txt with P0..P3, P2 / P3 the pair's matrices
    moved by ``t2`` (the colour camera's offset from camera 0, as KITTI's P2 has it)."""
    from conftest import copy_layout

    from vo.kitti_format import read_calib

    seq, out = copy_layout(src, dst, {"image_0": "image_2", "image_1": "image_3"})
    c = read_calib(seq / "calib.txt")
    K = c.P0[:, :3]
    t3 = np.linalg.solve(K, c.P1[:, 3]) + np.asarray(t2)
    P2, P3 = K @ np.column_stack([np.eye(3), t2]), K @ np.column_stack([np.eye(3), t3])
    (out / "calib.txt").write_text(format_calib(Calib(c.P0, c.P1, P2, P3)))
    return dst, np.asarray(t2)


def test_cameras_2_3_run_on_the_colour_pair_and_give_camera_0s_trajectory(short_street_half, tmp_path,
                                                                          capsys):
    """``vo run --cameras 2,3`` on a root laid out as KITTI's colour download (image_2/, image_3/ and
    P0..P3): the images and the rig are those of the gray pair moved by t2, so the estimate is the
    gray run's, and the trajectory written is camera 0's, T_0_2 T T_2_0, to a micrometre."""
    from vo.eval.io import read_kitti_poses

    root, t2 = _colour_layout(short_street_half, tmp_path / "colour")
    assert main(["run", str(short_street_half), "--mode", "stereo", "--out", str(tmp_path / "gray"),
                 "--quiet"]) == 0
    # the default cameras are not there: the error says where the images are
    assert main(["run", str(root), "--mode", "stereo", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "image_0" in err[0] and "--cameras 2,3 runs on them" in err[0], err
    assert main(["run", str(root), "--mode", "stereo", "--cameras", "2,3", "--out", str(tmp_path / "c"),
                 "--quiet"]) == 0
    gray, colour = (read_kitti_poses(tmp_path / d / "00.txt") for d in ("gray", "c"))
    T_2_0 = np.eye(4)
    T_2_0[:3, 3] = t2
    expected = np.linalg.inv(T_2_0) @ read_kitti_poses(tmp_path / "gray" / "00.txt") @ T_2_0
    assert np.abs(colour - expected).max() < 1e-6
    np.testing.assert_array_equal(colour[0], np.eye(4))
    assert np.abs(colour[:, :3, 3] - gray[:, :3, 3]).max() > 1e-4  # the move is not the identity


@pytest.mark.parametrize("cameras,mode,needle", [
    ("2,2", "stereo", "must differ"), ("4,5", "stereo", "cameras 0..3"), ("2", "stereo", "needs a left and"),
    ("a,b", "descriptor", "cameras 0..3"), ("0,1,2", "stereo", "cameras 0..3"),
    ("2,3", "stereo", "missing key P2 (camera 2), needed by --cameras 2,3"),
])
def test_bad_cameras_exit_2_naming_them(tmp_path, capsys, cameras, mode, needle):
    root = make_sequence(tmp_path / "r", n=2)
    assert main(["run", str(root), "--mode", mode, "--cameras", cameras, "--out", str(tmp_path / "o"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "o").exists()

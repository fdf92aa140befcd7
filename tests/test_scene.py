"""Scene loader: defaults, strict validation (file and key named in every error), --set, round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from synth.scene import dump_resolved, load_scene
from vo.errors import InputError

SCENES = Path(__file__).resolve().parents[1] / "scenes"
KITTI = SCENES / "kitti_urban.yaml"


def _write(tmp_path: Path, doc: dict, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc))
    return path


def _kitti_doc() -> dict:
    return yaml.safe_load(KITTI.read_text())


def test_kitti_urban_values_match_the_issue():
    s = load_scene(KITTI)
    rig = s.rig
    assert (rig.width_px, rig.height_px) == (1241, 376)
    assert (rig.fx_px, rig.fy_px, rig.cx_px, rig.cy_px) == (718.856, 718.856, 607.19, 185.22)
    assert rig.baseline_m == 0.54 and s.rate_hz == 10.0
    assert s.frames >= 500
    # camera looks along body +x, its y axis points down; 1.65 m above the road
    assert np.allclose(rig.T_body_cam0[:3, :3] @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(rig.T_body_cam0[:3, :3] @ [0, 1, 0], [0, 0, -1])
    assert rig.T_body_cam0[2, 3] == pytest.approx(1.65)
    lid = s.lidar
    assert lid.n_beams == 64 and (lid.elevation_max_deg, lid.elevation_min_deg) == (2.0, -24.8)
    assert lid.T_body_lidar[2, 3] == pytest.approx(1.73)
    # Tr = T_cam0_lidar like KITTI's: axes permuted, LIDAR 0.27 m behind and 0.08 m above camera 0
    Tr = np.linalg.inv(rig.T_body_cam0) @ lid.T_body_lidar
    assert np.allclose(Tr[:3, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]])
    assert np.allclose(Tr[:3, 3], [0.0, -0.08, -0.27])


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_scene_loads_and_round_trips(path: Path, tmp_path: Path):
    s = load_scene(path)
    assert s.frames >= 1
    out = tmp_path / "scene.yaml"
    out.write_text(dump_resolved(s))
    again = load_scene(out)
    assert again.resolved == s.resolved
    for name in ("name", "seed", "frames", "rate_hz", "effects", "world", "trajectory"):
        assert getattr(again, name) == getattr(s, name), name
    assert np.array_equal(again.rig.T_body_cam0, s.rig.T_body_cam0)
    assert again.rig.K.tolist() == s.rig.K.tolist()
    assert (again.lidar is None) == (s.lidar is None)
    if s.lidar is not None:
        assert np.array_equal(again.lidar.T_body_lidar, s.lidar.T_body_lidar)


def test_frames_and_seed_arguments_override_the_file():
    s = load_scene(KITTI, frames=7, seed=99)
    assert s.frames == 7 and s.seed == 99
    assert s.resolved["frames"] == 7 and s.resolved["seed"] == 99
    assert s.frame_times_s().tolist() == pytest.approx([i / 10 for i in range(7)])


def test_set_overrides_any_key():
    s = load_scene(KITTI, ["rig.baseline_m=0.3", "trajectory.stops.0.duration_s=4", "effects.noise_std_dn=2"])
    assert s.rig.baseline_m == 0.3
    assert s.trajectory["stops"][0]["duration_s"] == 4.0
    assert s.effects.noise_std_dn == 2.0
    assert s.resolved["rig"]["baseline_m"] == 0.3


def test_set_can_switch_a_section_type(tmp_path: Path):
    doc = {"trajectory": {"type": "handheld", "duration_s": 5.0}, "world": {"type": "indoor"}}
    s = load_scene(_write(tmp_path, doc), ["world.room_size_m=[6, 5, 3]"])
    assert s.world["room_size_m"] == [6.0, 5.0, 3.0]
    with pytest.raises(InputError, match=r"s\.yaml: unknown key 'world\.road_width_m'"):
        load_scene(_write(tmp_path, doc), ["world.road_width_m=8"])


@pytest.mark.parametrize(
    "assignment, key",
    [
        ("rig.baseline_m=0", "rig.baseline_m"),
        ("rig.baseline_m=-0.5", "rig.baseline_m"),
        ("rig.baseline_m=abc", "rig.baseline_m"),
        ("rig.resolution_px=[0, 376]", r"rig.resolution_px\[0\]"),
        ("rig.resolution_px=[1241]", "rig.resolution_px"),
        ("rig.cx_px=5000", "rig.cx_px"),
        ("rig.fx_px=-1", "rig.fx_px"),
        ("rig.zfar_m=0.05", "rig.zfar_m"),
        ("rig.cam0_mount.xyz_m=[1, 2]", "rig.cam0_mount.xyz_m"),
        ("frames=1.5", "frames"),
        ("frames=0", "frames"),
        ("frames=100000", "frames"),
        ("seed=-1", "seed"),
        ("seed=true", "seed"),
        ("rate_hz=0", "rate_hz"),
        ("name=", "name"),
        ("lidar.enabled=yes please", "lidar.enabled"),
        ("lidar.n_beams=0", "lidar.n_beams"),
        ("lidar.elevation_min_deg=5", "lidar.elevation_min_deg"),
        ("lidar.max_range_m=0.5", "lidar.max_range_m"),
        ("effects.motion_blur_subframes=0", "effects.motion_blur_subframes"),
        ("effects.supersample=0", "effects.supersample"),
        ("effects.supersample=4", "effects.supersample"),
        ("effects.supersample=9", "effects.supersample"),
        ("effects.supersample=[3, 3]", "effects.supersample"),
        ("effects.exposure_change_gain=0", "effects.exposure_change_gain"),
        ("effects.noise_std_dn=-1", "effects.noise_std_dn"),
        ("world.type=forest", "world.type"),
        ("world.road_width_m=0", "world.road_width_m"),
        ("world.building_height_m=[20, 10]", "world.building_height_m"),
        ("world.car_probability=2", "world.car_probability"),
        ("trajectory.waypoints_m=[[0, 0]]", "trajectory.waypoints_m"),
        ("trajectory.waypoints_m=[[0, 0], [0.5, 0]]", r"trajectory.waypoints_m\[1\]"),
        ("trajectory.speed_profile.0.speed_mps=0", r"trajectory.speed_profile\[0\].speed_mps"),
        ("trajectory.speed_profile.1.from_m=0", r"trajectory.speed_profile\[1\].from_m"),
        ("trajectory.stops.0.at_m=5000", r"trajectory.stops\[0\].at_m"),
        ("trajectory.stops.0.duration_s=0", r"trajectory.stops\[0\].duration_s"),
        ("trajectory.accel_mps2=0", "trajectory.accel_mps2"),
        ("trajectory.type=boat", "trajectory.type"),
        # a stop that begins before the previous speed change has ended
        ("trajectory.stops.0.at_m=75", r"trajectory.stops\[0\].at_m"),
    ],
)
def test_bad_values_name_the_file_and_key(assignment: str, key: str):
    with pytest.raises(InputError, match=rf"kitti_urban\.yaml: {key}:"):
        load_scene(KITTI, [assignment])


def test_supersample_is_recorded_and_bounded_by_what_opengl_renders():
    assert load_scene(KITTI).effects.supersample == 1
    scene = load_scene(KITTI, ["effects.supersample=3"])
    assert scene.effects.supersample == 3 and scene.resolved["effects"]["supersample"] == 3
    with pytest.raises(InputError, match=r"kitti_urban\.yaml: effects\.supersample: 5 x rig\.resolution_px "
                       r"\[4000, 300\] renders 20000 px, above the 16384 px"):
        load_scene(KITTI, ["rig.resolution_px=[4000, 300]", "rig.cx_px=2000", "effects.supersample=5"])


@pytest.mark.parametrize(
    "mutate, key",
    [
        (lambda d: d.update(colour="red"), "colour"),
        (lambda d: d["rig"].update(focal=1.0), "rig.focal"),
        (lambda d: d["rig"]["cam0_mount"].update(quat=[0, 0, 0, 1]), "rig.cam0_mount.quat"),
        (lambda d: d["trajectory"]["stops"][0].update(wait_s=1), r"trajectory.stops\[0\].wait_s"),
        (lambda d: d["trajectory"]["speed_profile"][1].update(v=1), r"trajectory.speed_profile\[1\].v"),
        (lambda d: d["world"].update(trees=3), "world.trees"),
        (lambda d: d.update(rig=[1, 2]), "rig"),
        (lambda d: d["rig"].update(baseline_m="0.54"), "rig.baseline_m"),
        (lambda d: d["lidar"].update(n_beams=64.5), "lidar.n_beams"),
        (lambda d: d["rig"].update(baseline_m=0.0), "rig.baseline_m"),
    ],
)
def test_unknown_keys_and_wrong_types_in_the_file(tmp_path: Path, mutate, key: str):
    doc = _kitti_doc()
    mutate(doc)
    with pytest.raises(InputError, match=rf"s\.yaml: {key}:"):
        load_scene(_write(tmp_path, doc))


def test_unknown_set_key_is_an_error():
    with pytest.raises(InputError, match=r"kitti_urban\.yaml: unknown key 'rig\.nope'"):
        load_scene(KITTI, ["rig.nope=1"])


def test_missing_files(tmp_path: Path):
    with pytest.raises(InputError, match="file not found"):
        load_scene(tmp_path / "absent.yaml")
    path = _write(tmp_path, {"base": "absent_base.yaml", "seed": 3})
    with pytest.raises(InputError, match=r"s\.yaml: base: file not found"):
        load_scene(path)


def test_bad_yaml_and_circular_base(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rig: [unclosed\n")
    with pytest.raises(InputError, match=r"bad\.yaml: not valid YAML"):
        load_scene(bad)
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(InputError, match="circular"):
        load_scene(tmp_path / "a.yaml")


def test_base_scene_is_merged_key_by_key(tmp_path: Path):
    path = _write(tmp_path, {"base": str(KITTI), "name": "derived", "rig": {"baseline_m": 0.3}, "frames": 20})
    s = load_scene(path)
    base = load_scene(KITTI)
    assert s.name == "derived" and s.frames == 20 and s.rig.baseline_m == 0.3
    assert s.rig.fx_px == base.rig.fx_px and s.trajectory == base.trajectory
    assert "base" not in s.resolved


@pytest.mark.parametrize("section", ["rig", "world", "trajectory", "effects"])
def test_a_null_section_is_an_error_not_the_defaults(tmp_path: Path, section: str):
    """``rig: null`` on top of a base would drop the base's rig for the defaults without a word."""
    path = _write(tmp_path, {"base": str(KITTI), section: None})
    with pytest.raises(InputError, match=f"{section}: expected a mapping, got null"):
        load_scene(path)


def test_frames_auto_covers_the_whole_trajectory():
    from synth.trajectory import build_trajectory

    s = load_scene(KITTI)
    traj = build_trajectory(s)
    assert (s.frames - 1) / s.rate_hz <= traj.duration_s < s.frames / s.rate_hz


def test_lidar_disabled_gives_none():
    assert load_scene(KITTI, ["lidar.enabled=false"]).lidar is None


def test_texture_files_replace_procedural_textures(tmp_path: Path):
    import cv2

    from synth.world import build_world

    checker = ((np.indices((64, 64)).sum(axis=0) // 8) % 2 * 200 + 30).astype(np.uint8)
    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "floor.png"), checker)
    doc = {
        "base": str(SCENES / "indoor_handheld.yaml"),
        "frames": 5,
        "world": {"texture_files": {"floor": "img/floor.png"}},
    }  # relative to this scene file
    s = load_scene(_write(tmp_path, doc))
    assert s.world["texture_files"]["floor"] == str((tmp_path / "img" / "floor.png").resolve())
    world = build_world(s)
    floor = dict(zip(world.mesh_names, world.render_meshes, strict=True))["floor"]
    assert np.array_equal(np.asarray(floor.visual.material.image)[:, :, 0], checker)
    # the resolved scene.yaml holds the absolute path, so it loads from anywhere
    out = tmp_path / "elsewhere" / "scene.yaml"
    out.parent.mkdir()
    out.write_text(dump_resolved(s))
    assert load_scene(out).world == s.world


@pytest.mark.parametrize(
    "files, message",
    [
        ({"floor": "absent.png"}, r"world\.texture_files\.floor: file not found"),
        ({"carpet": "absent.png"}, r"world\.texture_files\.carpet: unknown material"),
        ({"floor": "not_an_image.png"}, r"world\.texture_files\.floor: not a readable image"),
        ({"floor": 3}, r"world\.texture_files\.floor: expected an image file name"),
    ],
)
def test_bad_texture_files(tmp_path: Path, files, message):
    (tmp_path / "not_an_image.png").write_text("hello")
    doc = {"base": str(SCENES / "indoor_handheld.yaml"), "world": {"texture_files": files}}
    with pytest.raises(InputError, match=rf"s\.yaml: {message}"):
        load_scene(_write(tmp_path, doc))


def test_facade_styles_choose_the_facade_meshes(tmp_path: Path):
    from synth.world import build_world

    with pytest.raises(InputError, match=r"kitti_urban\.yaml: world\.facade_styles: expected"):
        load_scene(KITTI, ["world.facade_styles=[brick, glass]"])
    with pytest.raises(InputError, match=r"world\.facade_styles: expected"):
        load_scene(KITTI, ["world.facade_styles=[]"])
    doc = {"world": {"facade_styles": ["stucco"]}, "trajectory": {"waypoints_m": [[0, 0], [120, 0]]}}
    world = build_world(load_scene(_write(tmp_path, doc)))
    assert [n for n in world.mesh_names if n.startswith("facade")] == ["facade_stucco"]


def test_mount_angles_follow_the_documented_convention():
    from synth.scene import camera_mount_transform, mount_transform

    fwd = np.array([1.0, 0.0, 0.0])
    # positive pitch tips the forward axis down, positive yaw turns it left, roll turns y up
    assert (mount_transform([0, 0, 0], [0, 10, 0])[:3, :3] @ fwd)[2] < 0
    assert (mount_transform([0, 0, 0], [0, 0, 10])[:3, :3] @ fwd)[1] > 0
    assert (mount_transform([0, 0, 0], [10, 0, 0])[:3, :3] @ [0, 1, 0])[2] > 0
    T = camera_mount_transform([0.1, 0.2, 0.3], [0, 0, 90])  # a camera looking left
    assert np.allclose(T[:3, :3] @ [0, 0, 1], [0, 1, 0]) and np.allclose(T[:3, 3], [0.1, 0.2, 0.3])
    assert np.allclose(T[:3, :3] @ [1, 0, 0], [1, 0, 0])  # its x (right in the image) is body forward
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)


def test_reflectance_comes_from_the_scene(tmp_path: Path):
    from synth.world import build_world

    with pytest.raises(InputError, match=r"kitti_urban\.yaml: world\.reflectance\.road: must be <= 1"):
        load_scene(KITTI, ["world.reflectance.road=1.5"])
    with pytest.raises(InputError, match=r"kitti_urban\.yaml: unknown key 'world\.reflectance\.carpet'"):
        load_scene(KITTI, ["world.reflectance.carpet=0.5"])
    s = load_scene(SCENES / "indoor_handheld.yaml", ["world.reflectance.floor=0.9"], frames=3)
    world = build_world(s)
    first = np.cumsum([0] + [len(m.faces) for m in world.render_meshes])
    for k, name in enumerate(world.mesh_names):
        expected = 0.9 if name == "floor" else s.world["reflectance"][name]
        assert np.all(world.face_reflectance[first[k] : first[k + 1]] == np.float32(expected))


def test_duplicate_keys_are_errors(tmp_path: Path):
    path = tmp_path / "dup.yaml"
    path.write_text("rig:\n  baseline_m: 0.5\n  baseline_m: 0.6\n")
    with pytest.raises(InputError, match=r"dup\.yaml: not valid YAML: .*duplicate key 'baseline_m'.*line 3"):
        load_scene(path)

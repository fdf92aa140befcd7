"""Geometric scene validation: shipped scenes pass; a camera inside geometry, a path through a wall,
a camera against a surface and a wall between the stereo cameras are InputErrors naming file and key."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from synth.scene import load_scene
from synth.scene_check import validate_scene_geometry
from synth.trajectory import build_trajectory
from synth.world import World, build_world
from vo.errors import InputError

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def _world(*meshes: trimesh.Trimesh) -> World:
    mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    return World(
        render_meshes=[mesh], collision_mesh=mesh, face_reflectance=np.full(len(mesh.faces), 0.5, np.float32)
    )


def _slab(center, extents) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def _handheld(tmp_path: Path, center_m, **traj) -> object:
    doc = {
        "rig": {
            "resolution_px": [64, 48],
            "fx_px": 40.0,
            "fy_px": 40.0,
            "cx_px": 32.0,
            "cy_px": 24.0,
            "baseline_m": 0.11,
            "znear_m": 0.05,
            "zfar_m": 40.0,
            "cam0_mount": {"xyz_m": [0.0, 0.055, 0.0], "rpy_deg": [0, 0, 0]},
        },
        "rate_hz": 10.0,
        "world": {"type": "indoor"},
        "trajectory": {
            "type": "handheld",
            "duration_s": 2.0,
            "center_m": list(center_m),
            "position_amplitude_m": [0.0, 0.0, 0.0],
            "rotation_amplitude_deg": [0.0, 0.0, 0.0],
            **traj,
        },
    }
    path = tmp_path / "handheld.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_scene(path)


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenes_are_valid(path: Path):
    scene = load_scene(path)
    world, traj = build_world(scene), build_trajectory(scene)
    t0 = time.perf_counter()
    validate_scene_geometry(scene, world, traj)
    assert time.perf_counter() - t0 < 1.0


def test_path_through_the_buildings_is_rejected():
    scene = load_scene(SCENES / "kitti_urban.yaml")
    world = build_world(scene)
    # the same street, but the vehicle drives 14 m to the left: through the left-hand buildings
    wps = np.array(scene.trajectory["waypoints_m"]) + [0.0, 14.0]
    moved = load_scene(SCENES / "kitti_urban.yaml", [f"trajectory.waypoints_m={wps.tolist()}"])
    with pytest.raises(
        InputError,
        match=r"kitti_urban\.yaml: trajectory\.waypoints_m\[\d\]: .*"
        r"(inside geometry|passes through geometry) at t=",
    ):
        validate_scene_geometry(moved, world, build_trajectory(moved))


def test_thin_wall_across_the_road_is_rejected(tmp_path: Path):
    doc = {
        "frames": "auto",
        "trajectory": {
            "waypoints_m": [[0, 0], [45, 0], [100, 0]],
            "speed_profile": [{"from_m": 0, "speed_mps": 12.0}],
        },
    }
    path = tmp_path / "wall.yaml"
    path.write_text(yaml.safe_dump(doc))
    scene = load_scene(path)
    # 5 cm thick, between two samples (camera 0 at x = 50.07 and 50.67 m): the steps jump right over it
    wall = _slab([50.35, 0.0, 2.0], [0.05, 30.0, 4.0])
    with pytest.raises(
        InputError,
        match=r"wall\.yaml: trajectory\.waypoints_m\[1\]: path passes through "
        r"geometry \(.*\) at t=4\.1",
    ):
        validate_scene_geometry(scene, _world(wall), build_trajectory(scene))
    # a low obstacle under the cameras (a parked car in the lane) is caught by the body points
    car = _slab([50.0, 0.0, 0.75], [4.2, 1.8, 1.5])
    with pytest.raises(InputError, match=r"passes through geometry \(vehicle body"):
        validate_scene_geometry(scene, _world(car), build_trajectory(scene))
    # without the obstacle, the same scene is fine (open ground only)
    ground = _slab([50.0, 0.0, -0.5], [400.0, 400.0, 1.0])
    validate_scene_geometry(scene, _world(ground), build_trajectory(scene))


def test_camera_inside_geometry_is_rejected(tmp_path: Path):
    scene = _handheld(tmp_path, [0.0, 0.0, 1.5])
    box = _slab([0.0, 0.0, 1.5], [2.0, 2.0, 2.0])
    with pytest.raises(
        InputError, match=r"handheld\.yaml: trajectory\.center_m: camera 0 is inside geometry at t="
    ):
        validate_scene_geometry(scene, _world(box), build_trajectory(scene))


def test_camera_outside_the_room_is_inside_its_walls(tmp_path: Path):
    room_scene = load_scene(SCENES / "indoor_handheld.yaml")
    world = build_world(room_scene)
    outside = load_scene(SCENES / "indoor_handheld.yaml", ["trajectory.center_m=[12.0, 0.0, 1.5]"])
    with pytest.raises(
        InputError, match=r"indoor_handheld\.yaml: trajectory\.center_m: camera 0 is inside geometry"
    ):
        validate_scene_geometry(outside, world, build_trajectory(outside))


def test_camera_against_a_surface_is_rejected(tmp_path: Path):
    scene = _handheld(tmp_path, [0.0, 0.0, 1.5])
    cam_x = 0.0
    wall = _slab([cam_x + 0.03 + 0.5, 0.0, 1.5], [1.0, 4.0, 4.0])  # front face 3 cm ahead, znear 5 cm
    with pytest.raises(InputError, match=r"camera 0 is closer than rig\.znear_m \(0\.05 m\) to a surface"):
        validate_scene_geometry(scene, _world(wall), build_trajectory(scene))
    far = _slab([cam_x + 0.5 + 0.5, 0.0, 1.5], [1.0, 4.0, 4.0])
    validate_scene_geometry(scene, _world(far), build_trajectory(scene))


def test_wall_between_the_stereo_cameras_is_rejected(tmp_path: Path):
    scene = _handheld(tmp_path, [0.0, 0.0, 1.5])
    # camera 0 at y = +0.055, camera 1 at y = -0.055: a 2 mm sheet at y = 0 between them
    sheet = _slab([0.0, 0.0, 1.5], [2.0, 0.002, 2.0])
    with pytest.raises(InputError, match=r"the stereo baseline crosses a surface"):
        validate_scene_geometry(scene, _world(sheet), build_trajectory(scene))

"""World builders: determinism per seed, few merged meshes, surfaces facing the free space, textures
with trackable corners at the scene's pixel footprint, build time."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from synth import textures as tex
from synth.scene import load_scene
from synth.trajectory import build_trajectory
from synth.world import build_world

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.fixture(scope="module")
def urban():
    scene = load_scene(SCENES / "kitti_urban.yaml")
    t0 = time.perf_counter()
    world = build_world(scene)
    return scene, world, time.perf_counter() - t0


@pytest.fixture(scope="module")
def indoor():
    scene = load_scene(SCENES / "indoor_handheld.yaml")
    return scene, build_world(scene)


def _arrays(world):
    out = [world.collision_mesh.vertices, world.collision_mesh.faces, world.face_reflectance]
    for m in world.render_meshes:
        out += [m.vertices, m.faces, m.visual.uv, np.asarray(m.visual.material.image)]
    return out


def test_urban_is_few_meshes_with_matching_collision_mesh(urban):
    scene, world, seconds = urban
    assert 1 <= len(world.render_meshes) <= 8
    assert set(world.mesh_names) >= {"road", "sidewalk", "facade_brick", "facade_panel", "cars", "props"}
    n_faces = sum(len(m.faces) for m in world.render_meshes)
    assert len(world.collision_mesh.faces) == n_faces == len(world.face_reflectance)
    stacked = np.concatenate([m.triangles for m in world.render_meshes])
    assert np.array_equal(stacked, world.collision_mesh.triangles)
    assert world.face_reflectance.dtype == np.float32
    assert 0.0 <= world.face_reflectance.min() and world.face_reflectance.max() <= 1.0
    assert len(np.unique(world.face_reflectance)) >= 5  # per material
    assert seconds < 6.0, f"building kitti_urban's world took {seconds:.1f} s"


def test_urban_has_buildings_cars_and_poles_along_the_path(urban):
    scene, world, _ = urban
    traj = build_trajectory(scene)
    by_name = dict(zip(world.mesh_names, world.render_meshes, strict=True))
    facades = [n for n in world.mesh_names if n.startswith("facade_")]
    assert len(facades) == 3
    facade_faces = sum(len(by_name[n].faces) for n in facades)
    assert facade_faces // 12 >= 40  # a closed box: 4 walls, top and bottom of 2 triangles each
    assert len(by_name["cars"].faces) // 12 >= 30
    # buildings are tall and line both sides of the path: sample the path, look left and right
    first = np.cumsum([0] + [len(m.faces) for m in world.render_meshes])
    mesh_of_face = np.searchsorted(first, np.arange(len(world.collision_mesh.faces)), side="right") - 1
    is_facade = np.isin(np.array(world.mesh_names)[mesh_of_face], facades)
    s = np.linspace(20, traj.length_m - 20, 60)
    p, d = traj.path.points_and_tangents(s)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    origins = np.column_stack([p, np.full(len(p), 3.0)])
    for side in (1.0, -1.0):
        dirs = np.column_stack([side * n, np.zeros(len(n))])
        locs, idx, tri = world.collision_mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
        dist = np.linalg.norm(locs - origins[idx], axis=1)
        on_facade = is_facade[tri]
        first_facade = {}
        for i, dd in zip(idx[on_facade], dist[on_facade], strict=True):
            first_facade[i] = min(dd, first_facade.get(i, np.inf))
        near = np.array(list(first_facade.values()))
        assert len(near) >= 0.7 * len(s)  # gaps between buildings are side streets
        assert near.min() >= 0.5 * scene.world["road_width_m"] + scene.world["sidewalk_width_m"] - 1e-6
        assert np.median(near) < 15.0
        # anything closer than the facades (trees, poles, signs) stays off the road
        assert dist.min() > 0.5 * scene.world["road_width_m"] - 1.0


def test_surfaces_face_the_free_space(urban, indoor):
    scene, world, _ = urban
    traj = build_trajectory(scene)
    s = np.linspace(-60, traj.length_m + 60, 3000)
    path_xy, _ = traj.path.points_and_tangents(s)
    mesh = world.collision_mesh
    normals, centers = mesh.face_normals, mesh.triangles_center
    vertical = np.abs(normals[:, 2]) < 1e-6
    tall = centers[:, 2] > 2.0  # facades and poles above cars
    sel = np.flatnonzero(vertical & tall)
    nearest = path_xy[
        np.argmin(np.linalg.norm(centers[sel, None, :2] - path_xy[None, ::10], axis=2), axis=1) * 10
    ]
    toward = nearest - centers[sel, :2]
    facing = np.einsum("ij,ij->i", normals[sel, :2], toward) > 0
    assert facing.mean() > 0.4  # front walls face the street, back walls away from it
    up = normals[:, 2] > 0.999
    down = normals[:, 2] < -0.999
    assert np.all(centers[down, 2] < centers[up, 2].max())  # box bottoms, no overhanging ceilings
    ground_level = np.abs(centers[:, 2]) < 0.2  # road, sidewalks, ground: face up unless a box bottom
    assert up[ground_level].sum() > 5 * down[ground_level].sum()
    # indoor: walls face the room centre, the ceiling faces down, the floor up
    _, iworld = indoor
    m = iworld.collision_mesh
    walls = dict(zip(iworld.mesh_names, iworld.render_meshes, strict=True))["walls"]
    to_center = -walls.triangles_center[:, :2]
    assert np.all(np.einsum("ij,ij->i", walls.face_normals[:, :2], to_center) > 0)
    top = m.triangles_center[:, 2] > 2.99
    assert np.all(m.face_normals[top, 2] < -0.999)


def test_world_is_deterministic_per_seed(indoor):
    scene, world = indoor
    again = build_world(load_scene(SCENES / "indoor_handheld.yaml"))
    for a, b in zip(_arrays(world), _arrays(again), strict=True):
        assert np.array_equal(a, b)
    other = build_world(load_scene(SCENES / "indoor_handheld.yaml", seed=scene.seed + 1))
    assert not all(
        a.shape == b.shape and np.array_equal(a, b)
        for a, b in zip(_arrays(world), _arrays(other), strict=False)
    )
    assert not np.array_equal(
        np.asarray(world.render_meshes[0].visual.material.image),
        np.asarray(other.render_meshes[0].visual.material.image),
    )


def test_indoor_furniture_keeps_clear_of_the_camera_path(indoor):
    scene, world = indoor
    traj = build_trajectory(scene)
    xy = traj.positions_at(np.linspace(0, traj.duration_s, 400))[:, :2]
    by_name = dict(zip(world.mesh_names, world.render_meshes, strict=True))
    pts = np.concatenate([by_name["furniture"].vertices, by_name["boxes"].vertices])[:, :2]
    d = np.linalg.norm(pts[:, None, :] - xy[None, ::4], axis=2).min()
    assert d >= scene.world["furniture_clearance_m"] - 0.05
    assert len(by_name["furniture"].faces) > 100 and len(by_name["boxes"].faces) > 50


def _fast_corners(img01: np.ndarray, texel_m: float, footprint_m: float) -> int:
    """FAST corners in a texture seen at ``footprint_m`` per pixel (area-averaged, like a mip level)."""
    import cv2

    scale = texel_m / footprint_m
    u8 = np.round(np.clip(img01, 0, 1) * 255).astype(np.uint8)
    small = cv2.resize(u8, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    fast = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True)
    return len(fast.detect(small)), small.size


@pytest.mark.parametrize(
    "name, make, footprint_m",
    [
        # facade seen from ~12 m at fx = 718 px: 1.7 cm per pixel
        ("facade brick", lambda r: tex.facade(r, "brick"), 0.017),
        ("facade panel", lambda r: tex.facade(r, "panel"), 0.017),
        # road seen from ~8 m ahead, foreshortened: about 3 cm per pixel
        ("road", lambda r: tex.road(r, 10.0), 0.03),
        ("sidewalk", lambda r: tex.sidewalk(r), 0.02),
        # indoor surfaces from ~3 m at fx = 458 px: 6.5 mm per pixel
        ("walls", lambda r: tex.room_walls(r, 32.0, 3.0, 14), 0.0065),
        ("floor", lambda r: tex.wood_floor(r), 0.01),
        ("ceiling", lambda r: tex.ceiling(r), 0.01),
        ("cardboard", lambda r: tex.cardboard(r), 0.006),
    ],
)
def test_textures_have_trackable_corners(name, make, footprint_m):
    img, (tile_u_m, _) = make(np.random.default_rng(5))
    assert img.dtype == np.float32 and 0.0 <= img.min() and img.max() <= 1.0
    assert img.std() > 0.05, f"{name} is nearly flat"
    n, area = _fast_corners(img, tile_u_m / img.shape[1], footprint_m)
    per_kpx = 1000.0 * n / area
    assert per_kpx > 0.5, f"{name}: only {n} FAST corners in {area} px"


def test_textures_tile_seamlessly():
    noise = tex.fractal_noise(np.random.default_rng(1), 128, 256, 4, 5)
    # the jump across the wrap-around edge is like any jump between neighbouring texels
    inner = np.abs(np.diff(noise, axis=1)).max()
    assert np.abs(noise[:, 0] - noise[:, -1]).max() <= 1.5 * inner
    assert np.abs(noise[0] - noise[-1]).max() <= 1.5 * np.abs(np.diff(noise, axis=0)).max()


def test_low_contrast_textures_are_low_contrast():
    rng = lambda: np.random.default_rng(2)  # noqa: E731
    full, _ = tex.facade(rng(), "panel", 1.0)
    low, _ = tex.facade(rng(), "panel", 0.15)
    assert low.std() == pytest.approx(0.15 * full.std(), rel=0.1)


def _world_digest(path: str, seed: int) -> str:
    import hashlib

    world = build_world(load_scene(path, seed=seed))
    h = hashlib.sha256()
    for a in _arrays(world):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_world_is_identical_in_another_process(indoor):
    import subprocess
    import sys

    path = str(SCENES / "indoor_handheld.yaml")
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); from test_world import _world_digest; "
        "print(_world_digest(sys.argv[2], 11))"
    )
    here = str(Path(__file__).resolve().parent)
    out = subprocess.run([sys.executable, "-c", code, here, path], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == _world_digest(path, 11)


@pytest.mark.parametrize(
    "sets, message",
    [
        (["trajectory.corner_radius_m=3"], r"trajectory\.corner_radius_m: the tightest turn has a radius of"),
        (
            ["trajectory.waypoints_m=[[0, 0], [150, 0], [150, 80], [60, 80], [60, -60]]"],
            r"trajectory\.waypoints_m: the path passes within .* of itself",
        ),
    ],
)
def test_impossible_streets_are_input_errors(sets, message):
    from vo.errors import InputError

    one_speed = ["trajectory.stops=[]", "trajectory.speed_profile=[{from_m: 0, speed_mps: 8}]"]
    scene = load_scene(SCENES / "kitti_urban.yaml", [*sets, *one_speed], frames=10)
    with pytest.raises(InputError, match=rf"kitti_urban\.yaml: {message}"):
        build_world(scene)


def test_urban_world_needs_a_vehicle(tmp_path):
    from vo.errors import InputError

    path = tmp_path / "walk.yaml"
    path.write_text("world: {type: urban}\ntrajectory: {type: handheld, duration_s: 3}\n")
    with pytest.raises(
        InputError, match=r"walk\.yaml: world\.type: 'urban' needs trajectory\.type 'vehicle'"
    ):
        build_world(load_scene(path))


def test_texture_cache_follows_the_world_parameters(indoor):
    scene, world = indoor

    def walls(w):
        return np.asarray(
            dict(zip(w.mesh_names, w.render_meshes, strict=True))["walls"].visual.material.image
        )

    again = build_world(load_scene(SCENES / "indoor_handheld.yaml"))
    assert np.array_equal(walls(world), walls(again))
    fewer = build_world(load_scene(SCENES / "indoor_handheld.yaml", ["world.n_posters=3"]))
    assert not np.array_equal(walls(world), walls(fewer))
    flat = build_world(load_scene(SCENES / "indoor_handheld.yaml", ["world.texture_contrast=0.5"]))
    assert walls(flat).std() < 0.7 * walls(world).std()

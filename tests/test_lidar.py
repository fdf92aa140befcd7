"""LIDAR ray casting: beam pattern, ranges on known geometry, seeded noise, reflectance, and scans
that land on the rendered depth through calib.txt's Tr."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import trimesh

from synth.lidar import LidarScanner, beam_directions, scan_bytes
from synth.rig import build_calib, camera_poses, lidar_pose
from synth.scene import LidarSpec
from synth.testing import AcceleratingTrajectory, box_world, tiny_scene
from vo.geometry import inv_T, make_T, so3_exp, transform_points
from vo.kitti_format import read_velodyne


def test_beam_pattern():
    spec = LidarSpec(T_body_lidar=np.eye(4), n_beams=64, azimuth_steps=100)
    d = beam_directions(spec)
    assert d.shape == (6400, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    elev = np.rad2deg(np.arcsin(d[:, 2])).reshape(64, 100)
    np.testing.assert_allclose(elev[:, 0], np.linspace(2.0, -24.8, 64), atol=1e-9)
    np.testing.assert_allclose(d[0], [np.cos(np.deg2rad(2.0)), 0.0, np.sin(np.deg2rad(2.0))], atol=1e-12)
    assert d[25, 1] > 0.99 * np.cos(np.deg2rad(2.0))  # a quarter turn counter-clockwise: +y (left)


def _wall_world():
    """A large wall at world x = 10 facing -x, reflectance 0.3, and a floor at z = 0, reflectance 0.7."""
    wall = trimesh.creation.box(extents=[0.2, 200, 200], transform=make_T(np.eye(3), [10.1, 0, 0]))
    floor = trimesh.creation.box(extents=[9, 200, 0.2], transform=make_T(np.eye(3), [4.5, 0, -2.1]))
    mesh = trimesh.util.concatenate([wall, floor])
    refl = np.concatenate([np.full(len(wall.faces), 0.3), np.full(len(floor.faces), 0.7)]).astype(np.float32)
    return mesh, refl


def test_ranges_on_known_planes_and_reflectance():
    mesh, refl = _wall_world()
    spec = LidarSpec(T_body_lidar=np.eye(4), n_beams=8, elevation_max_deg=2, elevation_min_deg=-20,
                     azimuth_steps=72, min_range_m=0.5, max_range_m=50)
    T_world_lidar = make_T(so3_exp([0, 0, 0.2]), [0.0, 0.0, 0.0])
    pts = LidarScanner(mesh, refl, spec).scan(T_world_lidar, np.random.default_rng(0))
    assert pts.dtype == np.float32 and pts.shape[1] == 4 and len(pts) > 20
    world = transform_points(T_world_lidar, pts[:, :3].astype(float))
    on_wall = np.abs(world[:, 0] - 10.0) < 1e-3
    on_floor = np.abs(world[:, 2] + 2.0) < 1e-3
    assert np.all(on_wall | on_floor), "every point lies on one of the two planes (mm)"
    assert on_wall.any() and on_floor.any()
    np.testing.assert_array_equal(pts[on_wall, 3], np.float32(0.3))
    np.testing.assert_array_equal(pts[on_floor, 3], np.float32(0.7))
    # nothing behind the LIDAR (no geometry there) and no range beyond the limit
    assert np.linalg.norm(pts[:, :3], axis=1).max() <= 50 + 1e-4


def test_range_limits_and_seeded_noise():
    mesh, refl = _wall_world()
    spec = LidarSpec(T_body_lidar=np.eye(4), n_beams=4, elevation_max_deg=1, elevation_min_deg=-1,
                     azimuth_steps=360, min_range_m=0.5, max_range_m=12.0, range_noise_std_m=0.05)
    scanner = LidarScanner(mesh, refl, spec)
    a = scanner.scan(np.eye(4), np.random.default_rng([1, 2, 3]))
    b = scanner.scan(np.eye(4), np.random.default_rng([1, 2, 3]))
    c = scanner.scan(np.eye(4), np.random.default_rng([1, 2, 4]))
    assert scan_bytes(a) == scan_bytes(b) and scan_bytes(a) != scan_bytes(c)
    r = np.linalg.norm(a[:, :3], axis=1)
    assert r.max() <= 12.0 and r.min() >= 0.5
    # noise along the ray: compare with the noise-free cast of the same rays
    clean = LidarScanner(mesh, refl, replace(spec, range_noise_std_m=0.0)).scan(np.eye(4), None)
    dirs = clean[:, :3] / np.linalg.norm(clean[:, :3], axis=1, keepdims=True)
    key = {tuple(np.round(d, 5)): np.linalg.norm(p) for d, p in zip(dirs, clean[:, :3], strict=True)}
    noisy_dirs = a[:, :3] / r[:, None]
    diffs = np.array([r_i - key[tuple(np.round(d, 5))] for d, r_i in zip(noisy_dirs, r, strict=True)
                      if tuple(np.round(d, 5)) in key])
    assert len(diffs) > 200
    assert abs(diffs.std() - 0.05) < 0.01 and abs(diffs.mean()) < 0.01
    # a far wall beyond max range gives no point
    far = LidarScanner(mesh, refl, replace(spec, max_range_m=5.0)).scan(np.eye(4), np.random.default_rng(0))
    assert len(far) == 0


def test_scan_lands_on_rendered_depth_through_Tr(tmp_path):
    """LIDAR points (noise-free) moved into camera 0 with calib's Tr and projected with P0 land on the
    rendered depth to millimetres, away from depth edges."""
    from scipy.ndimage import map_coordinates, maximum_filter, minimum_filter

    from synth.render import Renderer

    scene = tiny_scene(width_px=320, height_px=96, azimuth_steps=1200, n_beams=32)
    world = box_world(3)
    traj = AcceleratingTrajectory()
    T_world_body = traj.pose_at(0.7)
    T_world_cam0, _ = camera_poses(scene.rig, T_world_body)
    with Renderer(world.render_meshes, scene.rig) as r:
        _, depth = r.render(T_world_cam0)
    scanner = LidarScanner(world.collision_mesh, world.face_reflectance, scene.lidar)
    pts = scanner.scan(lidar_pose(scene.lidar, T_world_body), np.random.default_rng(0))
    path = tmp_path / "000000.bin"
    path.write_bytes(scan_bytes(pts))
    pts = read_velodyne(path)  # through the KITTI .bin layout
    Tr = build_calib(scene.rig, scene.lidar).T_c0_lidar
    np.testing.assert_allclose(Tr, inv_T(scene.rig.T_body_cam0) @ scene.lidar.T_body_lidar)
    X = transform_points(Tr, pts[:, :3].astype(float))
    X = X[X[:, 2] > 0.5]
    K = scene.rig.K
    u = K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2]
    v = K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]
    inside = (u > 1) & (u < scene.rig.width_px - 2) & (v > 1) & (v < scene.rig.height_px - 2)
    u, v, z = u[inside], v[inside], X[inside, 2]
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    lo, hi = minimum_filter(depth, 5), maximum_filter(depth, 5)
    flat = (lo[vi, ui] > 0) & (hi[vi, ui] - lo[vi, ui] < 0.02 * hi[vi, ui])
    assert flat.sum() > 300
    d = map_coordinates(depth.astype(np.float64), [v[flat], u[flat]], order=1)
    err = np.abs(d - z[flat])
    assert np.median(err) < 5e-4 and np.percentile(err, 95) < 3e-3, (
        f"LIDAR vs depth: median {np.median(err) * 1e3:.2f} mm, 95% {np.percentile(err, 95) * 1e3:.2f} mm"
    )


def test_embree_ranges_exact_to_a_fraction_of_a_millimetre_far_from_the_origin():
    """Embree is float32: ranges to a tilted wall 80-350 m away, with the world 900 m from the origin,
    agree with the exact float64 ray-plane intersection to 1e-6 relative (0.3 mm at 300 m)."""
    offset = np.array([900.0, -400.0, 3.0])
    n = np.array([-1.0, 0.3, 0.1])
    n /= np.linalg.norm(n)
    p0 = offset + np.array([90.0, 0.0, 0.0])
    a = np.cross(n, [0, 0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    quad = np.array([p0 + 300 * (sa * a + sb * b) for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    mesh = trimesh.Trimesh(quad, [[0, 1, 2], [0, 2, 3]], process=False)
    spec = LidarSpec(T_body_lidar=np.eye(4), n_beams=16, elevation_max_deg=10, elevation_min_deg=-10,
                     azimuth_steps=720, min_range_m=0.5, max_range_m=200)
    T = make_T(so3_exp([0.01, -0.02, 0.1]), offset)
    idx_ray, ranges, _ = LidarScanner(mesh, np.zeros(2, np.float32), spec).cast(T)
    dirs = beam_directions(spec)[idx_ray] @ T[:3, :3].T
    exact = (n @ p0 - n @ T[:3, 3]) / (dirs @ n)
    assert len(idx_ray) > 300 and exact.min() > 60 and exact.max() > 200
    assert np.abs(ranges / exact - 1).max() < 1e-6 and np.abs(ranges - exact).max() < 3e-4

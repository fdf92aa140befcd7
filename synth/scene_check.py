"""Geometric validation of a scene: no sensor inside geometry, no path through a wall.

``validate_scene_geometry(scene, world, trajectory)`` samples the trajectory at twice the frame
rate over the rendered time span (widened by the motion-blur shutter) and ray casts against the
world's collision mesh (Embree through trimesh):

- inside geometry: from each camera and LIDAR origin, rays in 18 directions; every surface of the
  world faces the free space (``synth.world``: closed boxes face out, room walls face in, the ground
  faces up), so a point that sees the back of any surface first is inside a solid (or under the
  ground, or outside the room); six rays tilted by about 1 degree must agree, so that a ray grazing
  a box corner (which can slip between two faces) is not mistaken for one from inside. A camera
  closer than ``rig.znear_m`` to a surface is also rejected;
- through a wall: the segment each camera, the LIDAR (and, for a vehicle, two points of its body
  at 0.4 m and 1.0 m above the road) travels between consecutive samples, and the stereo baseline
  at every sample, must not cross a surface.

Failures raise ``InputError`` "FILE: trajectory.<key>: what, at t=... s", naming the waypoint
nearest to the failure for a vehicle path.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from vo.errors import InputError

log = logging.getLogger(__name__)

_DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    + [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    + [[sx, sy, 0] for sx in (-1, 1) for sy in (-1, 1)],
    dtype=float,
)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


def _first_hits(mesh, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance to the first hit along each ray (inf for a miss) and the hit face (-1 for a miss)."""
    dist = np.full(len(origins), np.inf)
    face = np.full(len(origins), -1, dtype=np.int64)
    if len(origins) == 0:
        return dist, face
    locs, idx_ray, idx_tri = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    if len(idx_ray):
        dist[idx_ray] = np.einsum("ij,ij->i", locs - origins[idx_ray], dirs[idx_ray])
        face[idx_ray] = idx_tri
    return dist, face


def _perturbed(dirs: np.ndarray, angle_rad: float = 0.02) -> np.ndarray:
    """(k, 6, 3): each direction tilted by ``angle_rad`` towards six directions around it."""
    helper = np.where(np.abs(dirs[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(dirs, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(dirs, e1)
    phis = np.arange(6) * (np.pi / 3.0)
    offs = np.cos(phis)[None, :, None] * e1[:, None] + np.sin(phis)[None, :, None] * e2[:, None]
    out = dirs[:, None] + np.tan(angle_rad) * offs
    return out / np.linalg.norm(out, axis=2, keepdims=True)


def _confirmed_back_hits(mesh, normals, origins, dirs, point_index, n_points: int) -> np.ndarray:
    """(n_points,) bool: points that see the back of a surface along a ray and along most of six rays
    tilted 1 degree around it. A ray that merely grazes an edge or a corner can slip between two
    faces and report the far side of a box; its tilted neighbours do not."""
    inside = np.zeros(n_points, bool)
    if len(origins) == 0:
        return inside
    tilted = _perturbed(dirs)
    k = tilted.shape[1]
    dist, face = _first_hits(mesh, np.repeat(origins, k, axis=0), tilted.reshape(-1, 3))
    hit = face >= 0
    back = np.zeros(len(face), bool)
    back[hit] = np.einsum("ij,ij->i", normals[face[hit]], tilted.reshape(-1, 3)[hit]) > 0
    confirmed = back.reshape(-1, k).sum(axis=1) >= 4
    inside[point_index[confirmed]] = True
    return inside


def sample_times_s(scene) -> np.ndarray:
    """The times checked: twice the frame rate over the frames, widened by the shutter time."""
    t_end = (scene.frames - 1) / scene.rate_hz
    pad = scene.effects.motion_blur_exposure_s
    n = int(math.ceil((t_end + 2 * pad) * 2 * scene.rate_hz)) + 1
    return np.linspace(-pad, t_end + pad, max(n, 2))


def _sensor_points(scene, T_world_body: np.ndarray) -> dict[str, np.ndarray]:
    """(n, 3) world positions of each sensor origin (and vehicle body points) at the sampled poses."""
    rig = scene.rig
    T_w_c0 = T_world_body @ rig.T_body_cam0
    pts = {"camera 0": T_w_c0[:, :3, 3], "camera 1": (T_w_c0 @ rig.T_cam0_cam1)[:, :3, 3]}
    if scene.lidar is not None:
        pts["LIDAR"] = (T_world_body @ scene.lidar.T_body_lidar)[:, :3, 3]
    if scene.trajectory.get("type") == "vehicle":
        for z in (0.4, 1.0):
            pts[f"vehicle body at {z:g} m"] = T_world_body[:, :3, 3] + T_world_body[:, :3, 2] * z
    return pts


def _key_for(scene, where_xyz: np.ndarray) -> str:
    traj = scene.trajectory
    if traj.get("type") == "vehicle":
        wps = np.asarray(traj["waypoints_m"], dtype=float)
        k = int(np.argmin(np.linalg.norm(wps - where_xyz[:2], axis=1)))
        return f"trajectory.waypoints_m[{k}]"
    return "trajectory.center_m"


def validate_scene_geometry(scene, world, trajectory) -> None:
    """Raise ``InputError`` when a sensor is inside geometry or the path passes through it."""
    mesh = world.collision_mesh
    normals = np.asarray(mesh.face_normals)
    times = sample_times_s(scene)
    poses = trajectory.poses_at(times)
    points = _sensor_points(scene, poses)
    src = scene.source

    def fail(what: str, i: int, where: np.ndarray) -> InputError:
        x, y, z = where
        return InputError(
            f"{src}: {_key_for(scene, where)}: {what} at t={times[i]:.2f} s "
            f"(at x={x:.2f}, y={y:.2f}, z={z:.2f} m)"
        )

    # Inside geometry / too close to a surface (cameras and LIDAR only).
    for name in [k for k in points if not k.startswith("vehicle")]:
        p = points[name]
        n, m = len(p), len(_DIRECTIONS)
        origins = np.repeat(p, m, axis=0)
        dirs = np.tile(_DIRECTIONS, (n, 1))
        dist, face = _first_hits(mesh, origins, dirs)
        hit = face >= 0
        back = np.zeros(len(face), bool)
        back[hit] = np.einsum("ij,ij->i", normals[face[hit]], dirs[hit]) > 0
        inside = _confirmed_back_hits(mesh, normals, origins[back], dirs[back], np.flatnonzero(back) // m, n)
        if inside.any():
            i = int(np.argmax(inside))
            raise fail(f"{name} is inside geometry", i, p[i])
        if name.startswith("camera"):
            near = dist.reshape(n, m).min(axis=1) < scene.rig.znear_m
            if near.any():
                i = int(np.argmax(near))
                raise fail(
                    f"{name} is closer than rig.znear_m ({scene.rig.znear_m:g} m) to a surface", i, p[i]
                )

    # Through a wall: the motion of every point between samples, and the stereo baseline.
    segments = {name: (p[:-1], p[1:]) for name, p in points.items()}
    segments["stereo baseline"] = (points["camera 0"], points["camera 1"])
    for name, (a, b) in segments.items():
        d = b - a
        length = np.linalg.norm(d, axis=1)
        moving = length > 1e-9
        dirs = np.zeros_like(d)
        dirs[moving] = d[moving] / length[moving, None]
        dist, _ = _first_hits(mesh, a[moving], dirs[moving])
        crossing = np.zeros(len(a), bool)
        crossing[moving] = dist <= length[moving]
        if crossing.any():
            i = int(np.argmax(crossing))
            what = (
                "the stereo baseline crosses a surface"
                if name == "stereo baseline"
                else (f"path passes through geometry ({name})")
            )
            raise fail(what, i, a[i])
    log.debug("scene geometry valid: %d samples", len(times))

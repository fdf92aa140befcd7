"""Spinning multi-beam LIDAR by ray casting against the world's collision mesh (trimesh + Embree).

The beam pattern comes from :class:`synth.scene.LidarSpec`: ``n_beams`` elevations spread evenly from
``elevation_max_deg`` down to ``elevation_min_deg``, ``azimuth_steps`` azimuths per revolution. A scan
is taken at one instant (the frame time; no rolling-shutter spin skew). Ranges outside
[min_range_m, max_range_m] give no point; seeded Gaussian range noise moves points along their ray.
Output rows are (x, y, z, reflectance) float32 in the LIDAR frame (x forward, y left, z up), ordered by
beam (top to bottom) then azimuth.
"""

from __future__ import annotations

import logging

import numpy as np

from synth.scene import LidarSpec
from vo.kitti_format import velodyne_bytes

log = logging.getLogger(__name__)


def beam_directions(spec: LidarSpec) -> np.ndarray:
    """Unit ray directions (n_beams * azimuth_steps, 3) in the LIDAR frame, beam-major.

    Azimuth 0 is straight ahead (+x) and increases counter-clockwise seen from above (towards +y).
    """
    elev = np.deg2rad(np.linspace(spec.elevation_max_deg, spec.elevation_min_deg, spec.n_beams))
    azim = 2.0 * np.pi * np.arange(spec.azimuth_steps) / spec.azimuth_steps
    ce, se = np.cos(elev)[:, None], np.sin(elev)[:, None]
    shape = (spec.n_beams, spec.azimuth_steps)
    dirs = np.stack([ce * np.cos(azim), ce * np.sin(azim), np.broadcast_to(se, shape)], axis=-1)
    return dirs.reshape(-1, 3)


def rotate_rows(vectors: np.ndarray, R: np.ndarray, columns: tuple | None = None) -> np.ndarray:
    """``vectors @ R.T`` for (n, 3) rows, elementwise on contiguous columns: a BLAS matmul of a tall
    (n, 3) by a 3x3 takes 50 ms instead of 1 ms when BLAS threads compete with the renderer's for
    the cores. ``columns``: the three columns of ``vectors`` as contiguous arrays, if at hand."""
    x, y, z = columns if columns is not None else (np.ascontiguousarray(vectors[:, k]) for k in range(3))
    R = R.astype(vectors.dtype)
    out = np.empty_like(vectors)
    for j in range(3):
        col = x * R[j, 0]
        col += y * R[j, 1]
        col += z * R[j, 2]
        out[:, j] = col
    return out


class FirstHitCaster:
    """First-hit ray casting into a triangle mesh with Embree (embreex), built once.

    Embree works in float32, so the vertices are shifted to the mesh's bounding-box centre first: at
    1 km from the centre float32 resolves 0.06 mm, and the ranges Embree returns agree with an exact
    float64 ray-plane intersection to 1e-6 relative, 0.3 mm at 300 m (tests/test_lidar.py).
    """

    def __init__(self, mesh):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        self.center = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene=self.scene, vertices=(vertices - self.center).astype(np.float32),
                     indices=faces.astype(np.int32))

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays from one ``origin`` (3,) along unit ``dirs`` (n, 3) float32: ray indices that hit
        (ascending), ranges in metres (float32) and the face indices hit."""
        dirs = np.ascontiguousarray(dirs, dtype=np.float32)
        origins = np.empty_like(dirs)
        origins[:] = (np.asarray(origin, dtype=np.float64) - self.center).astype(np.float32)
        res = self.scene.run(origins, dirs, output=1)
        prim = res["primID"]
        idx_ray = np.flatnonzero(prim >= 0)
        return idx_ray, res["tfar"][idx_ray], prim[idx_ray].astype(np.int64)


class LidarScanner:
    """Casts the beam pattern of ``spec`` into ``collision_mesh``; reflectance from ``face_reflectance``."""

    def __init__(self, collision_mesh, face_reflectance: np.ndarray, spec: LidarSpec):
        self.spec = spec
        self.face_reflectance = np.asarray(face_reflectance, dtype=np.float32).reshape(-1)
        n_faces = len(collision_mesh.faces)
        if self.face_reflectance.shape[0] != n_faces:
            n_refl = self.face_reflectance.shape[0]
            raise ValueError(f"face_reflectance has {n_refl} values for {n_faces} faces")
        self.dirs_lidar = beam_directions(spec).astype(np.float32)
        self._dir_columns = tuple(np.ascontiguousarray(self.dirs_lidar[:, k]) for k in range(3))
        self.caster = FirstHitCaster(collision_mesh)

    def cast(self, T_world_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free first hits: ray indices (m,), ranges (m,) in metres, face indices (m,), by ray."""
        T = np.asarray(T_world_lidar, dtype=float)
        return self.caster.cast(T[:3, 3], rotate_rows(self.dirs_lidar, T[:3, :3], self._dir_columns))

    def scan(self, T_world_lidar: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """One scan: (n, 4) float32 rows (x, y, z, reflectance) in the LIDAR frame."""
        idx_ray, ranges, idx_tri = self.cast(T_world_lidar)
        spec = self.spec
        if spec.range_noise_std_m > 0:
            # one draw per ray of the full pattern, so a hit's noise does not depend on other rays
            noise = rng.standard_normal(self.dirs_lidar.shape[0], dtype=np.float32)
            ranges = ranges + noise[idx_ray] * np.float32(spec.range_noise_std_m)
        keep = (ranges >= spec.min_range_m) & (ranges <= spec.max_range_m)
        idx_ray, ranges, idx_tri = idx_ray[keep], ranges[keep], idx_tri[keep]
        out = np.empty((idx_ray.shape[0], 4), dtype=np.float32)
        out[:, :3] = self.dirs_lidar[idx_ray] * ranges[:, None]
        out[:, 3] = self.face_reflectance[idx_tri]
        return out


def scan_bytes(points_xyzr: np.ndarray) -> bytes:
    """A scan in the KITTI .bin layout."""
    return velodyne_bytes(points_xyzr)

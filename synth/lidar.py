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


def make_intersector(mesh):
    """An Embree intersector for ``mesh`` (built once; falls back to trimesh's slow tracer with a
    warning when embreex is missing)."""
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:  # pragma: no cover - embreex is a dependency
        from trimesh.ray.ray_triangle import RayMeshIntersector

        log.warning("embreex not available: LIDAR ray casting uses trimesh's slow pure-numpy tracer")
    return RayMeshIntersector(mesh)


class LidarScanner:
    """Casts the beam pattern of ``spec`` into ``collision_mesh``; reflectance from ``face_reflectance``."""

    def __init__(self, collision_mesh, face_reflectance: np.ndarray, spec: LidarSpec, *, intersector=None):
        self.spec = spec
        self.mesh = collision_mesh
        self.face_reflectance = np.asarray(face_reflectance, dtype=np.float32).reshape(-1)
        n_faces = len(collision_mesh.faces)
        if self.face_reflectance.shape[0] != n_faces:
            n_refl = self.face_reflectance.shape[0]
            raise ValueError(f"face_reflectance has {n_refl} values for {n_faces} faces")
        self.dirs_lidar = beam_directions(spec)
        self.intersector = intersector if intersector is not None else make_intersector(collision_mesh)

    def cast(self, T_world_lidar: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free first hits: ray indices (m,), ranges (m,) in metres, face indices (m,), by ray."""
        R = np.asarray(T_world_lidar, dtype=float)[:3, :3]
        origin = np.asarray(T_world_lidar, dtype=float)[:3, 3]
        dirs_world = self.dirs_lidar @ R.T
        origins = np.broadcast_to(origin, dirs_world.shape)
        loc, idx_ray, idx_tri = self.intersector.intersects_location(origins, dirs_world, multiple_hits=False)
        order = np.argsort(idx_ray, kind="stable")
        idx_ray, idx_tri, loc = idx_ray[order], idx_tri[order], loc[order]
        ranges = np.einsum("ij,ij->i", loc - origin, dirs_world[idx_ray])
        return idx_ray, ranges, idx_tri

    def scan(self, T_world_lidar: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One scan: (n, 4) float32 rows (x, y, z, reflectance) in the LIDAR frame."""
        idx_ray, ranges, idx_tri = self.cast(T_world_lidar)
        spec = self.spec
        if spec.range_noise_std_m > 0:
            # one draw per ray of the full pattern, so a hit's noise does not depend on other rays
            noise = rng.normal(0.0, spec.range_noise_std_m, size=self.dirs_lidar.shape[0])
            ranges = ranges + noise[idx_ray]
        keep = (ranges >= spec.min_range_m) & (ranges <= spec.max_range_m)
        idx_ray, ranges, idx_tri = idx_ray[keep], ranges[keep], idx_tri[keep]
        out = np.empty((idx_ray.shape[0], 4), dtype=np.float32)
        out[:, :3] = self.dirs_lidar[idx_ray] * ranges[:, None]
        out[:, 3] = self.face_reflectance[idx_tri]
        return out


def scan_bytes(points_xyzr: np.ndarray) -> bytes:
    """A scan in the KITTI .bin layout."""
    return velodyne_bytes(points_xyzr)

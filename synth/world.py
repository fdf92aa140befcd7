"""Procedural, seeded world geometry and textures (filled in by the world builder)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class World:
    """Geometry in the world frame (z up).

    ``render_meshes``: a FEW textured trimesh meshes (TextureVisuals with UVs into a texture atlas),
    each one pyrender draw call. ``collision_mesh``: the same triangles merged into one mesh, for ray
    casting (LIDAR) and scene validation. ``face_reflectance``: (F,) float32 in [0, 1], one per face of
    ``collision_mesh``.
    """

    render_meshes: list
    collision_mesh: object
    face_reflectance: np.ndarray

"""Procedural, seeded world geometry and textures.

``build_world(scene)`` dispatches on ``scene.world["type"]``:

- ``urban``: a street built along the vehicle's path: a textured road ribbon (asphalt, centre dashes,
  parking strips), raised sidewalks with curbs, building blocks on both sides with brick or panel
  facades (heights, widths, setbacks and gaps drawn per building; side streets where the gaps are),
  parked-car-sized boxes along both edges, poles with signs and lamp arms, street trees (trunk and
  a low-poly crown), and a ground plane.
- ``indoor``: a furnished room: walls with wainscot, door and posters (one texture around the whole
  room, so nothing repeats), wooden floor, suspended ceiling, tables, shelves and cardboard boxes,
  kept ``furniture_clearance_m`` away from the hand-held camera path.

Geometry is merged per material into at most 8 meshes (one pyrender draw call each); the collision
mesh holds the same triangles, in the same order, for ray casting, with one reflectance per face.

Nothing touches where the depth buffer could not say which surface is in front (else the image
would depend on the order of drawing): an object standing on a surface (a car on the road, a pole on
the sidewalk, a sidewalk's outer curb on the ground, a box on the floor, a table or on another box,
a cabin on a car body) stands ``contact_gap_m`` above it, a lamp arm ends that far from its pole, a
shelf board that far from the panels; a roof is one face (no box top under it); edges shared by
two meshes (road and curb, walls and floor) have the same vertices, so each pixel belongs to exactly
one of them.
Every surface faces the free space (box faces outward, room walls inward), so a point whose nearest
surfaces are seen from behind is inside geometry (``synth.scene_check`` relies on this). World frame
z up; the ground/road surface is z = 0. Deterministic for a seed: geometry and textures come from
separate ``numpy.random.Generator`` streams derived from ``scene.seed``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from synth import textures as tex
from synth.render import depth_step_m
from synth.scene import REFLECTANCE
from vo.errors import InputError

log = logging.getLogger(__name__)

_SEED_STREAM_GEOMETRY = 1
_SEED_STREAM_TEXTURES = 3

CONTACT_MARGIN_STEPS = 8.0
"""How many depth-buffer steps apart (at every depth out to zfar) two surfaces of a contact are."""


def contact_gap_m(rig, camera_height_m: float) -> float:
    """The gap between an object and the surface that carries it, so that the depth buffer always
    tells them apart by ``CONTACT_MARGIN_STEPS`` steps.

    A ray from a camera ``h`` above the carrying surface that meets the object's side just above the
    gap ``g`` reaches the surface ``g z / h`` further in planar depth (whatever the camera's
    orientation); the buffer's step at depth ``z`` grows as ``z^2`` (``synth.render.depth_step_m``),
    so the worst case is at ``zfar``: ``g = margin * h * step(zfar) / zfar``. kitti_urban (camera
    2.15 m above the road at most, znear 0.1 m, zfar 250 m): 2.6 mm; indoor_handheld (3 m room,
    znear 0.05 m, zfar 40 m): 1.1 mm; both well below a pixel at any distance these are seen."""
    step = float(depth_step_m(rig.zfar_m, rig.znear_m, rig.zfar_m))
    return CONTACT_MARGIN_STEPS * float(camera_height_m) * step / float(rig.zfar_m)


@dataclass(frozen=True)
class World:
    """Geometry in the world frame (z up).

    ``render_meshes``: a FEW textured trimesh meshes (TextureVisuals with UVs into a texture atlas),
    each one pyrender draw call. ``collision_mesh``: the same triangles merged into one mesh, for ray
    casting (LIDAR) and scene validation. ``face_reflectance``: (F,) float32 in [0, 1], one per face of
    ``collision_mesh``. ``mesh_names``: one material name per render mesh.
    """

    render_meshes: list
    collision_mesh: object
    face_reflectance: np.ndarray
    mesh_names: tuple[str, ...] = field(default_factory=tuple)


# --------------------------------------------------------------------------------------------------
# Mesh assembly


class _Part:
    """Triangles of one material: vertices (n, 3), uv (n, 2), faces (m, 3)."""

    def __init__(self, name: str, reflectance: float, image: np.ndarray):
        self.name, self.reflectance, self.image = name, reflectance, image
        self.v: list[np.ndarray] = []
        self.uv: list[np.ndarray] = []
        self.f: list[np.ndarray] = []
        self.n = 0

    def quads(self, corners: np.ndarray, uvs: np.ndarray) -> None:
        """Add quads (k, 4, 3) with (k, 4, 2) UVs, corners counter-clockwise seen from the front."""
        corners = np.asarray(corners, float).reshape(-1, 4, 3)
        uvs = np.asarray(uvs, float).reshape(-1, 4, 2)
        k = len(corners)
        base = self.n + 4 * np.arange(k)[:, None]
        f = np.concatenate([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])], axis=1).reshape(-1, 3)
        self.v.append(corners.reshape(-1, 3))
        self.uv.append(uvs.reshape(-1, 2))
        self.f.append(f)
        self.n += 4 * k

    def mesh_part(self, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray) -> None:
        """Add an indexed triangle mesh (faces counter-clockwise seen from outside)."""
        self.v.append(np.asarray(vertices, float))
        self.uv.append(np.asarray(uv, float))
        self.f.append(np.asarray(faces, np.int64) + self.n)
        self.n += len(vertices)

    def wall(self, p0_xy, p1_xy, z0: float, z1: float, uv_rect) -> None:
        """A vertical quad from ``p0`` to ``p1`` (left to right as seen from its front), z0..z1."""
        (x0, y0), (x1, y1) = p0_xy, p1_xy
        c = np.array([[x0, y0, z0], [x1, y1, z0], [x1, y1, z1], [x0, y0, z1]])
        u0, v0, u1, v1 = uv_rect
        self.quads(c, np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]]))

    def flat(self, corners_xy, z: float, uvs, up: bool = True) -> None:
        """A horizontal quad (corners counter-clockwise seen from above) facing up or down."""
        c = np.column_stack([np.asarray(corners_xy, float), np.full(4, z)])
        uvs = np.asarray(uvs, float)
        if not up:
            c, uvs = c[::-1], uvs[::-1]
        self.quads(c, uvs)

    def mesh(self):
        import trimesh

        v = np.concatenate(self.v) if self.v else np.zeros((0, 3))
        uv = np.concatenate(self.uv) if self.uv else np.zeros((0, 2))
        f = np.concatenate(self.f) if self.f else np.zeros((0, 3), int)
        visual = trimesh.visual.TextureVisuals(uv=uv, image=tex.to_image(self.image))
        m = trimesh.Trimesh(vertices=v, faces=f, visual=visual, process=False)
        m.metadata["name"] = self.name
        return m


def _axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors in the ground plane: ``a`` along ``yaw`` and ``b`` 90 degrees to its left."""
    a = np.array([math.cos(yaw), math.sin(yaw)])
    return a, np.array([-a[1], a[0]])


def _box(
    part: _Part,
    center_xy,
    yaw: float,
    length: float,
    width: float,
    z0: float,
    z1: float,
    face_uv,
    top_uv=None,
    top: bool = True,
) -> None:
    """A closed box (all faces outward), axes ``a`` (yaw direction, length) and ``b`` (left, width).

    ``face_uv(i, width_m, u_start_m) -> (u0, v0, u1, v1)`` gives the UV rectangle of side i
    (0: +a end, 1: +b side, 2: -a end, 3: -b side; ``u_start_m`` runs around the box), ``top_uv``
    the (4, 2) UVs of the top face (corners -a-b, +a-b, +a+b, -a+b; side 0's rectangle when None).
    The bottom repeats the top's UVs; it keeps the box closed, so the inside test of
    ``synth.scene_check`` holds from every direction. ``top=False`` leaves the top out (for a roof
    of another material that closes the box instead: two faces in one place would tie in depth)."""
    a, b = _axes(yaw)
    c = np.asarray(center_xy, float)
    hl, hw = 0.5 * length, 0.5 * width
    corner = lambda sa, sb: c + sa * hl * a + sb * hw * b  # noqa: E731
    sides = [
        ((1, -1), (1, 1), width),
        ((1, 1), (-1, 1), length),
        ((-1, 1), (-1, -1), width),
        ((-1, -1), (1, -1), length),
    ]
    u = 0.0
    for i, (s0, s1, w) in enumerate(sides):
        part.wall(corner(*s0), corner(*s1), z0, z1, face_uv(i, w, u))
        u += w
    if top_uv is None:
        u0, v0, u1, v1 = face_uv(0, width, 0.0)
        top_uv = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]])
    footprint = [corner(-1, -1), corner(1, -1), corner(1, 1), corner(-1, 1)]
    if top:
        part.flat(footprint, z1, top_uv)
    part.flat(footprint, z0, top_uv, up=False)


def _finish(parts: list[_Part]) -> World:
    import trimesh

    parts = [p for p in parts if p.n > 0]
    meshes = [p.mesh() for p in parts]
    verts, faces, refl, off = [], [], [], 0
    for p, m in zip(parts, meshes, strict=True):
        verts.append(m.vertices)
        faces.append(m.faces + off)
        refl.append(np.full(len(m.faces), p.reflectance, np.float32))
        off += len(m.vertices)
    collision = trimesh.Trimesh(vertices=np.concatenate(verts), faces=np.concatenate(faces), process=False)
    return World(
        render_meshes=meshes,
        collision_mesh=collision,
        face_reflectance=np.concatenate(refl),
        mesh_names=tuple(p.name for p in parts),
    )


class _Occupancy:
    """A 2D raster of occupied ground, to keep footprints from overlapping each other."""

    def __init__(self, lo_xy, hi_xy, cell_m: float):
        self.lo = np.asarray(lo_xy, float)
        self.cell = cell_m
        shape = np.ceil((np.asarray(hi_xy) - self.lo) / cell_m).astype(int) + 1
        self.grid = np.zeros((shape[1], shape[0]), np.uint8)

    def _poly(self, corners_xy) -> np.ndarray:
        return np.round((np.asarray(corners_xy) - self.lo) / self.cell).astype(np.int32)

    def free(self, corners_xy) -> bool:
        import cv2

        mask = np.zeros_like(self.grid)
        cv2.fillConvexPoly(mask, self._poly(corners_xy), 1)
        return not np.any(mask & self.grid)

    def add(self, corners_xy) -> None:
        import cv2

        cv2.fillConvexPoly(self.grid, self._poly(corners_xy), 1)


def _footprint(center_xy, yaw: float, length: float, width: float) -> np.ndarray:
    a, b = _axes(yaw)
    c = np.asarray(center_xy, float)
    return np.array(
        [c + sa * 0.5 * length * a + sb * 0.5 * width * b for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    )


def _outline_points(corners_xy: np.ndarray, step_m: float = 0.5) -> np.ndarray:
    pts = []
    for i in range(len(corners_xy)):
        p, q = corners_xy[i], corners_xy[(i + 1) % len(corners_xy)]
        n = max(1, int(math.ceil(np.linalg.norm(q - p) / step_m)))
        pts.append(p + (q - p) * (np.arange(n)[:, None] / n))
    return np.concatenate(pts)


_TEXTURE_CACHE: dict[str, np.ndarray] = {}
_TEXTURE_CACHE_MAX = 24


def _material_image(world: dict, name: str, make, seed: int) -> np.ndarray:
    """The texture of material ``name``: the scene's ``world.texture_files`` image when it names
    one (gray, scaled to [0, 1], contrast applied), else the procedural ``make()``.

    Procedural textures are cached in the process, keyed by the seed, the material and the whole
    ``world`` section (so any parameter change makes a new one), and returned read-only."""
    path = world.get("texture_files", {}).get(name)
    if path is None:
        import json

        key = json.dumps([int(seed), name, world], sort_keys=True)
        if key not in _TEXTURE_CACHE:
            if len(_TEXTURE_CACHE) >= _TEXTURE_CACHE_MAX:
                _TEXTURE_CACHE.pop(next(iter(_TEXTURE_CACHE)))
            image = make()
            image.flags.writeable = False
            _TEXTURE_CACHE[key] = image
        return _TEXTURE_CACHE[key]
    import cv2

    u8 = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if u8 is None:
        raise InputError(f"world.texture_files.{name}: not a readable image: {path}")
    return tex.finish(u8.astype(np.float32) / 255.0, world["texture_contrast"], blur_px=0.0)


# --------------------------------------------------------------------------------------------------
# Urban street


def _texture_rngs(seed: int, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng([int(seed), _SEED_STREAM_TEXTURES, k]) for k in range(n)]


# Metres per texture repeat of the urban materials (as the builders in ``synth.textures`` draw them).
_ROAD_U_M, _SIDEWALK_M, _GROUND_M, _FACADE_U_M, _FACADE_V_M = 27.0, 6.0, 16.0, 24.0, 12.0
_STREET_BEYOND_PATH_M = 60.0
_GROUND_Z_M = -0.05
_ROOF_UV = np.array([[0.52, 0.02], [0.73, 0.02], [0.73, 0.98], [0.52, 0.98]])
_POLE_TOP_UV = np.array([[0.01, 0.0], [0.2, 0.0], [0.2, 0.05], [0.01, 0.05]])


def _pole_uv(i: int, width_m: float, u_m: float) -> tuple[float, float, float, float]:
    return (0.01 + 0.06 * i, 0.0, 0.05 + 0.06 * i, 1.0)


class _Street:
    """The state shared by the urban builders: the path sampled every metre (``s``, points ``p``,
    left normals ``n``), a k-d tree of it, the ground occupancy, the geometry rng and the parts."""

    def __init__(self, scene, trajectory, parts: dict[str, _Part]):
        from scipy.spatial import cKDTree

        self.w, self.src, self.parts = scene.world, scene.source, parts
        self.rng = np.random.default_rng([int(scene.seed), _SEED_STREAM_GEOMETRY])
        self.W, self.S, self.curb = (
            self.w["road_width_m"],
            self.w["sidewalk_width_m"],
            self.w["curb_height_m"],
        )
        self.path = trajectory.path
        self.ext, self.L = _STREET_BEYOND_PATH_M, self.path.length_m
        self.s = np.linspace(-self.ext, self.L + self.ext, int(math.ceil(self.L + 2 * self.ext)) + 1)
        self.p, d = self.path.points_and_tangents(self.s)
        self.n = np.column_stack([-d[:, 1], d[:, 0]])
        self.reach = 0.5 * self.W + self.S + 0.5
        self._check_path(d)
        self.tree = cKDTree(self.p)
        self.lo_xy = self.p.min(axis=0) - self.w["ground_margin_m"] - 40.0
        self.hi_xy = self.p.max(axis=0) + self.w["ground_margin_m"] + 40.0
        self.occ = _Occupancy(self.lo_xy, self.hi_xy, 0.5)
        self.building_occ = _Occupancy(self.lo_xy, self.hi_xy, 0.5)
        # the vehicle's body stands on the road (z = 0); its pitch moves a camera by < 0.5 m
        mounts_z = [scene.rig.T_body_cam0[2, 3], (scene.rig.T_body_cam0 @ [scene.rig.baseline_m, 0, 0, 1])[2]]
        self.gap = contact_gap_m(scene.rig, max(abs(z) for z in mounts_z) + 0.5)

    def _check_path(self, tangents: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))
        curvature = np.abs(np.gradient(heading, self.s))
        if curvature.max() * self.reach >= 0.9:
            raise InputError(
                f"{self.src}: trajectory.corner_radius_m: the tightest turn has a radius of "
                f"{1.0 / curvature.max():.1f} m, too tight for road and sidewalks reaching "
                f"{self.reach:.1f} m from the path; raise trajectory.corner_radius_m or narrow the road"
            )
        # Streets of two parts of the path must not overlap (crossing roads and curbs would z-fight
        # and cut through each other): points far apart along the path must stay apart in the plane.
        pairs = np.array(sorted(cKDTree(self.p).query_pairs(2.0 * self.reach)), dtype=int).reshape(-1, 2)
        if len(pairs):
            far = np.abs(self.s[pairs[:, 0]] - self.s[pairs[:, 1]]) > 4.0 * self.reach
            if far.any():
                i, j = pairs[far][0]
                gap = float(np.linalg.norm(self.p[i] - self.p[j]))
                raise InputError(
                    f"{self.src}: trajectory.waypoints_m: the path passes within {gap:.1f} m of itself (at "
                    f"{self.s[i]:.0f} m and {self.s[j]:.0f} m along it, counting 60 m of street beyond each "
                    f"end); the streets ({self.reach:.1f} m each side) would overlap"
                )

    # helpers ------------------------------------------------------------------------------------

    def frame_at(self, s_m: float):
        """Point, left normal and heading of the path at arc length ``s_m``."""
        pp, dd = self.path.points_and_tangents(np.array([s_m]))
        return pp[0], np.array([-dd[0, 1], dd[0, 0]]), math.atan2(dd[0, 1], dd[0, 0])

    def clear_of_path(self, corners: np.ndarray, margin_m: float) -> bool:
        dist, _ = self.tree.query(_outline_points(corners, 0.5))
        return bool(dist.min() >= margin_m)

    def ribbon(self, part: _Part, q0: float, q1: float, z: float, uv_fn) -> None:
        """A horizontal strip from ``q0`` to ``q1`` metres left of the path, facing up."""
        a0, a1 = self.p + self.n * q0, self.p + self.n * q1
        c = np.stack([a0[:-1], a0[1:], a1[1:], a1[:-1]], axis=1)
        c = np.concatenate([c, np.full(c.shape[:2] + (1,), z)], axis=2)
        sq = np.stack([self.s[:-1], self.s[1:], self.s[1:], self.s[:-1]], axis=1)
        qq = np.array([q0, q0, q1, q1])[None, :].repeat(len(sq), 0)
        part.quads(c, uv_fn(sq, qq))

    def strip(self, part: _Part, q: float, z0: float, z1: float, facing_left: bool, uv_scale: float) -> None:
        """A vertical strip along the path at ``q``, from ``z0`` to ``z1``, facing left or right."""
        a = self.p + self.n * q
        i0, i1 = (slice(1, None), slice(None, -1)) if facing_left else (slice(None, -1), slice(1, None))

        def quad(left, right):
            return np.stack(
                [
                    np.column_stack([left, np.full(len(left), z0)]),
                    np.column_stack([right, np.full(len(right), z0)]),
                    np.column_stack([right, np.full(len(right), z1)]),
                    np.column_stack([left, np.full(len(left), z1)]),
                ],
                axis=1,
            )

        part.quads(quad(a[i0], a[i1]), quad(self.s[i0][:, None], self.s[i1][:, None]) / uv_scale)

    # elements -----------------------------------------------------------------------------------

    def surfaces(self) -> None:
        """Road, sidewalks with curbs, and the ground plane."""
        W, S, curb = self.W, self.S, self.curb
        self.ribbon(
            self.parts["road"], -0.5 * W, 0.5 * W, 0.0,
            lambda sq, qq: np.stack([sq / _ROAD_U_M, (qq + 0.5 * W) / W], axis=2),
        )  # fmt: skip
        for side in (-1.0, 1.0):
            q_in, q_out = side * 0.5 * W, side * (0.5 * W + S)
            lo, hi = sorted((q_in, q_out))
            sidewalk = self.parts["sidewalk"]
            self.ribbon(sidewalk, lo, hi, curb, lambda sq, qq: np.stack([sq, qq], axis=2) / _SIDEWALK_M)
            self.strip(sidewalk, q_in, 0.0, curb, facing_left=side < 0, uv_scale=_SIDEWALK_M)
            # the outer curb stands a gap above the ground, which runs on under the sidewalk
            self.strip(sidewalk, q_out, _GROUND_Z_M + self.gap, curb, facing_left=side > 0,
                       uv_scale=_SIDEWALK_M)
        lo, hi = self.lo_xy, self.hi_xy
        corners = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
        self.parts["ground"].flat(corners, _GROUND_Z_M, corners / _GROUND_M)

    def buildings(self) -> int:
        """Blocks along both sides, set back from the sidewalk, clear of every part of the street."""
        w, rng, n_built = self.w, self.rng, 0
        for side in (-1.0, 1.0):
            cur = -self.ext + rng.uniform(0.0, 10.0)
            while True:
                width = rng.uniform(*w["building_width_m"])
                if cur + width > self.L + self.ext:
                    break
                depth = rng.uniform(*w["building_depth_m"])
                height = rng.uniform(*w["building_height_m"])
                setback = rng.uniform(*w["building_setback_m"])
                pm, nm, yaw = self.frame_at(cur + 0.5 * width)
                center = pm + nm * side * (0.5 * self.W + self.S + setback + 0.5 * depth)
                fp = _footprint(center, yaw, width, depth)
                if self.clear_of_path(fp, 0.5 * self.W + self.S + 0.2) and self.occ.free(fp):
                    self.occ.add(fp)
                    styles = w["facade_styles"]
                    part = self.parts[f"facade_{styles[int(rng.integers(0, len(styles)))]}"]
                    uo, vo = rng.uniform(0, 1), rng.uniform(0, 1)  # so that neighbours do not repeat
                    _box(
                        part, center, yaw, width, depth, 0.0, height,
                        lambda i, wm, um, uo=uo, vo=vo, h=height: (
                            uo + um / _FACADE_U_M, vo, uo + (um + wm) / _FACADE_U_M, vo + h / _FACADE_V_M
                        ),
                        top=False,
                    )  # fmt: skip
                    self.parts["props"].flat(fp, height, _ROOF_UV)  # the roof closes the box
                    n_built += 1
                cur += width + rng.uniform(*w["building_gap_m"])
        self.building_occ.grid = self.occ.grid.copy()  # building footprints only, for tree crowns
        return n_built

    def cars(self) -> int:
        """Parked cars along both road edges: a body and a set-back cabin on one atlas band."""
        w, rng, n_built = self.w, self.rng, 0
        band = 1.0 / tex.CAR_VARIANTS
        regions = {0: (0.5, 0.75), 1: (0.0, 0.5), 2: (0.5, 0.75), 3: (0.0, 0.5)}  # ends, sides
        for side in (-1.0, 1.0):
            cur = -self.ext + rng.uniform(0.0, 8.0)
            while cur < self.L + self.ext - 5.0:
                length = rng.uniform(3.9, 4.7)
                if rng.uniform() < w["car_probability"]:
                    cw, ch = rng.uniform(1.72, 1.86), rng.uniform(1.38, 1.58)
                    pm, nm, yaw = self.frame_at(cur + 0.5 * length)
                    center = pm + nm * side * (0.5 * self.W - 0.15 - 0.5 * cw)
                    fp = _footprint(center, yaw, length, cw)
                    if self.clear_of_path(fp, 1.6) and self.occ.free(fp):
                        self.occ.add(fp)
                        k = int(rng.integers(0, tex.CAR_VARIANTS))
                        v0, v1 = 1.0 - (k + 1) * band + 0.002, 1.0 - k * band - 0.002
                        yaw_car = yaw if rng.uniform() < 0.8 else yaw + math.pi
                        v_split = v1 - 0.45 * (v1 - v0)  # windows above, wheels and doors below
                        body_h = 0.58 * ch
                        roof_uv = np.array([[0.76, v0], [0.99, v0], [0.99, v1], [0.76, v1]])
                        _box(
                            self.parts["cars"], center, yaw_car, length, cw, self.gap, body_h,
                            lambda i, wm, um, v0=v0, vs=v_split: (regions[i][0], v0, regions[i][1], vs),
                            top_uv=roof_uv,
                        )  # fmt: skip
                        a_car = np.array([math.cos(yaw_car), math.sin(yaw_car)])
                        _box(
                            self.parts["cars"], center - 0.08 * length * a_car, yaw_car, 0.58 * length,
                            cw - 0.12, body_h + self.gap, ch,
                            lambda i, wm, um, vs=v_split, v1=v1: (regions[i][0], vs, regions[i][1], v1),
                            top_uv=roof_uv,
                        )  # fmt: skip
                        n_built += 1
                cur += length + rng.uniform(*w["car_gap_m"])
        return n_built

    def poles(self) -> int:
        """Poles at the curb, each with a sign facing the traffic or a lamp arm over the road."""
        w, rng, n_built, props, curb = self.w, self.rng, 0, self.parts["props"], self.curb
        cur = -self.ext + rng.uniform(0, w["pole_spacing_m"])
        while cur < self.L + self.ext:
            side = 1.0 if rng.uniform() < 0.5 else -1.0
            pm, nm, yaw = self.frame_at(cur)
            center = pm + nm * side * (0.5 * self.W + 0.45)
            height = rng.uniform(3.5, 7.0)
            fp = _footprint(center, yaw, 0.16, 0.16)
            if self.clear_of_path(fp, 0.5 * self.W + 0.2) and self.occ.free(fp):
                self.occ.add(fp)
                _box(props, center, yaw, 0.14, 0.14, curb + self.gap, curb + height, _pole_uv,
                     top_uv=_POLE_TOP_UV)
                if rng.uniform() < 0.5:  # a sign facing the traffic
                    z = curb + rng.uniform(2.1, min(2.9, height - 0.4))
                    _box(
                        props, center - 0.1 * np.array([math.cos(yaw), math.sin(yaw)]), yaw, 0.04, 0.65,
                        z, z + 0.65,
                        lambda i, wm, um: (0.26, 0.01, 0.49, 0.99) if i % 2 == 0 else (0.01, 0.0, 0.05, 0.1),
                        top_uv=np.array([[0.01, 0.0], [0.05, 0.0], [0.05, 0.05], [0.01, 0.05]]),
                    )  # fmt: skip
                else:  # a lamp arm over the road, from the pole's face (and a gap) on
                    _box(
                        props, center - nm * side * (0.07 + self.gap + 0.8), yaw + math.pi / 2, 1.6, 0.1,
                        curb + height - 0.12, curb + height, _pole_uv, top_uv=_POLE_TOP_UV,
                    )  # fmt: skip
                n_built += 1
            cur += w["pole_spacing_m"] * rng.uniform(0.7, 1.3)
        return n_built

    def trees(self) -> int:
        """Street trees at the back of the sidewalks: a trunk and a low-poly crown clear of facades."""
        import trimesh

        w, rng, n_built = self.w, self.rng, 0
        if w["tree_spacing_m"] <= 0:
            return 0
        sphere = trimesh.creation.icosphere(subdivisions=1)
        sv, sf = np.asarray(sphere.vertices), np.asarray(sphere.faces)
        crown_uv = np.column_stack(
            [
                0.76 + 0.22 * (np.arctan2(sv[:, 1], sv[:, 0]) + np.pi) / (2 * np.pi),
                0.3 + 0.06 * (sv[:, 2] + 1),
            ]
        )
        cur = -self.ext + rng.uniform(0, w["tree_spacing_m"])
        while cur < self.L + self.ext:
            side = 1.0 if rng.uniform() < 0.5 else -1.0
            pm, nm, yaw = self.frame_at(cur)
            center = pm + nm * side * (0.5 * self.W + self.S - 0.7)
            radius, trunk = rng.uniform(1.2, 2.2), rng.uniform(2.2, 3.2)
            crown = _footprint(center, yaw, 2 * radius, 2 * radius)
            fp = _footprint(center, yaw, 0.35, 0.35)
            if (
                self.clear_of_path(fp, 0.5 * self.W + 0.5)
                and self.clear_of_path(crown, 0.5 * self.W - 1.0)
                and self.occ.free(fp)
                and self.building_occ.free(crown)
            ):
                self.occ.add(fp)
                zc = self.curb + trunk + 0.7 * radius
                verts = sv * [radius, radius, 0.8 * radius] + [center[0], center[1], zc]
                # the trunk ends a gap below the crown (a trunk through the crown would tie in depth
                # along the lines where they cross)
                top = _lowest_under(verts, sf, center, yaw, 0.15) - self.gap
                _box(self.parts["props"], center, yaw, 0.3, 0.3, self.curb + self.gap, top, _pole_uv)
                self.parts["props"].mesh_part(verts, sf, crown_uv)
                n_built += 1
            cur += w["tree_spacing_m"] * rng.uniform(0.6, 1.4)
        return n_built


def _lowest_under(vertices: np.ndarray, faces: np.ndarray, center_xy, yaw: float, half_m: float) -> float:
    """The lowest point of a convex mesh's underside above a square (half side ``half_m``, axes
    along ``yaw``) at ``center_xy``: the underside is the maximum of the planes of the downward
    faces, its minimum over the square a linear programme in (alpha, beta, z)."""
    from scipy.optimize import linprog

    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    down = normals[:, 2] < -1e-12 * np.linalg.norm(normals, axis=1)
    n, v0 = normals[down], tri[down, 0]
    a, b = _axes(yaw)
    # the plane of face k above p = c + alpha a + beta b: z_k = v0_z - n_xy . (p - v0_xy) / n_z <= z
    g = -np.column_stack([n[:, :2] @ a, n[:, :2] @ b]) / n[:, 2:3]
    h = v0[:, 2] - np.einsum("ij,ij->i", n[:, :2], np.asarray(center_xy) - v0[:, :2]) / n[:, 2]
    res = linprog([0.0, 0.0, 1.0], A_ub=np.column_stack([g, -np.ones(len(g))]), b_ub=-h,
                  bounds=[(-half_m, half_m), (-half_m, half_m), (None, None)], method="highs")
    if not res.success:  # pragma: no cover - the square always lies under the crown
        raise RuntimeError(f"no underside above the trunk: {res.message}")
    return float(res.x[2])


def _urban_parts(scene) -> dict[str, _Part]:
    """One part (mesh) per urban material, with its texture and reflectance."""
    w = scene.world
    contrast = w["texture_contrast"]
    r = _texture_rngs(scene.seed, 8)
    refl = {**REFLECTANCE, **w.get("reflectance", {})}
    makers = {
        "road": lambda: tex.road(r[0], w["road_width_m"], contrast)[0],
        "sidewalk": lambda: tex.sidewalk(r[1], contrast)[0],
        "ground": lambda: tex.ground(r[2], contrast)[0],
    }
    facade_rng = {"brick": r[3], "panel": r[4], "stucco": r[7]}
    for style in w["facade_styles"]:
        makers[f"facade_{style}"] = lambda st=style: tex.facade(facade_rng[st], st, contrast)[0]
    makers["cars"] = lambda: tex.car_atlas(r[5], contrast)
    makers["props"] = lambda: tex.props_atlas(r[6], contrast)
    return {
        name: _Part(name, refl[name], _material_image(w, name, make, scene.seed))
        for name, make in makers.items()
    }


def build_urban(scene, trajectory) -> World:
    """A street along the vehicle path (see the module docstring)."""
    from synth.trajectory import VehicleTrajectory

    if not isinstance(trajectory, VehicleTrajectory):
        raise InputError(f"{scene.source}: world.type: 'urban' needs trajectory.type 'vehicle'")
    parts = _urban_parts(scene)
    street = _Street(scene, trajectory, parts)
    street.surfaces()
    counts = (street.buildings(), street.cars(), street.poles(), street.trees())
    log.info("urban world: %.0f m of street, %d buildings, %d cars, %d poles, %d trees", street.L, *counts)
    return _finish(list(parts.values()))


# --------------------------------------------------------------------------------------------------
# Indoor room


# Metres per texture repeat of the indoor materials (the walls texture runs once around the room).
_FLOOR_M, _CEILING_M, _WOOD_M, _CARDBOARD_M = 4.0, 4.8, 2.0, 1.2


def _indoor_parts(scene) -> dict[str, _Part]:
    """One part (mesh) per indoor material, with its texture and reflectance."""
    w = scene.world
    contrast = w["texture_contrast"]
    r = _texture_rngs(scene.seed, 6)
    X, Y, Z = w["room_size_m"]
    refl = {**REFLECTANCE, **w.get("reflectance", {})}
    makers = {
        "walls": lambda: tex.room_walls(r[0], 2 * (X + Y), Z, w["n_posters"], contrast)[0],
        "floor": lambda: tex.wood_floor(r[1], contrast)[0],
        "ceiling": lambda: tex.ceiling(r[2], contrast)[0],
        "furniture": lambda: tex.furniture_wood(r[3], contrast)[0],
        "boxes": lambda: tex.cardboard(r[4], contrast)[0],
    }
    return {
        name: _Part(name, refl[name], _material_image(w, name, make, scene.seed))
        for name, make in makers.items()
    }


def _metric_uv(off, tile_m: float, v0_m: float, v1_m: float):
    """Side UVs of a box in metres of a texture that repeats every ``tile_m``: u runs around the box
    from ``off[0]``, v from ``v0_m`` to ``v1_m`` (shifted by ``off[1]``)."""
    return lambda i, wm, um: (
        off[0] + um / tile_m,
        off[1] + v0_m / tile_m,
        off[0] + (um + wm) / tile_m,
        off[1] + v1_m / tile_m,
    )


class _Room:
    """The state shared by the indoor builders: room extent, the camera path in plan (furniture
    keeps ``furniture_clearance_m`` from it), the floor occupancy, the geometry rng and the parts."""

    def __init__(self, scene, trajectory, parts: dict[str, _Part]):
        self.w, self.parts = scene.world, parts
        self.rng = np.random.default_rng([int(scene.seed), _SEED_STREAM_GEOMETRY])
        self.X, self.Y, self.Z = self.w["room_size_m"]
        self.hx, self.hy = 0.5 * self.X, 0.5 * self.Y
        times = np.linspace(-1.0, trajectory.duration_s + 1.0, int(trajectory.duration_s * 20) + 41)
        self.path_xy = trajectory.positions_at(times)[:, :2]
        self.occ = _Occupancy((-self.hx - 1, -self.hy - 1), (self.hx + 1, self.hy + 1), 0.05)
        self.gap = contact_gap_m(scene.rig, self.Z)  # the cameras are inside the room

    def shell(self) -> None:
        """Walls facing in (u runs once around the room), the floor facing up, the ceiling down."""
        hx, hy, perimeter = self.hx, self.hy, 2 * (self.X + self.Y)
        corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
        inward = corners[::-1]  # seen from inside, left to right: clockwise from above
        u = 0.0
        for i in range(4):
            p0, p1 = np.array(inward[i]), np.array(inward[(i + 1) % 4])
            length = float(np.linalg.norm(p1 - p0))
            self.parts["walls"].wall(p0, p1, 0.0, self.Z, (u / perimeter, 0.0, (u + length) / perimeter, 1.0))
            u += length
        quad = np.array(corners, float)
        self.parts["floor"].flat(quad, 0.0, quad / _FLOOR_M + self.rng.uniform(0, 1, 2))
        self.parts["ceiling"].flat(quad, self.Z, quad / _CEILING_M + self.rng.uniform(0, 1, 2), up=False)

    def place(self, length: float, width: float, against_wall: bool, tries: int = 60):
        """A free spot ``(center_xy, yaw)`` for a footprint, against a wall (its +b axis facing into
        the room) or anywhere, clear of the camera path and of other furniture; None if none found."""
        rng, X, Y, hx, hy = self.rng, self.X, self.Y, self.hx, self.hy
        for _ in range(tries):
            if against_wall:
                k = int(rng.integers(0, 4))
                yaw = [0.0, math.pi / 2, math.pi, -math.pi / 2][k]
                t = rng.uniform(-0.5, 0.5)
                inset = 0.5 * width + 0.02
                if k in (0, 2):
                    if length > X - 0.4:
                        continue
                    c = np.array([t * (X - length - 0.2), -hy + inset if k == 0 else hy - inset])
                else:
                    if length > Y - 0.4:
                        continue
                    c = np.array([hx - inset if k == 1 else -hx + inset, t * (Y - length - 0.2)])
            else:
                yaw = rng.uniform(-math.pi, math.pi)
                c = rng.uniform([-hx + 0.8, -hy + 0.8], [hx - 0.8, hy - 0.8])
            fp = _footprint(c, yaw, length, width)
            if np.abs(fp).max(axis=0)[0] > hx - 0.01 or np.abs(fp).max(axis=0)[1] > hy - 0.01:
                continue
            d = np.min(np.linalg.norm(self.path_xy[:, None, :] - _outline_points(fp, 0.2)[None], axis=2))
            if d >= self.w["furniture_clearance_m"] and self.occ.free(fp):
                self.occ.add(fp)
                return c, yaw
        return None

    def wood_box(self, c, yaw: float, length: float, width: float, z0: float, z1: float) -> None:
        off = self.rng.uniform(0, 1, 2)
        top = _footprint(c, yaw, length, width)
        _box(
            self.parts["furniture"], c, yaw, length, width, z0, z1,
            _metric_uv(off, _WOOD_M, z0, z1),
            top_uv=top / _WOOD_M + off,
        )  # fmt: skip

    def card_box(self, c, yaw: float, size, z0: float) -> None:
        off = self.rng.uniform(0, 1, 2)
        length, width, height = size
        top = _footprint(c, yaw, length, width)
        _box(
            self.parts["boxes"], c, yaw, length, width, z0, z0 + height,
            _metric_uv(off, _CARDBOARD_M, 0.0, height),
            top_uv=top / _CARDBOARD_M + off,
        )  # fmt: skip

    def shelves(self) -> None:
        """Shelves against the walls: side panels, a back panel, boards with small boxes on them."""
        rng = self.rng
        for _ in range(self.w["n_shelves"]):
            length, depth, height = rng.uniform(0.8, 1.6), 0.38, rng.uniform(1.5, min(2.1, self.Z - 0.3))
            spot = self.place(length, depth, against_wall=True)
            if spot is None:
                continue
            c, yaw = spot
            a, b = _axes(yaw)
            g = self.gap
            for sgn in (-1, 1):  # side panels
                self.wood_box(c + sgn * (0.5 * length - 0.015) * a, yaw, 0.03, depth, g, height)
            self.wood_box(c - b * (0.5 * depth - 0.01), yaw, length - 0.06 - 2 * g, 0.02, g, height)  # back
            n_boards = int(rng.integers(3, 6))
            for k in range(n_boards + 1):  # boards between the panels, a gap from each
                z = 0.05 + k * (height - 0.08) / n_boards
                self.wood_box(c + (0.01 + 0.5 * g) * b, yaw, length - 0.06 - 2 * g, depth - 0.02 - g, z,
                              z + 0.025)
                if k == n_boards:
                    continue
                x = -0.5 * length + 0.06
                while x < 0.5 * length - 0.25:  # small boxes on the board
                    bl = rng.uniform(0.12, 0.3)
                    if rng.uniform() < 0.6 and x + bl < 0.5 * length - 0.04:
                        bh = min(rng.uniform(0.1, 0.3), (height - 0.08) / n_boards - 0.06)
                        size = (bl, depth - 0.1, bh)
                        self.card_box(c + (x + 0.5 * bl) * a + 0.02 * b, yaw, size, z + 0.025 + g)
                    x += bl + rng.uniform(0.02, 0.15)

    def tables(self) -> None:
        """Tables anywhere in the room: a top on four legs, most with a box on it."""
        rng = self.rng
        for _ in range(self.w["n_tables"]):
            length, width, height = rng.uniform(1.2, 1.8), rng.uniform(0.7, 0.9), rng.uniform(0.72, 0.76)
            spot = self.place(length, width, against_wall=False)
            if spot is None:
                continue
            c, yaw = spot
            a, b = _axes(yaw)
            self.wood_box(c, yaw, length, width, height - 0.04, height)
            for sa in (-1, 1):
                for sb in (-1, 1):
                    leg = c + sa * (0.5 * length - 0.06) * a + sb * (0.5 * width - 0.06) * b
                    self.wood_box(leg, yaw, 0.05, 0.05, self.gap, height - 0.04 - self.gap)
            if rng.uniform() < 0.8:
                size = (rng.uniform(0.25, 0.5), rng.uniform(0.2, 0.4), rng.uniform(0.15, 0.35))
                self.card_box(c + rng.uniform(-0.2, 0.2) * a, yaw + rng.uniform(-0.5, 0.5), size,
                              height + self.gap)

    def boxes(self) -> None:
        """Cardboard boxes on the floor, some against a wall, some with a smaller box on top."""
        rng = self.rng
        for _ in range(self.w["n_boxes"]):
            size = (rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.6), rng.uniform(0.25, 0.6))
            spot = self.place(size[0], size[1], against_wall=rng.uniform() < 0.5)
            if spot is None:
                continue
            c, yaw = spot
            self.card_box(c, yaw, size, self.gap)
            if rng.uniform() < 0.4:
                top = (size[0] * 0.7, size[1] * 0.7, rng.uniform(0.2, 0.4))
                self.card_box(c, yaw + rng.uniform(-0.3, 0.3), top, size[2] + 2 * self.gap)


def build_indoor(scene, trajectory) -> World:
    """A furnished room around the hand-held path (see the module docstring)."""
    parts = _indoor_parts(scene)
    room = _Room(scene, trajectory, parts)
    room.shell()
    room.shelves()
    room.tables()
    room.boxes()
    return _finish(list(parts.values()))


# --------------------------------------------------------------------------------------------------


def build_world(scene, trajectory=None) -> World:
    """The seeded world of ``scene`` (deterministic: same scene and seed give identical arrays).

    ``trajectory`` (from ``synth.trajectory.build_trajectory(scene)``) is built when not given: the
    street follows the vehicle path and furniture keeps clear of the hand-held path."""
    from synth.trajectory import build_trajectory

    if trajectory is None:
        trajectory = build_trajectory(scene)
    kind = scene.world["type"]
    if kind == "urban":
        return build_urban(scene, trajectory)
    if kind == "indoor":
        return build_indoor(scene, trajectory)
    raise InputError(f"{scene.source}: world.type: unknown type {kind!r}")

"""A stereo street sequence rendered by another generator: Blender's Cycles path tracer (bpy).

    python -m venv /tmp/bpyenv && /tmp/bpyenv/bin/pip install bpy==4.2.0
    /tmp/bpyenv/bin/python benchmarks/blender_street.py --out out/blender_street [--frames 200]
        [--samples 8] [--width 1241 --height 376] [--fx 718.856] [--baseline-m 0.537] [--seed 0]
        [--denoise] [--depth] [--self-check]

Issue 11 asks for half VISO2-S's error on data no one here rendered, among them a sequence "rendered
by another generator". synth rasterises (pyrender, one sample per pixel, flat-shaded procedural
textures); this renders with a different pipeline altogether: Monte Carlo path tracing (so every
image carries render noise that changes from frame to frame), Blender's 1.5 px Blackman-Harris pixel
filter (antialiased edges), Blender's own procedural textures (noise, Voronoi, brick, wave) and
lighting (a sun and a sky with bounced light and soft shadows), as BlenderProc-style pipelines
make data. The output is the KITTI odometry layout that ``vo run`` reads (image_0, image_1,
calib.txt, times.txt, poses/00.txt, written by vo's writers of the layout), nothing of synth is
used, and the script runs in its own environment (bpy 4.2 wants Python 3.11 and brings its own
numpy; the repository is put on its path for ``vo.kitti_format`` and ``vo.eval.io``).

Cost: about 1.05 s per sample and image at 1241x376 on two cores; 160 frames at 4 samples took
25 min (docs/vo_config.md, "A street rendered by another generator", has what it showed). Images
already on disk are not rendered again, so an interrupted run continues where it stopped (a run
killed while writing one leaves that image half-written: delete it first).

``--depth`` adds depth_0/ (planar z, uint16 PNG of metres * 256 as synth writes it, 0 where
nothing is within 256 m) for every frame of an existing output, from Cycles' depth pass at one
sample at each pixel's centre (pixel filter 0.01 px): what the diagnostics that need exact depth
read (``bench_vo_diagnostics.py --check lk-disparity depth-jump-oracle``). Same arguments as the
render, so that the street is the same.

The street: 10 Hz, about 1 m a frame, a road between two rows of façades of varying height and
depth with parked boxes, poles and a few far buildings, on a path that weaves and turns. The rig is
KITTI's (fx 718.856 px, baseline 0.537 m) at KITTI's size unless told otherwise.

Camera conventions, checked by ``--self-check`` (emissive spheres at known points, their image
centroids against the projection, 256 samples: mean -0.007 / -0.001 px, at most 0.020 px; it fails past
0.05 px): Blender's camera looks down its -z axis with y up;
the OpenCV camera is that rotated by pi about x. Its pixel (i, j) covers raster [i, i + 1] x [j, j +
1] with the sensor's centre at (W / 2, H / 2), so in OpenCV's pixel-centre coordinates the principal
point is (W / 2 - 0.5, H / 2 - 0.5); fx = lens / sensor width * W (sensor fit horizontal, square
pixels).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # vo's writers of the layout (numpy only); bpy's venv lacks the project

from vo.eval.io import write_kitti_poses  # noqa: E402
from vo.geometry import inv_T  # noqa: E402
from vo.kitti_format import Calib, encode_depth, format_calib, format_times  # noqa: E402

FX = 718.856
BASELINE_M = 0.537
SENSOR_MM = 36.0


def _material(name, kind, scale, dark, bright, rough=0.7, seed=0.0):
    """A Principled BSDF whose base colour is a procedural texture between a ``dark`` and a
    ``bright`` colour, in metres of the object's coordinates (``scale``: features per metre):
    ``noise`` (fractal noise times a finer Voronoi pattern, blotches at every scale, as weathered
    plaster or asphalt), ``brick`` (bricks and mortar times noise) or ``wave`` (distorted bands)."""
    import bpy

    m = bpy.data.materials.new(name)
    m.use_nodes = True
    nt = m.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = rough
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (seed * 13.7, seed * 7.3, seed * 3.1)
    if kind in ("brick", "wave"):  # 2-D patterns of (x, y): turned to (z, y), the façades' plane
        mapping.inputs["Rotation"].default_value = (0.0, math.pi / 2, 0.0)
    nt.links.new(coord.outputs["Object"], mapping.inputs["Vector"])

    def ramp(out, lo=0.3, hi=0.7):
        r = nt.nodes.new("ShaderNodeValToRGB")
        r.color_ramp.elements[0].position, r.color_ramp.elements[1].position = lo, hi
        r.color_ramp.elements[0].color = (*dark, 1.0)
        r.color_ramp.elements[1].color = (*bright, 1.0)
        nt.links.new(out, r.inputs["Fac"])
        return r.outputs["Color"]

    def tex(kind_, scale_):
        t = nt.nodes.new({"noise": "ShaderNodeTexNoise", "voronoi": "ShaderNodeTexVoronoi",
                          "wave": "ShaderNodeTexWave", "brick": "ShaderNodeTexBrick"}[kind_])
        t.inputs["Scale"].default_value = scale_
        nt.links.new(mapping.outputs["Vector"], t.inputs["Vector"])
        return t

    def multiply(a, b, fac=1.0):
        mix = nt.nodes.new("ShaderNodeMixRGB")
        mix.blend_type = "MULTIPLY"
        mix.inputs["Fac"].default_value = fac
        nt.links.new(a, mix.inputs["Color1"])
        nt.links.new(b, mix.inputs["Color2"])
        return mix.outputs["Color"]

    fine = tex("voronoi", scale * 3.0)
    fine_col = nt.nodes.new("ShaderNodeValToRGB")
    fine_col.color_ramp.elements[0].color = (0.55, 0.55, 0.55, 1.0)
    nt.links.new(fine.outputs["Distance"], fine_col.inputs["Fac"])
    if kind == "brick":
        b = tex("brick", scale)
        b.inputs["Color1"].default_value = (*dark, 1.0)
        middle = tuple(0.5 * (x + y) for x, y in zip(dark, bright, strict=True))
        b.inputs["Color2"].default_value = (*middle, 1.0)
        b.inputs["Mortar"].default_value = (*bright, 1.0)
        b.inputs["Mortar Size"].default_value = 0.03
        base = b.outputs["Color"]
    elif kind == "wave":
        w = tex("wave", scale)
        w.inputs["Distortion"].default_value = 6.0
        w.inputs["Detail"].default_value = 6.0
        base = ramp(w.outputs["Fac"], 0.2, 0.8)
    else:
        n = tex("noise", scale)
        n.inputs["Detail"].default_value = 12.0
        n.inputs["Roughness"].default_value = 0.65
        base = ramp(n.outputs["Fac"])
    nt.links.new(multiply(base, fine_col.outputs["Color"]), bsdf.inputs["Base Color"])
    return m


def _box(name, centre, size, material):
    import bpy

    bpy.ops.mesh.primitive_cube_add(size=1.0, location=centre)
    ob = bpy.context.object
    ob.name = name
    ob.scale = size
    # The scale into the mesh: the textures' object coordinates are then metres, not box units.
    bpy.ops.object.transform_apply(location=False, rotation=False, scale=True)
    ob.data.materials.append(material)
    return ob


def path_pose(s: float) -> tuple[np.ndarray, float]:
    """The camera path at arc parameter ``s`` (m): position (x, y) on the ground plane (Blender x east,
    y north, z up) and heading (rad, 0 = north), a road that weaves and bends."""
    x = 2.0 * math.sin(s / 23.0) + 25.0 * (1.0 - math.cos(s / 90.0))
    y = s
    dx = 2.0 / 23.0 * math.cos(s / 23.0) + 25.0 / 90.0 * math.sin(s / 90.0)
    return np.array([x, y]), math.atan2(dx, 1.0)


def build_street(length_m: float, rng: np.random.Generator) -> None:
    import bpy

    mats = {
        "road": _material("road", "noise", 1.5, (0.05, 0.05, 0.05), (0.45, 0.44, 0.42), 0.9),
        "walk": _material("walk", "brick", 1.2, (0.25, 0.24, 0.22), (0.75, 0.73, 0.70), 0.8),
        "grass": _material("grass", "noise", 2.0, (0.03, 0.10, 0.02), (0.35, 0.50, 0.15), 0.9),
    }
    facades = [
        _material(f"brick{i}", "brick", float(rng.uniform(1.5, 3.0)),
                  tuple(rng.uniform(0.05, 0.2, 3)), tuple(rng.uniform(0.6, 0.9, 3)), 0.8, seed=i)
        for i in range(4)
    ] + [
        _material(f"plaster{i}", kind, float(rng.uniform(0.4, 1.5)),
                  tuple(rng.uniform(0.05, 0.25, 3)), tuple(rng.uniform(0.5, 0.9, 3)), 0.7, seed=10 + i)
        for i, kind in enumerate(("noise", "noise", "wave", "noise"))
    ]
    cars = [_material(f"car{i}", "noise", 2.0, tuple(rng.uniform(0.02, 0.2, 3)),
                      tuple(rng.uniform(0.4, 0.9, 3)), 0.4, seed=20 + i) for i in range(5)]
    # Ground: one big plane of grass, the road and the walks as thin boxes along the path's segments.
    bpy.ops.mesh.primitive_plane_add(size=4.0 * length_m, location=(0.0, length_m / 2, -0.02))
    bpy.context.object.data.materials.append(mats["grass"])
    step = 8.0
    for k, s in enumerate(np.arange(-20.0, length_m + 40.0, step)):
        (x, y), h = path_pose(s + step / 2)
        strips = ((0.0, 9.0, "road", 0.0), (-6.5, 4.0, "walk", 0.08), (6.5, 4.0, "walk", 0.08))
        for off, width, mat, z in strips:
            ob = _box(f"g{k}_{off}", (x + off * math.cos(h), y - off * math.sin(h), z - 0.05),
                      (width, step + 0.05, 0.1 + z), mats[mat])
            ob.rotation_euler = (0.0, 0.0, -h)
        # Façades on both sides, set back by a few metres, of varying depth and height.
        for side in (-1, 1):
            if rng.uniform() < 0.12:
                continue  # a gap between buildings
            back = float(rng.uniform(9.0, 13.0))
            depth = float(rng.uniform(6.0, 12.0))
            height = float(rng.uniform(6.0, 20.0))
            cx = x + side * (back + depth / 2) * math.cos(h)
            cy = y - side * (back + depth / 2) * math.sin(h)
            size = (depth, step * float(rng.uniform(0.8, 1.0)), height)
            ob = _box(f"f{k}_{side}", (cx, cy, height / 2), size, facades[int(rng.integers(len(facades)))])
            ob.rotation_euler = (0.0, 0.0, -h)
        # Parked boxes ("cars") and poles along the kerbs.
        for side in (-1, 1):
            if rng.uniform() < 0.5:
                off = side * float(rng.uniform(3.4, 3.9))
                along = float(rng.uniform(-2.0, 2.0))
                ob = _box(f"c{k}_{side}", (x + off * math.cos(h) + along * math.sin(h),
                                           y - off * math.sin(h) + along * math.cos(h), 0.75),
                          (1.8, 4.2, 1.5), cars[int(rng.integers(len(cars)))])
                ob.rotation_euler = (0.0, 0.0, -h + float(rng.normal(0.0, 0.05)))
            if rng.uniform() < 0.35:
                off = side * 5.0
                bpy.ops.mesh.primitive_cylinder_add(radius=0.12, depth=5.0, location=(
                    x + off * math.cos(h), y - off * math.sin(h), 2.5))
                bpy.context.object.data.materials.append(facades[int(rng.integers(4, 8))])
    # Far buildings beyond the rows, for the far field of the view.
    for i in range(40):
        s = float(rng.uniform(0.0, length_m + 150.0))
        (x, y), h = path_pose(s)
        side = 1 if rng.uniform() < 0.5 else -1
        d = float(rng.uniform(40.0, 120.0))
        size = tuple(float(v) for v in rng.uniform((10.0, 10.0, 15.0), (30.0, 30.0, 45.0)))
        ob = _box(f"far{i}", (x + side * d * math.cos(h), y - side * d * math.sin(h), size[2] / 2), size,
                  facades[int(rng.integers(len(facades)))])
        ob.rotation_euler = (0.0, 0.0, float(rng.uniform(0.0, math.pi)))


def setup_render(width: int, height: int, samples: int, seed: int, denoise: bool = False) -> None:
    import bpy

    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = samples
    sc.cycles.use_adaptive_sampling = False
    sc.cycles.use_denoising = denoise
    if denoise:
        sc.cycles.denoiser = "OPENIMAGEDENOISE"
        sc.cycles.denoising_input_passes = "RGB_ALBEDO_NORMAL"
    sc.cycles.seed = seed
    sc.cycles.max_bounces = 2
    sc.cycles.diffuse_bounces = 1
    sc.cycles.glossy_bounces = 1
    sc.cycles.transmission_bounces = 0
    sc.cycles.transparent_max_bounces = 0
    sc.cycles.caustics_reflective = False
    sc.cycles.caustics_refractive = False
    sc.render.use_persistent_data = True
    sc.render.resolution_x, sc.render.resolution_y = width, height
    sc.render.resolution_percentage = 100
    sc.render.pixel_aspect_x = sc.render.pixel_aspect_y = 1.0
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_mode = "BW"
    sc.render.image_settings.color_depth = "8"
    sc.view_settings.view_transform = "Standard"


def add_camera(width: int, fx: float = FX):
    import bpy

    cam = bpy.data.cameras.new("rig")
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = SENSOR_MM
    cam.lens = fx * SENSOR_MM / width
    cam.shift_x = cam.shift_y = 0.0
    cam.clip_start, cam.clip_end = 0.1, 2000.0
    ob = bpy.data.objects.new("rig", cam)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.scene.camera = ob
    return ob


def intrinsics(width: int, height: int, fx: float = FX) -> np.ndarray:
    return np.array([[fx, 0.0, width / 2 - 0.5], [0.0, fx, height / 2 - 0.5], [0.0, 0.0, 1.0]])


BLENDER_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
"""The Blender camera's axes in the OpenCV camera's: x right, y down, z forward -> x, y up, z back."""


def camera_poses(frames: int, rate_hz: float, speed_mps: float) -> np.ndarray:
    """(frames, 4, 4) T_w_c of the left camera, OpenCV axes, world = Blender's (z up)."""
    out = []
    for i in range(frames):
        t = i / rate_hz
        s = speed_mps * t + 1.5 * math.sin(0.35 * t)  # speeds up and slows down
        (x, y), h = path_pose(s)
        yaw = h + 0.05 * math.sin(0.8 * t)  # the driver's head, a little
        pitch = 0.01 * math.sin(1.3 * t)
        z = 1.65 + 0.02 * math.sin(2.1 * t)
        # The OpenCV camera along the heading: z_c = (sin h, cos h, 0), x_c = (cos h, -sin h, 0), y_c down.
        fwd = np.array([math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch), math.sin(pitch)])
        right = np.array([math.cos(yaw), -math.sin(yaw), 0.0])
        down = np.cross(fwd, right)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, (x, y, z)
        out.append(T)
    return np.array(out)


def render_view(cam_ob, T_w_c_cv: np.ndarray, path: Path) -> None:
    import bpy
    from mathutils import Matrix

    cam_ob.matrix_world = Matrix((T_w_c_cv @ BLENDER_FROM_CV).tolist())
    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def render_depth(cam_ob, T_w_c_cv: np.ndarray, scratch: Path) -> np.ndarray:
    """Cycles' depth pass (planar z, m; inf where no surface) of the view ``T_w_c_cv``, (h, w) float32.
    Needs ``setup_depth`` first."""
    import bpy
    from mathutils import Matrix

    cam_ob.matrix_world = Matrix((T_w_c_cv @ BLENDER_FROM_CV).tolist())
    sc = bpy.context.scene
    sc.render.filepath = str(scratch / "beauty.png")
    for f in scratch.glob("depth_*.exr"):
        f.unlink()
    bpy.ops.render.render(write_still=True)
    path = next(scratch.glob("depth_*.exr"))
    im = bpy.data.images.load(str(path))
    z = np.array(im.pixels[:], dtype=np.float32).reshape(im.size[1], im.size[0], im.channels)[::-1, :, 0]
    bpy.data.images.remove(im)
    return np.ascontiguousarray(z)


def setup_depth(scratch: Path) -> None:
    """One sample at each pixel's centre, and a compositor that writes the depth pass as OpenEXR."""
    import bpy

    sc = bpy.context.scene
    sc.cycles.samples = 1
    sc.render.filter_size = 0.01
    sc.view_layers[0].use_pass_z = True
    sc.use_nodes = True
    nt = sc.node_tree
    for node in list(nt.nodes):
        nt.nodes.remove(node)
    layers = nt.nodes.new("CompositorNodeRLayers")
    out = nt.nodes.new("CompositorNodeOutputFile")
    out.base_path = str(scratch)
    out.format.file_format = "OPEN_EXR"
    out.format.color_depth = "32"
    out.format.color_mode = "RGB"
    out.file_slots[0].path = "depth_"
    nt.links.new(layers.outputs["Depth"], out.inputs[0])


def write_kitti(out: Path, K: np.ndarray, poses: np.ndarray, rate_hz: float,
                baseline_m: float = BASELINE_M) -> None:
    """calib.txt, times.txt and poses/00.txt (``T_c0_ci``) through vo's writers of the layout."""
    seq = out / "sequences" / "00"
    P0 = np.hstack([K, np.zeros((3, 1))])
    P1 = P0.copy()
    P1[0, 3] = -K[0, 0] * baseline_m
    (seq / "calib.txt").write_text(format_calib(Calib(P0, P1, P0.copy(), P1.copy())))
    (seq / "times.txt").write_text(format_times(np.arange(len(poses)) / rate_hz))
    (out / "poses").mkdir(parents=True, exist_ok=True)
    write_kitti_poses(out / "poses" / "00.txt", inv_T(poses[0]) @ poses)


def self_check(width: int, height: int, samples: int) -> int:
    """Small emissive spheres at known camera-frame points on black: centroids against K's projection."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    setup_render(width, height, max(samples, 256), 0)
    bpy.context.scene.render.filter_size = 1.5
    world = bpy.data.worlds.new("black")
    world.color = (0.0, 0.0, 0.0)
    bpy.context.scene.world = world
    cam = add_camera(width)
    K = intrinsics(width, height)
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-8, 8, 12), rng.uniform(-2.0, 2.0, 12), rng.uniform(15, 30, 12)])
    emit = bpy.data.materials.new("emit")
    emit.use_nodes = True
    nt = emit.node_tree
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = 0.8
    nt.links.new(em.outputs["Emission"], nt.nodes["Material Output"].inputs["Surface"])
    T = np.eye(4)  # camera at the origin, OpenCV axes = world axes
    for p in pts:
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.04 * p[2] / 10, location=tuple(p), segments=96,
                                             ring_count=48)
        bpy.context.object.data.materials.append(emit)
    import tempfile

    import cv2

    path = Path(tempfile.mkdtemp()) / "check.png"
    bpy.context.scene.view_settings.view_transform = "Standard"
    render_view(cam, T, path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(float)
    uv = (K @ pts.T).T
    uv = uv[:, :2] / uv[:, 2:]
    errs = []
    for u, v in uv:
        iu, iv = int(round(u)), int(round(v))
        win = img[iv - 9:iv + 10, iu - 9:iu + 10]
        ys, xs = np.mgrid[iv - 9:iv + 10, iu - 9:iu + 10]
        w = win.sum()
        errs.append(((xs * win).sum() / w - u, (ys * win).sum() / w - v))
    errs = np.array(errs)
    for (u, v), e in zip(uv, errs, strict=True):
        print(f"  ({u:7.2f}, {v:6.2f}) {e[0]:+.4f} {e[1]:+.4f}")
    print(f"self-check: centroid - projection, mean ({errs[:, 0].mean():+.4f}, {errs[:, 1].mean():+.4f}) px, "
          f"max |e| {np.abs(errs).max():.4f} px over {len(errs)} spheres")
    return 0 if np.abs(errs).max() < 0.05 else 1  # a half-pixel slip would show as 0.5


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--rate-hz", type=float, default=10.0)
    ap.add_argument("--speed-mps", type=float, default=10.0)
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--width", type=int, default=1241)
    ap.add_argument("--height", type=int, default=376)
    ap.add_argument("--fx", type=float, default=FX, help="focal length, px (square pixels)")
    ap.add_argument("--baseline-m", type=float, default=BASELINE_M)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--denoise", action="store_true", help="OpenImageDenoise on every image")
    ap.add_argument("--depth", action="store_true", help="add depth_0/ to an existing output")
    ap.add_argument("--self-check", action="store_true")
    args = ap.parse_args()
    if args.self_check:
        return self_check(args.width, args.height, args.samples)
    if args.out is None:
        ap.error("--out is required")
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    setup_render(args.width, args.height, args.samples, args.seed, args.denoise)
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    sky.sky_type = "HOSEK_WILKIE"
    sky.sun_direction = (0.4, 0.3, 0.85)
    world.node_tree.links.new(sky.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = 0.6
    bpy.context.scene.world = world
    bpy.ops.object.light_add(type="SUN", rotation=(math.radians(40), 0.0, math.radians(35)))
    bpy.context.object.data.energy = 3.5
    bpy.context.object.data.angle = math.radians(2.0)
    poses = camera_poses(args.frames, args.rate_hz, args.speed_mps)
    length = float(np.sum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)))
    build_street(length + 60.0, np.random.default_rng(args.seed))
    cam = add_camera(args.width, args.fx)
    seq = args.out / "sequences" / "00"
    t0 = time.time()
    if args.depth:
        import tempfile

        import cv2

        scratch = Path(tempfile.mkdtemp())
        setup_depth(scratch)
        (seq / "depth_0").mkdir(exist_ok=True)
        for i, T in enumerate(poses):
            cv2.imwrite(str(seq / "depth_0" / f"{i:06d}.png"), encode_depth(render_depth(cam, T, scratch)))
            print(f"depth {i + 1}/{len(poses)} {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
        return 0
    for d in ("image_0", "image_1"):
        (seq / d).mkdir(parents=True, exist_ok=True)
    write_kitti(args.out, intrinsics(args.width, args.height, args.fx), poses, args.rate_hz, args.baseline_m)
    right = np.eye(4)
    right[0, 3] = args.baseline_m
    for i, T in enumerate(poses):
        for d, T_view in (("image_0", T), ("image_1", T @ right)):
            path = seq / d / f"{i:06d}.png"
            if not path.exists():
                # A new noise pattern for every image, as an animated seed gives: a seed held fixed
                # would repeat the same noise at the same pixels, a texture that does not move.
                bpy.context.scene.cycles.seed = args.seed * 1_000_003 + 2 * i + (d == "image_1")
                render_view(cam, T_view, path)
        print(f"frame {i + 1}/{len(poses)} {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

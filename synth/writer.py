"""Render a scene into the KITTI odometry layout (CONTRACT.md): atomic frames, resume, workers.

Per frame: left/right 8-bit gray PNGs, the left planar depth (uint16 PNG, metres * 256) and, when the
scene has a LIDAR, a Velodyne .bin scan. Per sequence: calib.txt, times.txt and scene.yaml first (so
that a resumed run can check it continues the same scene), poses/SS.txt, poses/SS_tum.txt and
manifest.json (SHA-256 of every file) last, when every frame is there.

Each file is written to a temporary name in its folder and renamed into place (``os.replace``); a
frame's ``image_0`` PNG is renamed last, then its record ``.progress/NNNNNN.sha256`` (the SHA-256 of
each of its files). ``--resume`` keeps a frame only when its record is there and every file still
has the recorded hash (a file truncated, damaged or missing since: the frame is rendered again); the
records go when the manifest is written. Every frame is a pure function of (scene, seed, frame
index, version), so frames rendered alone, by any worker, in any order, give the same bytes.

Within a process the work is pipelined: the OpenGL renders stay on the main thread, and one helper
thread applies the effects, casts the LIDAR scan (Embree), encodes (OpenCV releases the GIL) and
writes the previous frame. ``--workers N`` runs N such processes (spawn) on contiguous frame ranges.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from synth.effects import (
    STREAM_LIDAR,
    STREAM_NOISE_LEFT,
    STREAM_NOISE_RIGHT,
    any_image_effect,
    finish_image,
    frame_rng,
    subframe_times_s,
    vignetting_map,
)
from synth.rig import build_calib, camera_poses, ground_truth_poses, lidar_pose
from synth.scene import Scene
from vo import __version__
from vo.errors import InputError
from vo.eval.io import write_bytes_atomic, write_kitti_poses, write_text_atomic, write_tum_poses
from vo.kitti_format import encode_depth, format_calib, format_times, frame_name, sequence_dir

log = logging.getLogger(__name__)

def png_params(depth: bool) -> list[int]:
    """PNG encoder settings (deterministic, like every setting), the fastest that still compress well
    (kitti_urban at 1241x376): gray images with the SUB filter and run-length zlib level 1 (4.6 ms,
    2.3x smaller than raw), depth with the UP filter and zlib level 1 (1.9 ms, 50x smaller)."""
    import cv2

    if depth:
        return [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    return [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
            cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]

FRAME_DIRS = ("image_0", "image_1", "depth_0", "velodyne")
MANIFEST = "manifest.json"
PROGRESS_DIR = ".progress"
"""In the sequence folder while a render is unfinished: one record per complete frame."""


@dataclass
class FrameData:
    """One rendered frame before encoding."""

    index: int
    left: np.ndarray
    right: np.ndarray
    depth_m: np.ndarray
    scan_xyzr: np.ndarray | None


@dataclass
class RenderedViews:
    """The OpenGL output of one frame: sub-frame images of both cameras, depth at the frame time."""

    index: int
    t_s: float
    T_world_body: np.ndarray
    lefts: list
    rights: list
    depth_m: np.ndarray


@dataclass
class Timing:
    """Seconds spent per stage (for the benchmark): bare pyrender calls vs everything else."""

    render_s: float = 0.0
    lidar_s: float = 0.0
    effects_s: float = 0.0
    encode_write_s: float = 0.0
    loop_s: float = 0.0
    """Wall time of the frame loop (everything per frame, without the one-time set-up)."""
    frames: int = 0


def build_world_and_trajectory(scene: Scene, *, validate: bool = True):
    """The scene's world and trajectory (deterministic from the scene), checked geometrically."""
    from synth.trajectory import build_trajectory
    from synth.world import build_world

    world = build_world(scene)
    trajectory = build_trajectory(scene)
    if validate:
        from synth.scene_check import validate_scene_geometry

        validate_scene_geometry(scene, world, trajectory)
    return world, trajectory


class FrameFinisher:
    """The non-OpenGL part of a frame: image effects, LIDAR scan, encoding, atomic writes. Lives in
    the rendering process (run by a helper thread) or in a helper process (see FrameRenderer)."""

    def __init__(self, scene: Scene, collision_mesh, face_reflectance):
        self.scene = scene
        self.scanner = None
        if scene.lidar is not None:
            from synth.lidar import LidarScanner

            self.scanner = LidarScanner(collision_mesh, face_reflectance, scene.lidar)
        self.vignette = vignetting_map(scene.effects, scene.rig)
        self.timing = Timing()

    def finish(self, views: RenderedViews) -> FrameData:
        """Image effects and the LIDAR scan of rendered views."""
        scene, index, t_s, lefts, rights = self.scene, views.index, views.t_s, views.lefts, views.rights
        t0 = time.perf_counter()
        if any_image_effect(scene.effects):
            left = finish_image(lefts, scene.effects, t_s, frame_rng(scene.seed, index, STREAM_NOISE_LEFT),
                                self.vignette)
            right = finish_image(rights, scene.effects, t_s, frame_rng(scene.seed, index, STREAM_NOISE_RIGHT),
                                 self.vignette)
        else:
            left, right = lefts[0], rights[0]
        t1 = time.perf_counter()
        scan = None
        if self.scanner is not None:
            scan = self.scanner.scan(lidar_pose(scene.lidar, views.T_world_body),
                                     frame_rng(scene.seed, index, STREAM_LIDAR))
        t2 = time.perf_counter()
        self.timing.effects_s += t1 - t0
        self.timing.lidar_s += t2 - t1
        self.timing.frames += 1
        return FrameData(index, left, right, views.depth_m, scan)

    def finish_and_write(self, views: RenderedViews, seq_dir: Path) -> tuple[int, Timing]:
        """Finish frame ``views.index`` and write its files (image_0 last); returns the index and this
        call's stage timings."""
        before = Timing(**{k: getattr(self.timing, k) for k in ("effects_s", "lidar_s", "encode_write_s")})
        frame = self.finish(views)
        t0 = time.perf_counter()
        write_frame(Path(seq_dir), encode_frame(frame), frame.index)
        self.timing.encode_write_s += time.perf_counter() - t0
        spent = Timing(effects_s=self.timing.effects_s - before.effects_s,
                       lidar_s=self.timing.lidar_s - before.lidar_s,
                       encode_write_s=self.timing.encode_write_s - before.encode_write_s, frames=1)
        return views.index, spent


class FrameRenderer:
    """Everything needed to render any frame of a scene: one persistent renderer, and a finisher
    (effects, LIDAR, encoding, writing) in this process or, with ``helper_process``, in another."""

    def __init__(self, scene: Scene, world, trajectory, *, helper_process: bool = False):
        from synth.render import Renderer

        self.scene = scene
        self.trajectory = trajectory
        self.timing = Timing()
        self.pool = None
        self.finisher = None
        if helper_process:
            # the finisher's work (Embree and numpy hold the GIL) runs on the other core, in a
            # process started now, while the renderer starts here
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(
                max_workers=1, mp_context=mp.get_context("spawn"), initializer=_finisher_init,
                initargs=(scene, np.asarray(world.collision_mesh.vertices),
                          np.asarray(world.collision_mesh.faces), np.asarray(world.face_reflectance)),
            )
            self.pool.submit(int, 0)
        else:
            self.finisher = FrameFinisher(scene, world.collision_mesh, world.face_reflectance)
        self.renderer = Renderer(world.render_meshes, scene.rig, cull_back_faces=True,
                                 supersample=scene.effects.supersample)

    @property
    def scanner(self):
        return None if self.finisher is None else self.finisher.scanner

    def close(self) -> None:
        self.renderer.close()
        if self.pool is not None:
            self.pool.shutdown(wait=True)
            self.pool = None

    def _render(self, T_world_cam: np.ndarray, depth: bool = True):
        t0 = time.perf_counter()
        out = self.renderer.render(T_world_cam, depth=depth)
        self.timing.render_s += time.perf_counter() - t0
        return out

    def render_frame(self, index: int) -> FrameData:
        """Everything of frame ``index``: rendered views, image effects, LIDAR scan (in this process)."""
        if self.finisher is None:
            raise RuntimeError("render_frame needs the in-process finisher (helper_process=False)")
        return self.finisher.finish(self.render_views(index))

    def render_views(self, index: int) -> RenderedViews:
        """The OpenGL part of a frame (call from the thread that created the renderer)."""
        scene = self.scene
        t_s = index / float(scene.rate_hz)
        T_world_body = self.trajectory.pose_at(t_s)
        T_world_cam0, T_world_cam1 = camera_poses(scene.rig, T_world_body)
        times_s = subframe_times_s(scene.effects, t_s)
        if times_s.size == 1:
            left, depth = self._render(T_world_cam0)
            right, _ = self._render(T_world_cam1, depth=False)
            lefts, rights = [left], [right]
        else:
            T_sub_cam0, T_sub_cam1 = camera_poses(scene.rig, self.trajectory.poses_at(times_s))
            lefts, rights, depth = [], [], None
            for k in range(times_s.size):
                at_frame_time = bool(times_s[k] == t_s)
                g, d = self._render(T_sub_cam0[k], depth=at_frame_time)
                lefts.append(g)
                if at_frame_time:
                    depth = d
                rights.append(self._render(T_sub_cam1[k], depth=False)[0])
            if depth is None:  # an even number of sub-frames: depth at the frame time itself
                depth = self._render(T_world_cam0)[1]
        return RenderedViews(index, t_s, T_world_body, lefts, rights, depth)

    def render_and_write(self, frames: list[int], seq_dir: Path, done: Callable[[int], None]) -> None:
        """Render ``frames`` into ``seq_dir``, calling ``done(i)`` as each frame becomes complete.

        Pipelined: while OpenGL renders frame i+1 here, the finisher (a helper thread, or the helper
        process) applies the effects, casts the LIDAR scan, encodes and writes frame i.
        """
        from collections import deque
        from concurrent.futures import ThreadPoolExecutor

        t_loop = time.perf_counter()
        thread_pool = None
        try:
            if self.pool is not None:
                submit = lambda views: self.pool.submit(_finisher_run, views, str(seq_dir))  # noqa: E731
            else:
                thread_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="synth-write")
                submit = lambda views: thread_pool.submit(  # noqa: E731
                    self.finisher.finish_and_write, views, seq_dir)
            queue: deque = deque()

            def collect() -> None:
                index, spent = queue.popleft().result()
                if self.pool is not None:  # the in-process finisher keeps its own totals
                    for k in ("effects_s", "lidar_s", "encode_write_s"):
                        setattr(self.timing, k, getattr(self.timing, k) + getattr(spent, k))
                done(index)

            for i in frames:
                queue.append(submit(self.render_views(i)))
                while len(queue) > 1 or (queue and queue[0].done()):
                    collect()
            while queue:
                collect()
        finally:
            if thread_pool is not None:
                thread_pool.shutdown(wait=True)
            self.timing.loop_s += time.perf_counter() - t_loop
            if self.finisher is not None:
                for k in ("effects_s", "lidar_s", "encode_write_s"):
                    setattr(self.timing, k, getattr(self.finisher.timing, k))
            self.timing.frames = self.timing.frames + len(frames)


def encode_png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", img, png_params(depth=img.dtype == np.uint16))
    if not ok:  # pragma: no cover - only on an OpenCV failure
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def encode_frame(frame: FrameData) -> dict[str, bytes]:
    """``{"image_0/NNNNNN.png": bytes, ...}`` for one frame; image_0 comes last (written last)."""
    name = frame_name(frame.index)
    files = {
        f"image_1/{name}.png": encode_png(frame.right),
        f"depth_0/{name}.png": encode_png(encode_depth(frame.depth_m)),
    }
    if frame.scan_xyzr is not None:
        from synth.lidar import scan_bytes

        files[f"velodyne/{name}.bin"] = scan_bytes(frame.scan_xyzr)
    files[f"image_0/{name}.png"] = encode_png(frame.left)
    return files


def write_frame(seq_dir: Path, files: dict[str, bytes], index: int) -> None:
    """Write frame ``index``'s files (dict order: image_0 last), then its record of their SHA-256."""
    for rel, data in files.items():
        write_bytes_atomic(seq_dir / rel, data)
    record = "".join(f"{hashlib.sha256(data).hexdigest()}  {rel}\n" for rel, data in sorted(files.items()))
    write_text_atomic(seq_dir / PROGRESS_DIR / f"{frame_name(index)}.sha256", record)


def frame_files(index: int, with_lidar: bool) -> list[str]:
    """The files of frame ``index``, relative to the sequence folder."""
    name = frame_name(index)
    return [f"{d}/{name}{'.bin' if d == 'velodyne' else '.png'}"
            for d in ("image_0", "image_1", "depth_0") + (("velodyne",) if with_lidar else ())]


def complete_frames(seq_dir: Path, frames: int, with_lidar: bool,
                    known: dict[str, str] | None = None) -> set[int]:
    """Indices of frames whose record is there and whose files all still have the recorded SHA-256
    (each file is read: a truncated or otherwise damaged file makes its frame incomplete). ``known``:
    more recorded hashes ``{path in the sequence folder: SHA-256}`` (a finished render's manifest)."""
    done = set()
    for i in range(frames):
        expected = frame_files(i, with_lidar)
        recorded = {rel: known[rel] for rel in expected if rel in (known or {})}
        try:
            lines = (seq_dir / PROGRESS_DIR / f"{frame_name(i)}.sha256").read_text().splitlines()
        except (OSError, UnicodeDecodeError):
            lines = []
        for line in lines:
            digest, _, rel = line.partition("  ")
            recorded[rel] = digest
        if sorted(recorded) != sorted(expected):
            continue
        damaged = [rel for rel in expected
                   if not (seq_dir / rel).is_file() or sha256_file(seq_dir / rel) != recorded[rel]]
        if damaged:
            log.warning("frame %d: %s %s since it was written: rendering it again", i, ", ".join(damaged),
                        "differs" if len(damaged) == 1 else "differ")
            continue
        done.add(i)
    return done


def scene_yaml_text(scene: Scene) -> str:
    return yaml.safe_dump(scene.resolved, sort_keys=False, default_flow_style=None, width=100)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read_manifest(root: Path) -> dict:
    path = root / MANIFEST
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read manifest: {e}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: manifest is not a JSON object")
    return data


def sequence_files(root: Path, seq_dir: Path, sequence: str) -> list[Path]:
    """The files of a sequence (not hidden ones: temporary files, progress records)."""
    files = sorted(p for p in seq_dir.rglob("*") if p.is_file()
                   and not any(part.startswith(".") for part in p.relative_to(seq_dir).parts))
    files += [root / "poses" / f"{sequence}.txt", root / "poses" / f"{sequence}_tum.txt"]
    return files


def write_manifest(root: Path, scene: Scene, sequence: str, seq_dir: Path) -> dict:
    """Merge this sequence's entry (seed, frames, SHA-256 of each of its files) into manifest.json."""
    manifest = _read_manifest(root)
    entry = {
        "scene": scene.name,
        "seed": int(scene.seed),
        "frames": int(scene.frames),
        "rate_hz": float(scene.rate_hz),
        "files": {
            p.relative_to(root).as_posix(): sha256_file(p) for p in sequence_files(root, seq_dir, sequence)
        },
    }
    sequences = dict(manifest.get("sequences", {}))
    sequences[sequence] = entry
    manifest = {"generator": "synthvo", "version": __version__, "sequences": dict(sorted(sequences.items()))}
    write_text_atomic(root / MANIFEST, json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    return manifest


def _pose_paths(root: Path, sequence: str) -> list[Path]:
    return [root / "poses" / f"{sequence}.txt", root / "poses" / f"{sequence}_tum.txt"]


def _first_difference(old_text: str, new_text: str) -> str:
    """``": KEY is A there, B now"`` for the first dotted key where two resolved scene.yaml texts
    differ (for the resume refusal's line), or "" when they cannot be compared key by key."""
    import yaml

    def first(a, b, key=""):
        if isinstance(a, dict) and isinstance(b, dict):
            for k in list(a) + [k for k in b if k not in a]:
                if a.get(k, "<absent>") != b.get(k, "<absent>"):
                    return first(a.get(k, "<absent>"), b.get(k, "<absent>"), f"{key}.{k}" if key else str(k))
            return None
        return key, a, b

    try:
        found = first(yaml.safe_load(old_text), yaml.safe_load(new_text))
    except yaml.YAMLError:
        return ""
    if not found:
        return ""
    key, a, b = found
    return f": {key} is {a!r:.60} there, {b!r:.60} now"


def _sequence_exists(root: Path, seq_dir: Path, sequence: str) -> bool:
    has_frames = seq_dir.exists() and any(seq_dir.iterdir())
    return has_frames or any(p.exists() for p in _pose_paths(root, sequence))


def _prepare_directory(root: Path, seq_dir: Path, sequence: str, scene: Scene, *, resume: bool,
                       force: bool) -> None:
    poses = _pose_paths(root, sequence)
    exists = _sequence_exists(root, seq_dir, sequence)
    if exists and resume:
        yaml_path = seq_dir / "scene.yaml"
        if not yaml_path.is_file():
            raise InputError(f"{seq_dir}: cannot resume: no scene.yaml (not a sequence rendered by synth)")
        there, now = yaml_path.read_text(), scene_yaml_text(scene)
        if there != now:
            raise InputError(f"{yaml_path}: cannot resume: the scene (or seed, frames, --set) differs"
                             f"{_first_difference(there, now)}")
        ours = {"calib.txt", "times.txt", "scene.yaml"}
        ours.update(f for i in range(scene.frames) for f in frame_files(i, scene.lidar is not None))
        stray = [p for p in sequence_files(root, seq_dir, sequence)
                 if p.parent != root / "poses" and p.relative_to(seq_dir).as_posix() not in ours]
        if stray:  # the manifest would list it as this render's
            raise InputError(f"{stray[0]}: not a file of this render ({len(stray)} such): cannot resume with "
                             "it there; remove it, or --force to render the sequence again")
        for p in poses:  # written again at the end
            p.unlink(missing_ok=True)
        for d in FRAME_DIRS + (PROGRESS_DIR,):  # left-over temporary files of the interrupted run
            for tmp in (seq_dir / d).glob(".*.tmp") if (seq_dir / d).is_dir() else ():
                tmp.unlink()
        _drop_manifest_entry(root, sequence)
        return
    if exists and not force:
        raise InputError(f"{seq_dir}: sequence exists; use --force to overwrite or --resume to continue")
    if exists:
        log.info("--force: removing %s", seq_dir)
        if seq_dir.exists():
            shutil.rmtree(seq_dir)
        for p in poses:
            p.unlink(missing_ok=True)
    _drop_manifest_entry(root, sequence)  # until this render completes, the manifest does not list it


def _drop_manifest_entry(root: Path, sequence: str) -> None:
    manifest = _read_manifest(root)
    sequences = dict(manifest.get("sequences", {}))
    if sequence not in sequences:
        return
    del sequences[sequence]
    if sequences:
        manifest["sequences"] = sequences
        write_text_atomic(root / MANIFEST, json.dumps(manifest, indent=1, sort_keys=False) + "\n")
    else:
        (root / MANIFEST).unlink()


def render_sequence(
    scene: Scene,
    root: str | os.PathLike,
    sequence: str = "00",
    *,
    workers: int = 1,
    resume: bool = False,
    force: bool = False,
    quiet: bool = False,
    world=None,
    trajectory=None,
    max_new_frames: int | None = None,
    on_frame: Callable[[int], None] | None = None,
    helper_process: bool = False,
) -> Timing:
    """Render ``scene`` into ``root/sequences/SEQUENCE`` (KITTI layout) and return stage timings.

    ``world``/``trajectory`` default to the scene's own (built and geometrically validated here).
    ``max_new_frames`` stops after that many newly rendered frames without writing poses or the
    manifest, exactly as an interrupted run would (for tests); ``--resume`` then finishes it.
    ``helper_process``: effects, LIDAR, encoding and writing in a helper process instead of a helper
    thread, so that this one only renders (one worker only). Output bytes do not depend on it. Off by
    default: on 2 cores the thread was faster (kitti_urban, 100 frames: +6 % vs +26 % over the bare
    render calls), the process pays ~2 s of start-up and 3 MB of pickling per frame.
    """
    from vo.cliutil import progress

    root = Path(root)
    if workers < 1:
        raise InputError(f"--workers {workers}: must be at least 1")
    if root.exists() and not root.is_dir():
        raise InputError(f"--out {root}: not a directory")
    seq_dir = sequence_dir(root, sequence)
    if not (resume or force) and _sequence_exists(root, seq_dir, sequence):  # before the costly world build
        raise InputError(f"{seq_dir}: sequence exists; use --force to overwrite or --resume to continue")
    known = {}
    if resume:  # a finished render's manifest records its frames too (it is dropped until done)
        files = _read_manifest(root).get("sequences", {}).get(sequence, {}).get("files", {})
        prefix = seq_dir.relative_to(root).as_posix() + "/"
        known = {rel[len(prefix):]: digest for rel, digest in files.items() if rel.startswith(prefix)}
    if world is None or trajectory is None:
        built_world, built_trajectory = build_world_and_trajectory(scene)
        world = built_world if world is None else world
        trajectory = built_trajectory if trajectory is None else trajectory
    _prepare_directory(root, seq_dir, sequence, scene, resume=resume, force=force)
    times_s = scene.frame_times_s()
    try:
        for d in FRAME_DIRS[:3] + (("velodyne",) if scene.lidar is not None else ()) + (PROGRESS_DIR,):
            (seq_dir / d).mkdir(parents=True, exist_ok=True)
        (root / "poses").mkdir(parents=True, exist_ok=True)
        write_text_atomic(seq_dir / "calib.txt", format_calib(build_calib(scene.rig, scene.lidar)))
        write_text_atomic(seq_dir / "times.txt", format_times(times_s))
        write_text_atomic(seq_dir / "scene.yaml", scene_yaml_text(scene))
    except OSError as e:
        raise InputError(f"--out {root}: cannot write the sequence: {e.strerror or e}") from None

    done = complete_frames(seq_dir, scene.frames, scene.lidar is not None, known) if resume else set()
    pending = [i for i in range(scene.frames) if i not in done]
    if done:
        log.info("resuming: %d of %d frames already complete", len(done), scene.frames)
    interrupted = max_new_frames is not None and max_new_frames < len(pending)
    if max_new_frames is not None:
        pending = pending[:max_new_frames]

    timing = Timing()
    bar = progress(None, total=len(pending), desc=f"render {sequence}", quiet=quiet)
    try:
        if workers == 1 or len(pending) <= 1:
            timing = _render_frames_here(scene, world, trajectory, seq_dir, pending, bar, on_frame,
                                         helper_process)
        else:
            _render_frames_in_workers(scene, world, trajectory, seq_dir, pending, workers, bar, on_frame)
    finally:
        bar.close()
    if interrupted:
        return timing

    T_world_cam0, _ = camera_poses(scene.rig, trajectory.poses_at(times_s))
    T_c0_ci = ground_truth_poses(T_world_cam0)
    write_kitti_poses(root / "poses" / f"{sequence}.txt", T_c0_ci)
    write_tum_poses(root / "poses" / f"{sequence}_tum.txt", times_s, T_c0_ci)
    write_manifest(root, scene, sequence, seq_dir)
    shutil.rmtree(seq_dir / PROGRESS_DIR, ignore_errors=True)  # the manifest holds every hash now
    log.info("wrote %d frames to %s", scene.frames, seq_dir)
    return timing


def _render_frames_here(scene, world, trajectory, seq_dir, frames, bar, on_frame, helper_process) -> Timing:
    if not frames:
        return Timing()
    fr = FrameRenderer(scene, world, trajectory, helper_process=helper_process)

    def done(i: int) -> None:
        bar.update(1)
        if on_frame is not None:
            on_frame(i)

    try:
        fr.render_and_write(frames, seq_dir, done)
    finally:
        fr.close()
    return fr.timing


# --- the helper process of a single-process render ---------------------------------------------------

_FINISHER: dict = {}


def _finisher_init(scene, vertices, faces, face_reflectance) -> None:
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    _FINISHER["f"] = FrameFinisher(scene, mesh, face_reflectance)


def _finisher_run(views: RenderedViews, seq_dir: str) -> tuple[int, Timing]:
    return _FINISHER["f"].finish_and_write(views, Path(seq_dir))


# --- worker processes (spawn): one renderer per process, created once -------------------------------

_WORKER: dict = {}


def _worker_init(scene, world, trajectory, seq_dir) -> None:
    _WORKER["fr"] = FrameRenderer(scene, world, trajectory)
    _WORKER["seq_dir"] = Path(seq_dir)


def _worker_run(frames: list[int]) -> list[int]:
    fr: FrameRenderer = _WORKER["fr"]
    fr.render_and_write(frames, _WORKER["seq_dir"], lambda i: None)
    return frames


def frame_chunks(frames: list[int], workers: int) -> list[list[int]]:
    """Contiguous ranges of ``frames``, about four per worker (load balancing, frequent progress)."""
    size = max(1, -(-len(frames) // (4 * workers)))
    return [frames[k : k + size] for k in range(0, len(frames), size)]


def _render_frames_in_workers(scene, world, trajectory, seq_dir, frames, workers, bar, on_frame) -> None:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    chunks = frame_chunks(frames, workers)
    with ctx.Pool(min(workers, len(chunks)), initializer=_worker_init,
                  initargs=(scene, world, trajectory, str(seq_dir))) as pool:
        for done in pool.imap_unordered(_worker_run, chunks):
            bar.update(len(done))
            if on_frame is not None:
                for i in done:
                    on_frame(i)

"""``synth check``: a manifest check and a geometric self-check of any sequence in the KITTI layout.

First, for a sequence synth wrote: an unfinished render (progress records, no manifest entry yet)
is reported as such, with the command that continues it; then ``files``: every file of the
sequence against its SHA-256 in manifest.json (a missing, changed or unlisted file fails the check,
named, and the geometric checks do not run on it). Then three geometric checks, each reporting in
one line what it compared, its threshold and the margin, and its raw figures (``--json``):

(a) ``motion``: the ground-truth relative pose, the depth of frame i and the intrinsics warp frame i+1
    onto frame i with a small photometric error; the best of 12 slightly perturbed poses (each DoF
    moved by about 4 px of image motion, both signs) must do clearly worse: ratio perturbed / true.
    Sampling the error at +-1 px along each DoF locates the photometric minimum (a parabola per DoF);
    for sequences this generator wrote it must lie within 0.25 px of the ground truth (this catches a
    pose file shifted by one frame wherever the motion is not uniform).
    Without depth_0 (real KITTI) the depth comes from stereo matching (OpenCV SGBM) of the pair.
(b) ``stereo``: P1 explains the right image: warping it onto the left with depth_0 and the baseline
    from calib.txt; the baseline scale that fits best must be 1 to within 0.25 px of disparity (a
    wrong baseline shows as its ratio to the true one).
(c) ``lidar``: scans moved into camera 0 with ``Tr`` and projected with P0 land on depth_0: median
    absolute depth difference (mm) and the fraction within 10 cm, away from depth edges.

A check is skipped, with the reason, when the sequence lacks what it needs. Any failed check makes
:func:`run_check` raise :class:`vo.errors.CheckFailed` with the figures (exit code 1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vo.errors import CheckFailed, InputError
from vo.geometry import inv_T, make_T, so3_exp
from vo.kitti_format import (
    Calib,
    cameras_there,
    check_png_chunks,
    frame_name,
    read_calib,
    read_depth,
    read_gray,
    read_times,
    read_velodyne,
    sequence_dir,
    sequences_there,
)

log = logging.getLogger(__name__)

MOTION_MIN_RATIO = 1.5
"""(a): the best perturbed pose must have at least this times the photometric error of the GT pose."""
STEREO_MAX_DISPARITY_ERR_PX = 0.25
"""(b): the best-fitting baseline scale s must be 1 to within 0.25 px of disparity: |s - 1| times the
median disparity of the compared pixels (1 % at KITTI's typical 25 px, 6 % indoors at 4 px)."""
LIDAR_MAX_MEDIAN_MM = 30.0
LIDAR_MIN_FRACTION_10CM = 0.85
PERTURB_PX = 4.0
"""Size of the pose perturbations of the ratio test in (a), in pixels of image motion."""
OPTIMUM_STEP_PX = 1.0
"""Step of the optimality probe in (a): the photometric error is sampled at +-1 px along each DoF."""
OPTIMUM_MAX_OFFSET_PX = 0.25
"""(a), for sequences this generator wrote (manifest.json): the photometric minimum along every DoF
must lie within 0.25 px of the ground-truth pose. Foreign data (real KITTI, whose GT is good to a few
centimetres, i.e. pixels) gets the ratio test only and the offset as a figure."""
GRADIENT_MIN_DN = 4.0
"""Pixels whose image gradient is below this (gray levels per pixel) carry no photometric information."""


@dataclass
class CheckResult:
    name: str
    status: str  # "pass", "FAIL" or "skipped"
    figures: dict = field(default_factory=dict)
    note: str = ""
    summary: str = ""
    """What was compared, the threshold and the margin, in words (one line)."""
    thresholds: dict = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        return self.status == "FAIL"


@dataclass
class Sequence:
    """What a sequence folder holds (only what the checks need)."""

    root: Path
    name: str
    dir: Path
    calib: Calib
    frames: int
    poses: np.ndarray | None
    has_depth: bool
    has_velodyne: bool
    synthetic: bool = False
    """Written by this generator (manifest.json says so): its ground truth claims to be exact."""

    def image(self, cam: int, i: int) -> np.ndarray:
        return read_gray(self.dir / f"image_{cam}" / f"{frame_name(i)}.png")

    def depth(self, i: int) -> np.ndarray:
        return read_depth(self.dir / "depth_0" / f"{frame_name(i)}.png")

    def scan(self, i: int) -> np.ndarray:
        return read_velodyne(self.dir / "velodyne" / f"{frame_name(i)}.bin")


def _colour_pair_hint(seq_dir: Path) -> str:
    """What to say when the gray pair is not there but KITTI's colour pair is."""
    if (2, 3) not in cameras_there(seq_dir)[1]:
        return ""
    return ("; image_2/ and image_3/ are there (KITTI's colour pair): synth check reads the gray pair; "
            "vo run --cameras 2,3 runs on the colour one")


def open_sequence(root: str | Path, sequence: str = "00") -> Sequence:
    from vo.eval.io import read_kitti_poses

    root = Path(root)
    seq_dir = sequence_dir(root, sequence)
    if not seq_dir.is_dir():
        raise InputError(f"{seq_dir}: no such sequence folder{sequences_there(root)}")
    calib = read_calib(seq_dir / "calib.txt")
    if calib.P1 is None:  # synth writes P0..P3; the stereo check needs P1
        raise InputError(f"{seq_dir / 'calib.txt'}: missing key P1")
    left = sorted((seq_dir / "image_0").glob("*.png"))
    if not left:
        raise InputError(f"{seq_dir / 'image_0'}: no images{_colour_pair_hint(seq_dir)}")
    frames = len(left)
    for k, p in enumerate(left):
        if p.stem != frame_name(k):
            raise InputError(f"{p}: expected frame {frame_name(k)}.png (frames must be numbered from 000000)")
    times_path = seq_dir / "times.txt"
    if times_path.exists():
        n_t = read_times(times_path).shape[0]
        if n_t != frames:
            raise InputError(f"{times_path}: {n_t} timestamps for {frames} frames")
    pose_path = root / "poses" / f"{sequence}.txt"
    poses = read_kitti_poses(pose_path) if pose_path.exists() else None
    has_depth = all((seq_dir / "depth_0" / f"{frame_name(i)}.png").exists() for i in range(frames))
    has_velo = all((seq_dir / "velodyne" / f"{frame_name(i)}.bin").exists() for i in range(frames))
    return Sequence(root, sequence, seq_dir, calib, frames, poses, has_depth, has_velo,
                    synthetic=_written_by_synth(root, sequence))


def _written_by_synth(root: Path, sequence: str) -> bool:
    import json

    try:
        manifest = json.loads((root / "manifest.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(manifest, dict) and manifest.get("generator") == "synthvo" and sequence in manifest.get(
        "sequences", {})


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    from scipy.ndimage import map_coordinates

    return map_coordinates(img.astype(np.float32), [v, u], order=1, mode="nearest")


def _informative_pixels(img: np.ndarray, depth: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v) with valid depth and a strong enough image gradient, on a grid."""
    import cv2

    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mask = (np.hypot(gx, gy) >= GRADIENT_MIN_DN) & (depth > 0)
    mask[:2], mask[-2:], mask[:, :2], mask[:, -2:] = False, False, False, False
    sub = np.zeros_like(mask)
    sub[::step, ::step] = True
    v, u = np.nonzero(mask & sub)
    return u.astype(np.float64), v.astype(np.float64)


def photometric_error(
    I_ref: np.ndarray, I_tgt: np.ndarray, K: np.ndarray, T_tgt_ref: np.ndarray, u: np.ndarray, v: np.ndarray,
    z: np.ndarray,
) -> float:
    """Mean absolute gray-level difference between ``I_ref`` at (u, v) and ``I_tgt`` where those pixels
    land (depth ``z`` in the reference camera, motion ``T_tgt_ref``), after fitting an affine
    brightness change ``I_tgt ~ a I_ref + b`` (exposure changes); the worst 10 % (occlusions) are
    left out. NaN when too few pixels land inside the target image."""
    X = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    Xt = X @ T_tgt_ref[:3, :3].T + T_tgt_ref[:3, 3]
    ok = Xt[:, 2] > 1e-3
    ut = K[0, 0] * Xt[:, 0] / np.where(ok, Xt[:, 2], 1) + K[0, 2]
    vt = K[1, 1] * Xt[:, 1] / np.where(ok, Xt[:, 2], 1) + K[1, 2]
    h, w = I_tgt.shape
    ok &= (ut >= 0) & (ut <= w - 1) & (vt >= 0) & (vt <= h - 1)
    if ok.sum() < 50:
        return float("nan")
    ref = I_ref[v[ok].astype(int), u[ok].astype(int)].astype(np.float64)
    tgt = _bilinear(I_tgt, ut[ok], vt[ok]).astype(np.float64)
    a, b = _affine_brightness(ref, tgt)
    err = np.abs(tgt - (a * ref + b))
    err.sort()
    return float(err[: max(1, int(0.9 * err.size))].mean())


def _affine_brightness(ref: np.ndarray, tgt: np.ndarray) -> tuple[float, float]:
    """Least-squares ``tgt ~ a ref + b``, refitted once without the worst 20 % (occlusions)."""
    A = np.column_stack([ref, np.ones_like(ref)])
    coef = np.linalg.lstsq(A, tgt, rcond=None)[0]
    res = np.abs(tgt - A @ coef)
    keep = res <= np.percentile(res, 80)
    if keep.sum() >= 10:
        coef = np.linalg.lstsq(A[keep], tgt[keep], rcond=None)[0]
    return float(coef[0]), float(coef[1])


def _perturbations(K: np.ndarray, median_depth_m: float, size_px: float) -> dict[tuple[int, int], np.ndarray]:
    """Small motions ``{(dof, sign): T}``: rotation about each axis by ``size_px / f`` radians (dof 0-2)
    and translation along each axis by ``size_px * median depth / f`` metres (dof 3-5; three times
    that along z, since forward motion moves pixels less), both signs."""
    f = float(K[0, 0])
    out = {}
    for axis in range(3):
        for sign in (-1, 1):
            w = np.zeros(3)
            w[axis] = sign * size_px / f
            out[(axis, sign)] = make_T(so3_exp(w), np.zeros(3))
            t = np.zeros(3)
            t[axis] = sign * size_px * median_depth_m / f * (3.0 if axis == 2 else 1.0)
            out[(3 + axis, sign)] = make_T(np.eye(3), t)
    return out


def _minimum_offset(e_minus: float, e0: float, e_plus: float) -> float:
    """Where the parabola through (-1, e_minus), (0, e0), (1, e_plus) has its minimum (in steps);
    ``inf`` when it has none (the GT pose is not near a minimum along that direction)."""
    curvature = e_minus - 2.0 * e0 + e_plus
    if not np.isfinite(curvature) or curvature <= 0:
        return float("inf")
    return float(0.5 * (e_minus - e_plus) / curvature)


def stereo_depth(left: np.ndarray, right: np.ndarray, calib: Calib) -> np.ndarray:
    """Depth (metres, 0 = unknown) from OpenCV semi-global matching, for sequences without depth_0."""
    import cv2

    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=128, blockSize=5, P1=8 * 25, P2=32 * 25,
                                    uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
                                    mode=cv2.STEREO_SGBM_MODE_SGBM)
    disp = matcher.compute(left, right).astype(np.float32) / 16.0
    depth = np.zeros_like(disp)
    good = disp > 1.0
    depth[good] = calib.P1[0, 0] * calib.baseline_m / disp[good]
    return depth


def _pairs(frames: int, max_pairs: int) -> list[int]:
    if frames < 2:
        return []
    return sorted(set(np.linspace(0, frames - 2, min(max_pairs, frames - 1)).round().astype(int).tolist()))


def check_motion(seq: Sequence, max_pairs: int = 8) -> CheckResult:
    if seq.poses is None:
        return CheckResult("motion", "skipped", note=f"no {seq.root / 'poses' / (seq.name + '.txt')}")
    if seq.frames < 2:
        return CheckResult("motion", "skipped", note="fewer than 2 frames")
    if seq.poses.shape[0] != seq.frames:
        return CheckResult("motion", "FAIL", {"poses": seq.poses.shape[0], "frames": seq.frames},
                           note="the pose file does not have one pose per frame")
    first_err = float(np.abs(seq.poses[0] - np.eye(4)).max())
    if first_err > 1e-6:
        return CheckResult("motion", "FAIL", {"first_pose_err": first_err},
                           note="the first pose is not the identity")
    K = seq.calib.K
    ratios, e_true_all, e_pert_all, offsets = [], [], [], []
    for i in _pairs(seq.frames, max_pairs):
        I0, I1 = seq.image(0, i), seq.image(0, i + 1)
        depth = seq.depth(i) if seq.has_depth else stereo_depth(I0, seq.image(1, i), seq.calib)
        u, v = _informative_pixels(I0, depth, step=2)
        if u.size < 200:
            continue
        z = depth[v.astype(int), u.astype(int)].astype(np.float64)
        T_next_ref = inv_T(seq.poses[i + 1]) @ seq.poses[i]
        e_true = photometric_error(I0, I1, K, T_next_ref, u, v, z)
        med_z = float(np.median(z))
        e_pert = [photometric_error(I0, I1, K, D @ T_next_ref, u, v, z)
                  for D in _perturbations(K, med_z, PERTURB_PX).values()]
        e_pert = [e for e in e_pert if np.isfinite(e)]
        if not np.isfinite(e_true) or not e_pert:
            continue
        probe = {key: photometric_error(I0, I1, K, D @ T_next_ref, u, v, z)
                 for key, D in _perturbations(K, med_z, OPTIMUM_STEP_PX).items()}
        offsets.append(max(abs(_minimum_offset(probe[(d, -1)], e_true, probe[(d, 1)])) for d in range(6))
                       * OPTIMUM_STEP_PX)
        e_true_all.append(e_true)
        e_pert_all.append(min(e_pert))
        ratios.append(min(e_pert) / max(e_true, 0.05))
    if not ratios:
        return CheckResult("motion", "skipped", note="no frame pair with enough textured, known-depth pixels")
    ratio = float(np.median(ratios))
    offset_px = float(np.median(offsets))
    figures = {"pairs": len(ratios), "err_true_dn": float(np.median(e_true_all)),
               "err_perturbed_dn": float(np.median(e_pert_all)), "ratio": ratio,
               "ratio_min": float(min(ratios)), "optimum_offset_px": offset_px}
    ok = ratio >= MOTION_MIN_RATIO
    notes = [] if seq.has_depth else ["depth from stereo matching (no depth_0)"]
    summary = (f"next frame warped with the ground-truth motion and depth: poses moved by {PERTURB_PX:g} px "
               f"fit {ratio:.2f}x worse (median of {len(ratios)} pairs; "
               f"needs at least {MOTION_MIN_RATIO:g}x, "
               f"margin {ratio - MOTION_MIN_RATIO:+.2f}x); best fit {offset_px:.3f} px from the ground truth")
    thresholds = {"ratio_min": MOTION_MIN_RATIO}
    if seq.synthetic:
        ok = ok and offset_px <= OPTIMUM_MAX_OFFSET_PX
        margin_px = OPTIMUM_MAX_OFFSET_PX - offset_px
        summary += f" (needs at most {OPTIMUM_MAX_OFFSET_PX:g} px, margin {margin_px:+.3f} px)"
        thresholds["optimum_offset_px_max"] = OPTIMUM_MAX_OFFSET_PX
    else:
        notes.append("not written by synth: optimum offset reported, not checked")
    return CheckResult("motion", "pass" if ok else "FAIL", figures, "; ".join(notes), summary, thresholds)


def check_stereo(seq: Sequence, max_frames: int = 4) -> CheckResult:
    if not seq.has_depth:
        return CheckResult("stereo", "skipped", note="no depth_0 (stereo-matched depth would be circular)")
    P1 = seq.calib.P1
    K = seq.calib.K
    scales = np.linspace(0.85, 1.15, 61)
    curves, disparities = [], []
    for i in _pairs(seq.frames + 1, max_frames):
        L, R, depth = seq.image(0, i), seq.image(1, i), seq.depth(i)
        u, v = _informative_pixels(L, depth, step=1)
        if u.size < 200:
            continue
        z = depth[v.astype(int), u.astype(int)].astype(np.float64)
        ref = L[v.astype(int), u.astype(int)].astype(np.float32)
        # P1 maps a camera-0 point (x, y, z) to u_r = u + (P1[0,3] - P0[0,3]) / z; scale the baseline term
        du = (P1[0, 3] - seq.calib.P0[0, 3]) / z
        disparities.append(float(np.median(np.abs(du))))
        w = R.shape[1]
        errs = []
        for s in scales:
            ur = u + s * du + (P1[0, 2] - K[0, 2])
            ok = (ur >= 0) & (ur <= w - 1)
            e = np.abs(_bilinear(R, ur[ok], v[ok]) - ref[ok]) if ok.sum() > 50 else np.array([np.nan])
            e.sort()
            errs.append(float(e[: max(1, int(0.9 * e.size))].mean()))
        curves.append(errs)
    if not curves:
        return CheckResult("stereo", "skipped", note="no frame with enough textured pixels of known depth")
    curve = np.nanmean(np.array(curves), axis=0)
    k = int(np.nanargmin(curve))
    best = float(scales[k])
    if 0 < k < len(scales) - 1:  # parabola through the minimum and its neighbours
        a, b, c = curve[k - 1], curve[k], curve[k + 1]
        denom = a - 2 * b + c
        if denom > 0:
            best += 0.5 * (a - c) / denom * (scales[1] - scales[0])
    i1 = int(np.argmin(np.abs(scales - 1.0)))
    i_lo, i_hi = int(np.argmin(np.abs(scales - 0.95))), int(np.argmin(np.abs(scales - 1.05)))
    disparity_px = float(np.median(disparities))
    disparity_err_px = abs(best - 1.0) * disparity_px
    figures = {"frames": len(curves), "err_true_dn": float(curve[i1]), "best_baseline_scale": best,
               "median_disparity_px": disparity_px, "disparity_err_px": disparity_err_px,
               "ratio_5pct": float(min(curve[i_lo], curve[i_hi]) / max(curve[i1], 0.05))}
    ok = disparity_err_px <= STEREO_MAX_DISPARITY_ERR_PX
    summary = (f"right image warped onto the left with depth_0 and calib.txt's baseline: the best-fitting "
               f"baseline is {best:.4f}x it, {disparity_err_px:.3f} px of disparity at the median "
               f"{disparity_px:.1f} px (needs at most {STEREO_MAX_DISPARITY_ERR_PX:g} px, margin "
               f"{STEREO_MAX_DISPARITY_ERR_PX - disparity_err_px:+.3f} px; {len(curves)} frames)")
    return CheckResult("stereo", "pass" if ok else "FAIL", figures, summary=summary,
                       thresholds={"disparity_err_px_max": STEREO_MAX_DISPARITY_ERR_PX})


def check_lidar(seq: Sequence, max_frames: int = 6) -> CheckResult:
    if not seq.has_velodyne:
        return CheckResult("lidar", "skipped", note="no velodyne scans")
    if not seq.has_depth:
        return CheckResult("lidar", "skipped", note="no depth_0 to compare the scans with")
    if seq.calib.T_c0_lidar is None:
        return CheckResult("lidar", "skipped", note="calib.txt has no Tr")
    from scipy.ndimage import maximum_filter, minimum_filter

    K = seq.calib.K
    diffs = []
    for i in _pairs(seq.frames + 1, max_frames):
        depth = seq.depth(i)
        h, w = depth.shape
        pts = seq.scan(i)[:, :3].astype(np.float64)
        X = pts @ seq.calib.T_c0_lidar[:3, :3].T + seq.calib.T_c0_lidar[:3, 3]
        X = X[X[:, 2] > 0.5]
        u = K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2]
        v = K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]
        inside = (u >= 1) & (u <= w - 2) & (v >= 1) & (v <= h - 2)
        u, v, z = u[inside], v[inside], X[inside, 2]
        dmax, dmin = maximum_filter(depth, 3), minimum_filter(depth, 3)
        ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
        smooth = (dmin[vi, ui] > 0) & (dmax[vi, ui] - dmin[vi, ui] < 0.05 * dmax[vi, ui] + 0.02)
        d = _bilinear(depth, u[smooth], v[smooth])
        diffs.append(z[smooth] - d)
    diff = np.concatenate(diffs) if diffs else np.zeros(0)
    if diff.size < 100:
        return CheckResult("lidar", "skipped", note=f"only {diff.size} scan points land on known depth")
    med_mm = float(np.median(np.abs(diff)) * 1000)
    frac = float(np.mean(np.abs(diff) < 0.10))
    figures = {"points": int(diff.size), "median_abs_mm": med_mm, "within_10cm": frac,
               "median_signed_mm": float(np.median(diff) * 1000)}
    ok = med_mm <= LIDAR_MAX_MEDIAN_MM and frac >= LIDAR_MIN_FRACTION_10CM
    summary = (f"{diff.size} scan points moved with Tr and projected with P0 onto depth_0: median difference "
               f"{med_mm:.1f} mm (needs at most {LIDAR_MAX_MEDIAN_MM:g} mm, margin "
               f"{LIDAR_MAX_MEDIAN_MM - med_mm:+.1f} mm), "
               f"{100 * frac:.1f} % within 10 cm (needs at least {100 * LIDAR_MIN_FRACTION_10CM:g} %, margin "
               f"{100 * (frac - LIDAR_MIN_FRACTION_10CM):+.1f} points)")
    return CheckResult("lidar", "pass" if ok else "FAIL", figures, summary=summary,
                       thresholds={"median_abs_mm_max": LIDAR_MAX_MEDIAN_MM,
                                   "within_10cm_min": LIDAR_MIN_FRACTION_10CM})


def _manifest(root: Path) -> dict:
    """``ROOT/manifest.json``, or {} when there is none (foreign data). One that is there but cannot
    be read as synth writes it is an ``InputError``: passing over it would check the dataset without
    its hashes, the check that finds a damaged file."""
    import json

    path = root / "manifest.json"
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    except ValueError as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("sequences", {}), dict):
        raise InputError(f"{path}: expected an object with a \"sequences\" object (synth's manifest)")
    return data


def check_complete(root: str | Path, sequence: str = "00") -> CheckResult | None:
    """A failed ``files`` result when synth's render of the sequence is unfinished (its progress
    records are there, and no manifest entry, written last), saying how to finish it."""
    import yaml

    from synth.writer import PROGRESS_DIR

    root = Path(root)
    seq_dir = sequence_dir(root, sequence)
    scene_yaml = seq_dir / "scene.yaml"
    if not (seq_dir / PROGRESS_DIR).is_dir() or sequence in _manifest(root).get("sequences", {}):
        return None
    try:
        frames = int(yaml.safe_load(scene_yaml.read_text())["frames"])
    except (OSError, ValueError, TypeError, KeyError, yaml.YAMLError):
        return None  # not a scene.yaml synth wrote: check it as foreign data
    written = len(list((seq_dir / "image_0").glob("*.png"))) if (seq_dir / "image_0").is_dir() else 0
    command = f"synth render {scene_yaml} --out {root} --sequence {sequence} --resume"
    return CheckResult("files", "FAIL", {"frames_written": written, "frames": frames},
                       note=f"continue it with `{command}`",
                       summary=f"the render is incomplete: {written} of {frames} frames written, no manifest "
                               f"entry yet")


def _files_result(figures: dict, bad: list[str], summary: str) -> CheckResult:
    """The ``files`` check's result: FAIL naming the first three problems of ``bad``, else pass."""
    if bad:
        more = f" (and {len(bad) - 3} more)" if len(bad) > 3 else ""
        return CheckResult("files", "FAIL", figures, note="; ".join(bad[:3]) + more, summary=summary)
    return CheckResult("files", "pass", figures, summary=summary)


def check_files(root: str | Path, sequence: str = "00") -> CheckResult:
    """Every file of the sequence (and its poses) against its SHA-256 in manifest.json."""
    from synth.writer import sequence_files, sha256_file

    root = Path(root)
    entry = _manifest(root).get("sequences", {}).get(sequence)
    if not isinstance(entry, dict) or not isinstance(entry.get("files"), dict):
        return check_layout(root, sequence)
    listed: dict = entry["files"]
    missing = sorted(rel for rel in listed if not (root / rel).is_file())
    changed = sorted(rel for rel in listed if rel not in missing and sha256_file(root / rel) != listed[rel])
    seq_files = sequence_files(root, sequence_dir(root, sequence), sequence)
    present = {p.relative_to(root).as_posix() for p in seq_files if p.is_file()}
    unlisted = sorted(present - set(listed))
    figures = {"files": len(listed), "missing": missing, "changed": changed, "unlisted": unlisted}
    bad = [f"{root / rel}: missing" for rel in missing] + [f"{root / rel}: SHA-256 differs from manifest.json"
                                                           for rel in changed]
    bad += [f"{root / rel}: not in manifest.json" for rel in unlisted]
    summary = (f"{len(listed)} files against their SHA-256 in manifest.json: {len(missing)} missing, "
               f"{len(changed)} changed, {len(unlisted)} not listed (needs 0 of each)")
    return _files_result(figures, bad, summary)


def check_layout(root: str | Path, sequence: str = "00") -> CheckResult:
    """``files`` without a manifest entry (foreign data, real KITTI): every frame of times.txt has its
    image in image_0/ and image_1/, and in depth_0/ and velodyne/ where those folders hold any, none
    beyond them; every PNG is whole (each chunk there with its CRC-32, ``check_png_chunks``), every
    scan a whole number of points; poses/SS.txt (when there) has one pose per frame."""
    from vo.eval.io import read_kitti_poses

    root = Path(root)
    seq_dir = sequence_dir(root, sequence)
    times = seq_dir / "times.txt"
    n = len(read_times(times)) if times.exists() else len(list((seq_dir / "image_0").glob("*.png")))
    bad: list[str] = []
    absent: list[Path] = []
    checked = 0
    for folder, ext in (("image_0", ".png"), ("image_1", ".png"), ("depth_0", ".png"), ("velodyne", ".bin")):
        d = seq_dir / folder
        present = {p.name for p in d.glob(f"*{ext}")} if d.is_dir() else set()
        if folder in ("depth_0", "velodyne") and not present:
            continue  # what a sequence lacks, the checks below skip
        if not d.is_dir():  # one problem, not one per frame
            absent.append(d)
            continue
        names = [frame_name(i) + ext for i in range(n)]
        bad += [f"{d / name}: missing" for name in names if name not in present]
        extra = sorted(present - set(names))
        bad += [f"{d / name}: beyond the {n} frames of times.txt" for name in extra]
        for name in sorted(present & set(names)):
            path = d / name
            data = path.read_bytes()
            checked += 1
            if ext == ".bin":
                if len(data) % 16:
                    bad.append(f"{path}: {len(data)} bytes, not whole points (16 bytes each)")
                continue
            try:
                check_png_chunks(data, path)
            except InputError as e:
                bad.append(str(e))
    if absent and n:  # (no frames at all: open_sequence says so, exit 2)
        bad.insert(0, " and ".join(map(str, absent)) + f": no such folder{'s' * (len(absent) > 1)}"
                   + _colour_pair_hint(seq_dir))
    pose_path = root / "poses" / f"{sequence}.txt"
    if pose_path.exists():
        n_poses = len(read_kitti_poses(pose_path))
        if n_poses != n:
            bad.append(f"{pose_path}: {n_poses} poses for {n} frames")
    figures = {"frames": n, "files": checked, "problems": len(bad)}
    summary = (f"no manifest.json entry (not written by synth): {checked} files of {n} frames checked for "
               f"presence and integrity, not against hashes: {len(bad)} problems (needs 0)")
    return _files_result(figures, bad, summary)


def check_sequence(root: str | Path, sequence: str = "00", *, quiet: bool = True) -> list[CheckResult]:
    """The files check, then (unless it failed) the three geometric checks (a progress bar on stderr
    unless ``quiet`` or not a terminal)."""
    from vo.cliutil import progress

    incomplete = check_complete(root, sequence)
    if incomplete is not None:
        return [incomplete]
    files = check_files(root, sequence)
    if files.failed:
        return [files]
    seq = open_sequence(root, sequence)
    checks = (check_motion, check_stereo, check_lidar)
    bar = progress(checks, total=len(checks), desc=f"check {sequence}", quiet=quiet)
    return [files] + [check(seq) for check in bar]


def format_results(results: list[CheckResult]) -> str:
    """One line per check: its name, result, and what it compared with threshold and margin."""
    lines = []
    for r in results:
        text = "; ".join(x for x in (r.summary or _figures_text(r), r.note) if x)
        lines.append(f"{r.name:<7} {r.status:<8} {text}")
    return "\n".join(lines)


def results_json(root: str | Path, sequence: str, results: list[CheckResult]) -> dict:
    """The raw figures of every check (``synth check --json``)."""
    return {"root": str(root), "sequence": sequence, "passed": not any(r.failed for r in results),
            "checks": [{"name": r.name, "status": r.status, "figures": r.figures, "thresholds": r.thresholds,
                        "summary": r.summary, "note": r.note} for r in results]}


def _figures_text(r: CheckResult) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.figures.items())


def raise_if_failed(root: str | Path, sequence: str, results: list[CheckResult]) -> None:
    """Raise CheckFailed naming the sequence and the failed checks, in words."""
    failed = [r for r in results if r.failed]
    if failed:
        parts = [f"{r.name}: " + "; ".join(x for x in (r.summary or _figures_text(r), r.note) if x)
                 for r in failed]
        raise CheckFailed(f"{sequence_dir(root, sequence)}: " + "; ".join(parts))


def run_check(root: str | Path, sequence: str = "00") -> list[CheckResult]:
    """Run every check; raise CheckFailed (with the figures) when one fails, else return the results."""
    results = check_sequence(root, sequence)
    raise_if_failed(root, sequence, results)
    return results

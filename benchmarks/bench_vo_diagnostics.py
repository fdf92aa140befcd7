"""Diagnostics behind the VO's figures on real KITTI and rendered data (docs/vo_config.md, "Real
KITTI: what limits the figures" and the issue-11 section). None is used by the estimator.

    .venv/bin/python benchmarks/bench_vo_diagnostics.py [--data ROOT] [--sequence SS] [--frames N]

1. ``gt-rotation``: per-frame rotation of the ground truth against an estimate from the images alone
   (SIFT, ratio test, five-point essential matrix with RANSAC, ``cv2.recoverPose``), separately for
   the left and the right camera, with the yaw (rotation about the camera y axis) summed over the
   stretch where the ground truth's per-frame rotation is constant (a constant rotation rate to 1e-3
   deg is not something a car's GPS/IMU measures: it marks an interpolated stretch).
2. ``disparity-offset``: the stereo VO is run, and at every keyframe the LK disparity of each far
   point (beyond ``stereo.max_stereo_depth_m``, set to 10 m, so its depth in the bundle adjustment
   comes from the keyframe poses alone, not from stereo) is compared with the disparity its
   bundle-adjusted depth implies. A constant offset between the two is a calibration/rectification
   offset of the rig (or a matching bias); rendered data, whose calibration is exact, show none.
3. ``lk-disparity``: on rendered data (``depth_0/``, exact planar depth): the LK stereo disparity of
   fresh corners in every 6th frame against the disparity ``fx b / z`` of the exact depth at the
   corner (bilinear, only where the 3x3 neighbourhood's depth varies by < 1 %), median per depth
   band: a matching bias of the front end, as opposed to one of the estimate.
4. ``offset-gt-poses``: the stereo VO with every window's keyframe poses replaced by the ground
   truth before its bundle adjustment (all but the newest fixed), printing the disparity offset
   the windows estimate: what the tracks alone say, without the pose errors the offset trades with
   (meaningful on rendered data, whose ground truth is exact).
5. ``depth-jump-oracle``: on rendered data, the stereo VO twice: as it is, and with the new corners
   that sit on a depth discontinuity (``depth_0`` in the 7x7 pixels around the corner varies by more
   than ``JUMP_RATIO`` or holds no surface) not made landmarks. The oracle reads the ground truth,
   so it is a diagnostic of where an error comes from, never an estimator: it prints each run's ATE
   (SE3) and final disparity offset.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def five_point_rotations_deg(image_dir: Path, K: np.ndarray, n: int) -> np.ndarray:
    """(n-1, 3) rotation vectors (deg) of R_i_i+1 from the images of ``image_dir`` alone."""
    import cv2
    from scipy.spatial.transform import Rotation

    sift = cv2.SIFT_create(4000)
    bf = cv2.BFMatcher()
    feats = [sift.detectAndCompute(cv2.imread(str(image_dir / f"{i:06d}.png"), 0), None) for i in range(n)]
    out = []
    for (ka, da), (kb, db) in zip(feats[:-1], feats[1:], strict=True):
        m = [x for x, y in bf.knnMatch(da, db, k=2) if x.distance < 0.7 * y.distance]
        p0 = np.float32([ka[x.queryIdx].pt for x in m])
        p1 = np.float32([kb[x.trainIdx].pt for x in m])
        E, mask = cv2.findEssentialMat(p0, p1, K, cv2.RANSAC, 0.9999, 0.5)
        _, R, _, _ = cv2.recoverPose(E, p0, p1, K, mask=mask)
        out.append(Rotation.from_matrix(R.T).as_rotvec() * 180 / np.pi)  # R maps frame i to i+1
    return np.array(out)


def gt_rotation(root: Path, sequence: str, n: int | None) -> None:
    from scipy.spatial.transform import Rotation

    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.geometry import inv_T

    ds = open_sequence(root, sequence)
    gt = read_kitti_poses(root / "poses" / f"{sequence}.txt")
    n = len(gt) if n is None else min(n, len(gt))
    rel = np.array([Rotation.from_matrix((inv_T(gt[i]) @ gt[i + 1])[:3, :3]).as_rotvec()
                    for i in range(n - 1)])
    rel *= 180 / np.pi
    const = np.r_[True, np.all(np.abs(np.diff(rel, axis=0)) < 1e-3, axis=1)]
    end = int(np.argmin(const)) if not const.all() else len(const)  # first frame that breaks the run
    print(f"ground truth: per-frame rotation constant to 1e-3 deg over steps 0..{end - 1} "
          f"(yaw std there {rel[:end, 1].std():.5f} deg, afterwards {rel[end:, 1].std():.4f} deg)")
    cam = ds.camera
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    seq = root / "sequences" / sequence
    for image in ("image_0", "image_1"):
        rv = five_point_rotations_deg(seq / image, K, n)
        d = rv[:, 1] - rel[:, 1]
        print(f"{image}: five-point yaw minus ground-truth yaw, summed over steps 0..{end - 1}: "
              f"{d[:end].sum():+.3f} deg; per-step rms afterwards {np.sqrt(np.mean(d[end:] ** 2)):.3f} deg "
              f"(sum {d[end:].sum():+.3f} deg over {len(d) - end} steps)")


def disparity_offset(root: Path, sequence: str, sets: list[str]) -> None:
    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.geometry import inv_T, transform_points
    from vo.pipeline import Estimator

    class Probe(Estimator):
        """Keeps the raw LK disparities of the tracked points at each keyframe."""

        raw: dict

        def _detect_stereo(self, view, tracks, guess_px, timer):
            guess = np.full(len(tracks), np.nan) if guess_px is None else guess_px
            self.raw[self._index] = self.frontend.stereo(view, tracks, guess)
            return super()._detect_stereo(view, tracks, guess_px, timer)

    # The estimator's own offset estimate off and stereo to 10 m (unless asked otherwise): the raw
    # rig is measured, the far points' depths coming from the poses alone.
    raw_rig = ["stereo.estimate_disparity_offset=false", "stereo.max_stereo_depth_m=10"]
    cfg = load_config(None, [*raw_rig, *sets])
    ds = open_sequence(root, sequence)
    est = Probe(cfg, ds.camera, "stereo")
    est.raw = {}
    for i in range(len(ds)):
        est._index = i
        est.process(i, ds.load(i))
    est.finish()
    fb = ds.camera.fx * ds.camera.baseline_m
    from vo.frontend.stereo import max_depth_for, max_stereo_depth_for

    z_lo, z_hi = max_stereo_depth_for(ds.camera, cfg.stereo), 0.66 * max_depth_for(ds.camera, cfg.stereo)
    rows = []
    for i, t in est.raw.items():
        if i not in est.window.final_poses or not len(t):
            continue
        ok = est.landmarks.alive[t.ids] & np.isfinite(t.u_right)
        z = transform_points(inv_T(est.window.final_poses[i]), est.landmarks.points_w[t.ids[ok]])[:, 2]
        d = t.uv[ok, 0] - t.u_right[ok]
        sel = (z > z_lo) & (z < z_hi)
        rows.append(np.column_stack([z[sel], fb / z[sel] - d[sel]]))
    r = np.vstack(rows)
    print(f"far points ({z_lo:.0f}..{z_hi:.0f} m) at keyframes: {len(r)}; disparity implied by the "
          f"bundle-adjusted depth minus LK disparity: median {np.median(r[:, 1]):+.3f} px")
    edges = np.linspace(z_lo, z_hi, 4)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        s = (r[:, 0] >= lo) & (r[:, 0] < hi)
        if s.any():
            print(f"  {lo:4.0f}..{hi:4.0f} m: {int(s.sum()):4d} points, median {np.median(r[s, 1]):+.3f} px")


def lk_disparity(root: Path, sequence: str, sets: list[str]) -> None:
    import cv2

    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.frontend import Tracks
    from vo.kitti_format import read_depth
    from vo.pipeline import Estimator

    ds = open_sequence(root, sequence)
    depth_dir = root / "sequences" / sequence / "depth_0"
    if not depth_dir.is_dir():
        raise SystemExit(f"{depth_dir}: missing (lk-disparity needs rendered data with depth)")
    est = Estimator(load_config(None, sets), ds.camera, "stereo")
    fb = ds.camera.fx * ds.camera.baseline_m
    rows = []
    for i in range(0, len(ds), 6):
        view = est.frontend.prepare(ds.load(i))
        st = est.frontend.stereo(view, est.frontend.detect(view, Tracks.empty()), None)
        depth = read_depth(depth_dir / f"{i:06d}.png")
        uv = st.uv.astype(np.float32)
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        nb = np.stack([depth[v + dv, u + du] for dv in (-1, 0, 1) for du in (-1, 0, 1)])
        z = cv2.remap(depth, uv[:, 0].reshape(-1, 1), uv[:, 1].reshape(-1, 1), cv2.INTER_LINEAR).ravel()
        sel = np.isfinite(st.u_right) & (nb.min(0) > 0) & (nb.max(0) - nb.min(0) < 0.01 * nb.min(0))
        rows.append(np.column_stack([z[sel], fb / z[sel] - (uv[sel, 0] - st.u_right[sel])]))
    r = np.vstack(rows)
    print(f"LK stereo disparity against the exact depth, {len(r)} corners: exact minus LK")
    for lo, hi in ((1, 10), (10, 20), (20, 40), (40, 60)):
        s = (r[:, 0] >= lo) & (r[:, 0] < hi)
        if s.any():
            print(f"  {lo:3d}..{hi:3d} m: {int(s.sum()):5d} corners, median {np.median(r[s, 1]):+.4f} px")


def offset_gt_poses(root: Path, sequence: str, sets: list[str]) -> None:
    import dataclasses

    import vo.backend.window as window
    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.pipeline import Estimator

    gt = read_kitti_poses(root / "poses" / f"{sequence}.txt")
    original = window.SlidingWindow.optimise

    def optimise_on_gt(self, landmarks, cam, **kw):
        self.keyframes = type(self.keyframes)(
            dataclasses.replace(k, T_w_c=gt[k.frame_index].copy()) for k in self.keyframes
        )
        kw["fixed_keyframes"] = max(1, len(self.keyframes) - 1)
        return original(self, landmarks, cam, **kw)

    ds = open_sequence(root, sequence)
    est = Estimator(load_config(None, sets), ds.camera, "stereo")
    window.SlidingWindow.optimise = optimise_on_gt
    try:
        for i in range(len(ds)):
            est.process(i, ds.load(i))
    finally:
        window.SlidingWindow.optimise = original
    trace = est.disparity_offset_trace
    print(f"disparity offset with ground-truth keyframe poses, {len(trace)} windows (keyframe: px):")
    print("  " + " ".join(f"{k}:{d:+.3f}" for k, d, _ in trace))


JUMP_RATIO = 1.1
"""``depth-jump-oracle``: a corner is on a depth discontinuity when the farthest depth of its 7x7
neighbourhood is more than this times the nearest (steep but smooth surfaces stay below it)."""


def depth_jump_oracle(root: Path, sequence: str, sets: list[str]) -> None:
    from bench_stability import score_poses

    from vo.config import load_config
    from vo.dataset import open_sequence
    from vo.eval.io import read_kitti_poses
    from vo.kitti_format import read_depth
    from vo.pipeline import Estimator

    gt = read_kitti_poses(root / "poses" / f"{sequence}.txt")
    depth_dir = root / "sequences" / sequence / "depth_0"
    if not depth_dir.is_dir():
        raise SystemExit(f"{depth_dir}: missing (depth-jump-oracle needs rendered data with depth)")

    class Oracle(Estimator):
        def _detect_stereo(self, view, tracks, guess_px, timer):
            old, new = super()._detect_stereo(view, tracks, guess_px, timer)
            if not len(new):
                return old, new
            depth = read_depth(depth_dir / f"{view.frame.index:06d}.png")
            h, w = depth.shape
            iu = np.clip(np.floor(new.uv[:, 0]).astype(int), 3, w - 4)
            iv = np.clip(np.floor(new.uv[:, 1]).astype(int), 3, h - 4)
            nb = np.stack([depth[iv + a, iu + b] for a in range(-3, 4) for b in range(-3, 4)])
            jump = (nb.min(axis=0) <= 0) | (nb.max(axis=0) > JUMP_RATIO * nb.min(axis=0))
            self.dropped += int(jump.sum())
            self.created += len(new)
            return old, new.subset(~jump)

    ds = open_sequence(root, sequence)
    cfg = load_config(None, sets)
    for name, cls in (("as it is", Estimator), ("without depth-jump corners", Oracle)):
        est = cls(cfg, ds.camera, "stereo")
        est.dropped = est.created = 0
        for i in range(len(ds)):
            est.process(i, ds.load(i))
        est.finish()
        ate = score_poses(gt[: len(ds)], est.trajectory(), 1.0, 0).ate_m
        extra = f", {est.dropped} of {est.created} new stereo points dropped" if cls is Oracle else ""
        print(f"{name}: ATE {ate:.4f} m, disparity offset {est.disparity_offset_px:+.4f} px{extra}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default = Path(os.environ.get("SYNTHVO_REFDATA", REPO.parent / "shared" / "data")) / "kitti-snippet"
    ap.add_argument("--data", type=Path, default=default)
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--frames", type=int, default=None, help="gt-rotation: first N frames only")
    ap.add_argument("--check", nargs="+", default=["gt-rotation", "disparity-offset"],
                    choices=["gt-rotation", "disparity-offset", "lk-disparity", "offset-gt-poses",
                             "depth-jump-oracle"])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    if "gt-rotation" in a.check:
        gt_rotation(a.data, a.sequence, a.frames)
    if "disparity-offset" in a.check:
        disparity_offset(a.data, a.sequence, a.set)
    if "lk-disparity" in a.check:
        lk_disparity(a.data, a.sequence, a.set)
    if "offset-gt-poses" in a.check:
        offset_gt_poses(a.data, a.sequence, a.set)
    if "depth-jump-oracle" in a.check:
        sys.path.insert(0, str(REPO / "benchmarks"))
        depth_jump_oracle(a.data, a.sequence, a.set)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

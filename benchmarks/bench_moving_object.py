"""The VO with an independently moving object in view: a textured plane pasted into both images of a
rendered sequence (the scene has no moving objects of its own), run with the prior's consensus
(``backend.pnp_prior_group_fraction``, the default) and, as the baseline in the same run, with it off.

    .venv/bin/python benchmarks/bench_moving_object.py DATA [DATA ...] [--frames 300]
        [--cover 0.3 0.4 0.5 0.6] [--depth-m 12] [--span 100:200] [--vx-px 0] [--mode stereo]
        [--set KEY=VALUE ...] [--json FILE]      (--mode stereo, descriptor or mono_lidar)

The object is a fronto-parallel plane at ``--depth-m`` in front of camera 0 that covers ``--cover``
of the image (a 1.6:1 rectangle, centred, its centre at 62 % of the height: a truck's back), from
frame START to END - 1 of ``--span``. It keeps its place relative to the camera (``--vx-px 0``: a
truck ahead at the camera's speed, whose matches stand still in the image, as those of a standing
camera would) or slides sideways by ``--vx-px`` pixels a frame, wrapping around (a bus passing).
In the right image it sits at the disparity ``fx * baseline / depth``; it hides what is behind it in
both. Its texture is seeded (smoothed uniform noise, rich in corners, so it takes its share of the
grid's corners). With ``--mode mono_lidar`` the object is pasted into image_0 and every LIDAR point
whose projection falls in its box behind it is moved onto it along its camera ray (the LIDAR sees the
object too). Printed per dataset and cover: ATE (SE3, as ``vo eval --align se3``) and lost frames
with the rule on and off. docs/vo_config.md (backend, ``pnp_prior_group_fraction``) has the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from bench_stability import FirstFrames, _View, config_or_exit, read_gt, score_poses, score_run  # noqa: E402

TEXTURE_SEED = 5


class MovingObject(_View):
    """``base`` (a stereo or a mono + LIDAR sequence) with the object pasted into frames ``start`` ..
    ``end - 1``; everything else is the base's."""

    def __init__(self, base, cover: float, depth_m: float, start: int, end: int, vx_px: float = 0.0):
        import cv2

        super().__init__(base)
        self.start, self.end, self.vx_px, self.depth_m = start, end, vx_px, depth_m
        first = base.load(0)
        self.mono = not hasattr(first, "left")
        h, w = (first.image if self.mono else first.left).shape
        self.disparity_px = 0.0 if self.mono else base.camera.fx * base.calib.baseline_m / depth_m
        area = cover * w * h
        tw = min(int(np.sqrt(area * 1.6)), w - 40)
        th = min(int(area / tw), h - 20)
        self.size, self.width = (tw, th), w
        self.x0, self.y = w // 2 - tw // 2, min(int(h * 0.62) - th // 2, h - th - 2)
        rng = np.random.default_rng(TEXTURE_SEED)
        coarse = rng.integers(0, 256, (th // 4 + 1, tw // 4 + 1)).astype(np.uint8)
        fine = cv2.resize(coarse, (tw, th), interpolation=cv2.INTER_LINEAR)
        self.texture = cv2.GaussianBlur(fine, (0, 0), 1.0)

    def __len__(self) -> int:
        return len(self.base)

    def left_x(self, index: int) -> int:
        """Left image column of the object's left edge at frame ``index``."""
        span = max(1, self.width - self.size[0])
        return int(self.x0 + self.vx_px * (index - self.start)) % span

    def load(self, index: int):
        frame = self.base.load(index)
        if not self.start <= index < self.end:
            return frame
        if self.mono:
            return dataclasses.replace(frame, image=self._paste(frame.image, index),
                                       scan_xyz=self._scan_onto(frame.scan_xyz, index))
        import cv2

        tw, th = self.size
        x, y = self.left_x(index), self.y
        left = self._paste(frame.left, index)
        right = frame.right.copy()
        M = np.float32([[1, 0, x - self.disparity_px], [0, 1, y]])
        size = (right.shape[1], right.shape[0])
        warped = cv2.warpAffine(self.texture, M, size, flags=cv2.INTER_LINEAR, borderValue=0)
        inside = cv2.warpAffine(np.full_like(self.texture, 255), M, size, flags=cv2.INTER_NEAREST) > 0
        right[inside] = warped[inside]
        return dataclasses.replace(frame, left=left, right=right)

    def _paste(self, image: np.ndarray, index: int) -> np.ndarray:
        tw, th = self.size
        x, y = self.left_x(index), self.y
        out = image.copy()
        out[y:y + th, x:x + tw] = self.texture
        return out

    def _scan_onto(self, scan_xyz, index: int):
        """The scan with every point that projects into the object's box from behind it moved onto
        the object's plane along its ray from camera 0."""
        from vo.geometry import inv_T, transform_points

        if scan_xyz is None:
            return None
        tw, th = self.size
        x, y = self.left_x(index), self.y
        K, T = self.base.P0[:3, :3], self.base.T_c0_lidar
        pc = transform_points(T, np.asarray(scan_xyz, float))
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K[0, 0] * pc[:, 0] / z + K[0, 2]
            v = K[1, 1] * pc[:, 1] / z + K[1, 2]
        behind = (z > self.depth_m) & (u >= x) & (u < x + tw) & (v >= y) & (v < y + th)
        pc[behind] *= (self.depth_m / z[behind])[:, None]
        return transform_points(inv_T(T), pc).astype(np.float32)


def run_scored(seq, gt: np.ndarray, cfg, mode: str):
    """Run ``mode`` on ``seq`` and score it against the first poses of ``gt`` (``vo eval --align se3``)."""
    if mode != "mono_lidar":
        return score_run(seq, gt, cfg, mode)[0]
    from vo.estimators.mono_lidar import run_mono_lidar

    res = run_mono_lidar(seq, cfg)
    return score_poses(gt, res.T_c0_ci, 1.0, int(res.lost.sum()))


def parse_span(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        a, b = -1, -1
    if not 0 <= a < b:
        print(f"bench_moving_object: --span {text}: START:END with 0 <= START < END", file=sys.stderr)
        raise SystemExit(2)
    return a, b


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("data", nargs="+", type=Path, help="dataset roots (KITTI layout with poses/)")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--mode", default="stereo", choices=["stereo", "descriptor", "mono_lidar"])
    ap.add_argument("--frames", type=int, default=300, help="first N frames (0: all)")
    ap.add_argument("--cover", nargs="+", type=float, default=[0.3, 0.4, 0.5, 0.6])
    ap.add_argument("--depth-m", type=float, default=12.0)
    ap.add_argument("--span", default="100:200")
    ap.add_argument("--vx-px", type=float, default=0.0)
    ap.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    args.span = parse_span(args.span)
    bad = [c for c in args.cover if not 0.0 < c < 1.0]
    if bad:
        print(f"bench_moving_object: --cover {bad[0]}: a share in (0, 1)", file=sys.stderr)
        raise SystemExit(2)
    if not args.depth_m > 0:
        print("bench_moving_object: --depth-m must be > 0", file=sys.stderr)
        raise SystemExit(2)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    cfg = config_or_exit("bench_moving_object", args.assignments)
    off = dataclasses.replace(cfg, backend=dataclasses.replace(cfg.backend, pnp_prior_group_fraction=0.0))
    print(f"object at {args.depth_m} m, frames {args.span[0]}..{args.span[1] - 1}, {args.vx_px} px a frame; "
          f"'on': pnp_prior_group_fraction {cfg.backend.pnp_prior_group_fraction}, 'off': 0")
    print(f"{'data':20s} {'cover':>5} {'ATE on':>8} {'lost':>4} {'ATE off':>8} {'lost':>4}")
    rows = []
    for data in args.data:
        gt = read_gt(data, args.sequence)
        if args.mode == "mono_lidar":
            from bench_mono_lidar import head

            from vo.dataset import open_mono_lidar

            ds = open_mono_lidar(data, args.sequence)
            if args.frames:
                ds = head(ds, args.frames)
        else:
            from vo.dataset import open_sequence

            ds = open_sequence(data, args.sequence)
            if args.frames:
                ds = FirstFrames(ds, args.frames)
        for cover in args.cover:
            seq = MovingObject(ds, cover, args.depth_m, *args.span, vx_px=args.vx_px)
            row = {"data": str(data), "cover": cover}
            for label, c in (("on", cfg), ("off", off)):
                s = run_scored(seq, gt, c, args.mode)
                row[label] = {"ate_m": s.ate_m, "lost": s.lost}
            rows.append(row)
            print(f"{data.name[:20]:20s} {cover:5.2f} {row['on']['ate_m']:8.4f} {row['on']['lost']:4d} "
                  f"{row['off']['ate_m']:8.4f} {row['off']['lost']:4d}", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "rows": rows},
                                        indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

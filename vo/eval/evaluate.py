"""Loading a ground-truth / estimate pair and computing every metric of ``vo eval`` in one call.

``load_pair`` reads and associates (KITTI: pose for pose, counts must match; TUM and EuRoC: evo's
nearest-stamp association); ``evaluate`` aligns and computes ATE, rotation ATE, RPE, the KITTI
devkit protocol and its relative variant, returning an ``Evaluation`` whose ``as_dict()`` is the
JSON of CONTRACT.md. RPE, KITTI and rel errors use the aligned estimate, as ``evo_rpe`` with the
same alignment flags does (rigid alignment leaves them unchanged; Sim(3) corrects the scale).
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vo.errors import InputError
from vo.eval import io
from vo.eval.align import Alignment, align
from vo.eval.associate import T_MAX_DIFF_S, associate
from vo.eval.kitti import kitti_metrics, rel_metrics, trajectory_distances_m
from vo.eval.metrics import Stats, ate_errors_m, ate_rot_errors_deg, rpe_errors

log = logging.getLogger(__name__)

FORMATS = ("kitti", "tum", "euroc")


@dataclass(frozen=True)
class PosePair:
    """Associated poses: ``T_ref[k]`` and ``T_est[k]`` belong together (both (n, 4, 4))."""

    T_ref: np.ndarray
    T_est: np.ndarray
    stamps_s: np.ndarray | None
    """The estimate's stamps of the associated poses (None for KITTI files, which have none)."""
    n_ref_read: int
    n_est_read: int
    fmt: str


def detect_format(gt_path: str | os.PathLike) -> str:
    """``euroc`` for a .csv ground truth, else ``kitti`` or ``tum`` by the numbers on the first pose line."""
    path = Path(gt_path)
    if path.suffix.lower() == ".csv":
        return "euroc"
    try:
        with open(path, encoding="utf-8-sig") as f:
            for lineno, line in enumerate(f, 1):
                s = line.strip()
                if s and not s.startswith("#"):
                    n = len(s.split("#", 1)[0].split())
                    if n not in (12, 8):
                        comma = "; commas: an EuRoC CSV?" if "," in s else ""
                        values = f"{n} value{'s' * (n != 1)}"
                        raise InputError(f"{path}:{lineno}: {values} on the first pose line: neither KITTI "
                                         f"poses (12) nor a TUM trajectory (8){comma}: give --format")
                    return {12: "kitti", 8: "tum"}[n]
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read: {e}") from None
    raise InputError(f"{path}: no poses (empty file)")


def load_pair(
    gt_path: str | os.PathLike,
    est_path: str | os.PathLike,
    fmt: str | None = None,
    *,
    t_max_diff_s: float = T_MAX_DIFF_S,
    t_offset_s: float = 0.0,
    keep_duplicate_stamps: bool = False,
    gt_T_BS: np.ndarray | None = None,
) -> PosePair:
    """Read ground truth and estimate and associate them; ``fmt`` None detects it from ``gt_path``.

    ``euroc``: the ground truth is an EuRoC CSV and the estimate a TUM file (as ``evo_ape euroc``).
    ``gt_T_BS`` (4, 4): a sensor's pose in the ground truth's body frame (EuRoC's ``T_BS``,
    ``vo eval --gt-sensor``): every ground-truth pose ``T_W_B`` becomes the sensor's, ``T_W_B T_BS``,
    so that an estimate of that sensor (a camera) is compared with the sensor's true poses.
    """
    pair = _load_pair(gt_path, est_path, fmt, t_max_diff_s=t_max_diff_s, t_offset_s=t_offset_s,
                      keep_duplicate_stamps=keep_duplicate_stamps)
    if gt_T_BS is None:
        return pair
    return dataclasses.replace(pair, T_ref=pair.T_ref @ np.asarray(gt_T_BS, float))


def _load_pair(gt_path, est_path, fmt, *, t_max_diff_s, t_offset_s, keep_duplicate_stamps) -> PosePair:
    fmt = fmt or detect_format(gt_path)
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if fmt == "kitti":
        T_ref = io.read_kitti_poses(gt_path)
        T_est = io.read_kitti_poses(est_path)
        if T_ref.shape[0] != T_est.shape[0]:
            raise InputError(
                f"{est_path}: {T_est.shape[0]} poses but the ground truth {gt_path} has {T_ref.shape[0]}; "
                "KITTI pose files have no stamps, so they must have one line per frame each"
            )
        return PosePair(T_ref, T_est, None, T_ref.shape[0], T_est.shape[0], fmt)
    kd = keep_duplicate_stamps
    if fmt == "tum":
        s_ref, T_ref = io.read_tum(gt_path, keep_duplicates=kd)
    else:
        s_ref, T_ref = io.read_euroc_csv(gt_path, keep_duplicates=kd)
    s_est, T_est = io.read_tum(est_path, keep_duplicates=kd)
    i_ref, i_est = associate(
        s_ref, s_est, t_max_diff_s, t_offset_s, names=(f"ground truth {gt_path}", f"estimate {est_path}")
    )
    log.info(
        "associated %d of %d estimated and %d ground-truth poses (max diff %g s, offset %g s)",
        i_ref.size,
        s_est.size,
        s_ref.size,
        t_max_diff_s,
        t_offset_s,
    )
    return PosePair(T_ref[i_ref], T_est[i_est], s_est[i_est], s_ref.size, s_est.size, fmt)


@dataclass(frozen=True)
class Evaluation:
    """Every metric of one estimate; ``as_dict()`` is the ``vo eval --json`` document."""

    alignment: Alignment
    T_ref: np.ndarray
    T_est_aligned: np.ndarray
    ate_errors_m: np.ndarray
    ate_rot_errors_deg: np.ndarray
    rpe_trans_m: np.ndarray
    rpe_rot_deg: np.ndarray
    rpe_delta: float
    rpe_delta_unit: str
    kitti: dict
    rel: dict
    length_m: float

    @property
    def ate(self) -> Stats:
        return Stats.of(self.ate_errors_m)

    @property
    def n_poses(self) -> int:
        return int(self.T_ref.shape[0])

    def as_dict(self) -> dict:
        delta_key = "delta_frames" if self.rpe_delta_unit == "f" else "delta_m"
        delta = int(self.rpe_delta) if self.rpe_delta_unit == "f" else float(self.rpe_delta)
        return {
            "ate": self.ate.as_dict(),
            "ate_rot_deg": Stats.of(self.ate_rot_errors_deg).as_dict(),
            "rpe": {
                delta_key: delta,
                "trans": Stats.of(self.rpe_trans_m).as_dict(),
                "rot_deg": Stats.of(self.rpe_rot_deg).as_dict(),
            },
            "kitti": self.kitti,
            "rel": self.rel,
            "align": self.alignment.as_dict(),
            "length_m": self.length_m,
            "n_poses": self.n_poses,
        }


def evaluate(
    T_ref: np.ndarray,
    T_est: np.ndarray,
    align_kind: str = "se3",
    *,
    align_frames: int | None = None,
    rpe_delta: float = 1,
    rpe_delta_unit: str = "f",
) -> Evaluation:
    """All metrics of associated poses ``T_est`` against ``T_ref`` (both (n, 4, 4))."""
    T_ref = np.asarray(T_ref, dtype=float)
    T_est = np.asarray(T_est, dtype=float)
    if T_ref.shape[0] < 2:
        raise InputError(f"only {T_ref.shape[0]} associated pose(s): need at least 2 to evaluate")
    a = align(T_ref, T_est, align_kind, align_frames)
    T_al = a.apply(T_est)
    trans_m, rot_deg, _ = rpe_errors(T_ref, T_al, rpe_delta, rpe_delta_unit)
    return Evaluation(
        alignment=a,
        T_ref=T_ref,
        T_est_aligned=T_al,
        ate_errors_m=ate_errors_m(T_ref, T_al),
        ate_rot_errors_deg=ate_rot_errors_deg(T_ref, T_al),
        rpe_trans_m=trans_m,
        rpe_rot_deg=rot_deg,
        rpe_delta=rpe_delta,
        rpe_delta_unit=rpe_delta_unit,
        kitti=kitti_metrics(T_ref, T_al),
        rel=rel_metrics(T_ref, T_al),
        length_m=float(trajectory_distances_m(T_ref)[-1]),
    )

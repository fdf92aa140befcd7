"""Aligning an estimated trajectory to the reference: none, SE(3), Sim(3) (Umeyama) and origin.

Semantics are evo's (``PosePath3D.align`` / ``align_origin``): the Umeyama fit maps the estimate's
positions onto the reference's, on all poses or on the first ``n_frames``; with Sim(3) the estimate's
translations are scaled first and then the rigid part is applied, so an aligned pose is
``[R_a R_i, s R_a t_i + t_a]``. ``se3`` = ``evo_ape -a``, ``sim3`` = ``evo_ape -as``, ``origin`` =
``evo_ape --align_origin`` (first poses made equal: ``T_ref[0] @ inv(T_est[0])`` applied on the left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vo.errors import InputError

ALIGN_KINDS = ("none", "se3", "sim3", "origin")


class DegenerateAlignment(InputError):
    """Positions that fix no alignment of the asked kind (a point or a line): valid input to say what
    to do instead of. ``reason`` is the finding alone, without the advice of the command it names."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Alignment:
    """A similarity ``x -> scale * R @ x + t`` applied to the estimate (``kind`` says how it was found)."""

    kind: str
    R: np.ndarray
    t: np.ndarray
    scale: float = 1.0

    @staticmethod
    def identity() -> Alignment:
        return Alignment("none", np.eye(3), np.zeros(3), 1.0)

    def matrix(self) -> np.ndarray:
        """The 4x4 Sim(3) matrix ``[[scale * R, t], [0, 1]]`` (evo's ``alignment_transformation_sim3``)."""
        S = np.eye(4)
        S[:3, :3] = self.scale * self.R
        S[:3, 3] = self.t
        return S

    def apply(self, T: np.ndarray) -> np.ndarray:
        """Aligned poses (n, 4, 4): rotations ``R @ R_i``, positions ``scale * R @ t_i + t``."""
        T = np.asarray(T, dtype=float)
        out = np.empty_like(T)
        out[:, :3, :3] = np.einsum("ij,njk->nik", self.R, T[:, :3, :3])
        out[:, :3, 3] = (self.scale * T[:, :3, 3]) @ self.R.T + self.t
        out[:, 3, :] = T[:, 3, :]
        return out

    def as_dict(self) -> dict:
        return {"type": self.kind, "scale": float(self.scale), "R": self.R.tolist(), "t": self.t.tolist()}


LINE_LIKE_SPREAD = 0.01
"""``line_warning``: positions whose spread across their main direction is below this fraction of the
spread along it lie nearly on a line (the real KITTI snippet 0.003, a 180 m straight 0.004, an
L-shaped drive about 0.4)."""


def lateral_spread(points: np.ndarray) -> float:
    """How far ``points`` (n, 3) are from a line: the square root of the second over the first
    eigenvalue of their covariance (0 on a line; 1 for an isotropic cloud)."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] < 2:
        return 0.0
    ev = np.linalg.eigvalsh(np.cov((p - p.mean(axis=0)).T, bias=True))  # ascending
    return float(np.sqrt(max(ev[1], 0.0) / ev[2])) if ev[2] > 0 else 0.0


def line_warning(T_ref: np.ndarray, kind: str) -> str | None:
    """A warning for an SE3 / Sim3 alignment on a nearly straight path (None otherwise): the
    rotation about the path's axis is then fixed by the positions' small sideways spread, so the
    aligned orientations, and ATE rot, show mostly that fit; positions and RPE do not depend on it."""
    if kind not in ("se3", "sim3"):
        return None
    s = lateral_spread(np.asarray(T_ref, dtype=float)[:, :3, 3])
    if s >= LINE_LIKE_SPREAD:
        return None
    return (f"the ground-truth positions lie nearly on a line (sideways spread {100 * s:.2g} % of their "
            f"extent): --align {kind} fixes the rotation about the path from that spread, so ATE rot "
            "shows mostly the alignment (ATE positions and RPE do not depend on it); --align-origin "
            "compares orientations from the first pose")


def umeyama(x_src: np.ndarray, y_dst: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R, t, c)`` with ``y ~ c R x + t`` for points (n, 3) (Umeyama, PAMI 1991).

    The same steps as ``evo.core.geometry.umeyama_alignment`` (eqs. 34-43), vectorised. Raises
    ``InputError`` when the points are degenerate (all equal, or on one line).
    """
    x = np.asarray(x_src, dtype=float)
    y = np.asarray(y_dst, dtype=float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"point sets must both be (n, 3), got {x.shape} and {y.shape}")
    n = x.shape[0]
    mean_x, mean_y, sigma_x, u, d, v, s = _umeyama_svd(x, y)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise InputError(
            f"alignment impossible: the {n} estimated positions are degenerate (a point or a line)"
        )
    R = u @ s @ v
    c = float(np.trace(np.diag(d) @ s) / sigma_x) if with_scale else 1.0
    t = mean_y - c * (R @ mean_x)
    return R, t, c


def _umeyama_svd(x: np.ndarray, y: np.ndarray):
    """Umeyama's means, variance of ``x``, SVD ``u d v`` of the cross-covariance and sign matrix ``s``."""
    n = x.shape[0]
    mean_x = x.mean(axis=0)
    mean_y = y.mean(axis=0)
    xc = x - mean_x
    sigma_x = 1.0 / n * np.linalg.norm(xc) ** 2
    cov_xy = (y - mean_y).T @ xc / n
    u, d, v = np.linalg.svd(cov_xy)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(v) < 0.0:
        s[2, 2] = -1.0
    return mean_x, mean_y, sigma_x, u, d, v, s


def sim3_scale(x_src: np.ndarray, y_dst: np.ndarray) -> float | None:
    """The scale ``c`` of ``umeyama(x_src, y_dst, with_scale=True)``, also for positions on one line
    (a straight path fixes the scale, only the rotation about the line is open); None when
    ``x_src``'s positions are all equal."""
    x = np.asarray(x_src, dtype=float)
    y = np.asarray(y_dst, dtype=float)
    _, _, sigma_x, _, d, _, s = _umeyama_svd(x, y)
    if not sigma_x > 0.0:
        return None
    return float(np.trace(np.diag(d) @ s) / sigma_x)


def align(T_ref: np.ndarray, T_est: np.ndarray, kind: str = "se3", n_frames: int | None = None) -> Alignment:
    """The alignment of ``T_est`` onto ``T_ref`` (both (n, 4, 4), associated pose for pose).

    ``kind``: ``none``, ``se3``, ``sim3`` or ``origin``; ``n_frames``: fit on the first N poses only
    (``evo_ape --n_to_align``; ignored by ``none`` and ``origin``).
    """
    T_ref = np.asarray(T_ref, dtype=float)
    T_est = np.asarray(T_est, dtype=float)
    if kind not in ALIGN_KINDS:
        raise InputError(f"--align {kind!r}: expected one of {', '.join(ALIGN_KINDS)}")
    if T_ref.shape != T_est.shape:
        raise ValueError(f"{T_ref.shape[0]} reference poses for {T_est.shape[0]} estimated poses")
    if kind == "none":
        return Alignment.identity()
    if kind == "origin":
        from vo.geometry import inv_T

        T = T_ref[0] @ inv_T(T_est[0])
        return Alignment("origin", T[:3, :3].copy(), T[:3, 3].copy(), 1.0)
    n = T_est.shape[0] if n_frames is None else int(n_frames)
    if n < 2 or n > T_est.shape[0]:
        raise InputError(f"--align-frames {n}: expected 2..{T_est.shape[0]} (the associated poses)")
    try:
        R, t, c = umeyama(T_est[:n, :3, 3], T_ref[:n, :3, 3], with_scale=(kind == "sim3"))
    except InputError as e:  # valid input (a short straight drive): say what to do instead
        raise DegenerateAlignment(
            f"{e}; --align {kind} needs positions that span a plane (a path that turns): use --align none, "
            "or --align-origin to make the first poses equal (evo_ape --align_origin)", str(e)
        ) from None
    return Alignment(kind, R, t, c)

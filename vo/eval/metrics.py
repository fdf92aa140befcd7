"""ATE, rotation ATE and RPE with evo's definitions (``evo/core/metrics.py``), vectorised.

- ATE: ``|t_est_aligned_i - t_ref_i|`` (evo's APE, ``PoseRelation.translation_part``).
- Rotation ATE: angle of ``R_est_i^T R_ref_i`` in degrees (APE, ``rotation_angle_deg``).
- RPE: ``E = inv(inv(Q_i) Q_j) inv(P_i) P_j`` for pairs ``(i, j)`` chosen on the estimate, either
  every ``delta`` frames (``i = 0, d, 2d, ...``; delta unit ``f``) or by travelled path length (each
  next pose is the first whose path length from the last one reaches ``delta`` metres; delta unit
  ``m``, evo's ``all_pairs=False``). Translation ``|t(E)|``, rotation angle of ``R(E)`` in degrees.

Statistics are evo's: rmse, mean, median, std (population), min, max, plus the count ``n``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vo.errors import InputError
from vo.geometry import inv_T  # [R^T, -R^T t], as evo's se3_inverse (a transpose, not a general inverse)


@dataclass(frozen=True)
class Stats:
    """Summary of an error array, the keys of ``vo eval --json`` (CONTRACT.md)."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    n: int

    @staticmethod
    def of(errors: np.ndarray) -> Stats:
        e = np.asarray(errors, dtype=float)
        if e.size == 0:
            raise ValueError("no errors to summarise")
        return Stats(
            rmse=float(np.sqrt(np.mean(e**2))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            n=int(e.size),
        )

    def as_dict(self) -> dict:
        return asdict(self)


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The orthogonal polar factor ``U V^T`` of matrices (n, 3, 3) with positive determinant.

    Newton's iteration ``X <- (X + X^-T) / 2`` converges quadratically to ``U V^T``; matrices read from
    pose files are within 1e-6 of a rotation, so three steps reach machine precision, far cheaper
    than a batched SVD. Matrices that have not converged after a few steps get the SVD.
    """
    X = np.array(M, dtype=float)
    for _ in range(6):
        r0, r1, r2 = X[:, 0], X[:, 1], X[:, 2]
        cof = np.stack([np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)], axis=1)
        det = np.einsum("ni,ni->n", r0, cof[:, 0])
        X_next = 0.5 * (X + cof / det[:, None, None])
        step = np.abs(X_next - X).max(axis=(1, 2))
        X = X_next
        if step.max() < 1e-15:
            break
    slow = ~(step < 1e-15)
    if slow.any():
        U, _, Vt = np.linalg.svd(M[slow])
        X[slow] = U @ Vt
    return X


def rotation_angles_rad(R: np.ndarray) -> np.ndarray:
    """Rotation angles (n,) of matrices (n, 3, 3), as evo's ``so3_log_angle`` computes them.

    evo takes the norm of ``scipy.spatial.transform.Rotation.from_matrix(R).as_rotvec()``; this is
    the same algorithm in plain numpy (agreeing to 1e-15, tested), without scipy's import cost:
    a matrix that is not orthogonal within 1e-12 is first replaced by its nearest rotation (``U V^T``
    of its SVD, see ``nearest_rotation``), then the quaternion comes from Shepperd's method (the
    largest of the diagonal and the trace picks the stable formula) and the angle is
    ``2 atan2(|q_xyz|, |q_w|)``.
    """
    R = np.array(R, dtype=float).reshape(-1, 3, 3)
    gram = R @ np.swapaxes(R, 1, 2)
    ortho = np.all(np.isclose(gram, np.eye(3), rtol=1e-5, atol=1e-12), axis=(1, 2))
    if not ortho.all():
        R[~ortho] = nearest_rotation(R[~ortho])
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    choice = np.argmax(np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2], tr], axis=1), axis=1)
    q = np.empty((R.shape[0], 4))  # x, y, z, w
    m = choice == 3
    q[m, 0] = R[m, 2, 1] - R[m, 1, 2]
    q[m, 1] = R[m, 0, 2] - R[m, 2, 0]
    q[m, 2] = R[m, 1, 0] - R[m, 0, 1]
    q[m, 3] = 1.0 + tr[m]
    for i in range(3):
        m = choice == i
        j, k = (i + 1) % 3, (i + 2) % 3
        q[m, i] = 1.0 - tr[m] + 2.0 * R[m, i, i]
        q[m, j] = R[m, j, i] + R[m, i, j]
        q[m, k] = R[m, k, i] + R[m, i, k]
        q[m, 3] = R[m, k, j] - R[m, j, k]
    q /= np.linalg.norm(q, axis=1)[:, None]
    return 2.0 * np.arctan2(np.linalg.norm(q[:, :3], axis=1), np.abs(q[:, 3]))


def ate_errors_m(T_ref: np.ndarray, T_est_aligned: np.ndarray) -> np.ndarray:
    """Position errors (n,) in metres of an already aligned estimate."""
    return np.linalg.norm(T_est_aligned[:, :3, 3] - T_ref[:, :3, 3], axis=1)


def ate_rot_errors_deg(T_ref: np.ndarray, T_est_aligned: np.ndarray) -> np.ndarray:
    """Rotation errors (n,) in degrees: the angle of ``R_est^T R_ref`` (evo APE ``rotation_angle_deg``)."""
    R_err = np.einsum("nji,njk->nik", T_est_aligned[:, :3, :3], T_ref[:, :3, :3])
    return np.rad2deg(rotation_angles_rad(R_err))


def rpe_pairs(T: np.ndarray, delta: float, delta_unit: str = "f") -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` of consecutive RPE pairs, evo's ``id_pairs_from_delta(all_pairs=False)``.

    ``delta_unit`` ``f``: frames (``delta`` a positive integer); ``m``: metres of travelled path.
    """
    n = T.shape[0]
    if delta_unit == "f":
        if delta <= 0 or float(delta) != int(delta):
            raise InputError(f"RPE delta {delta}: must be a positive whole number of frames")
        ids = np.arange(0, n, int(delta))
    elif delta_unit == "m":
        if not delta > 0:
            raise InputError(f"RPE delta {delta} m: must be positive")
        steps = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
        total = np.concatenate([[0.0], np.cumsum(steps)])
        ids_list = [0]
        # evo restarts the sum at zero after each chosen pose; summing each chunk from zero here
        # compares the same floats. The global cumulative sum only guesses the chunk's size.
        while True:
            i = ids_list[-1]
            guess = int(np.searchsorted(total, total[i] + delta, side="left")) - i
            width = max(2 * guess, 16)
            while True:
                run = np.cumsum(steps[i : i + width])
                k = int(np.searchsorted(run, delta, side="left"))
                if k < run.size or i + width >= steps.size:
                    break
                width *= 2
            if k >= run.size:
                break
            ids_list.append(i + k + 1)
        ids = np.asarray(ids_list)
    else:
        raise InputError(f"RPE delta unit {delta_unit!r}: expected 'f' (frames) or 'm' (metres)")
    if ids.size < 2:
        raise InputError(f"RPE delta {delta} {delta_unit}: no pose pairs in {n} poses (try a smaller delta)")
    return ids[:-1], ids[1:]


def rpe_errors(
    T_ref: np.ndarray, T_est: np.ndarray, delta: float = 1, delta_unit: str = "f"
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """RPE translation errors (m,) in metres, rotation errors (m,) in degrees and the pairs used."""
    i, j = rpe_pairs(T_est, delta, delta_unit)
    Q_rel = inv_T(T_ref[i]) @ T_ref[j]
    P_rel = inv_T(T_est[i]) @ T_est[j]
    E = inv_T(Q_rel) @ P_rel
    trans_m = np.linalg.norm(E[:, :3, 3], axis=1)
    rot_deg = np.rad2deg(rotation_angles_rad(E[:, :3, :3]))
    return trans_m, rot_deg, (i, j)


def ate(T_ref: np.ndarray, T_est: np.ndarray, align: str = "se3", align_frames: int | None = None) -> Stats:
    """ATE statistics in metres of ``T_est`` against ``T_ref`` (same length, associated) after ``align``.

    ``align``: ``none``, ``se3`` (``evo_ape -a``), ``sim3`` (``evo_ape -as``) or ``origin``.
    """
    from vo.eval.align import align as find_alignment

    a = find_alignment(T_ref, T_est, align, align_frames)
    return Stats.of(ate_errors_m(T_ref, a.apply(T_est)))


def rpe(T_ref: np.ndarray, T_est: np.ndarray, delta: float = 1, delta_unit: str = "f") -> tuple[Stats, Stats]:
    """RPE statistics (translation in metres, rotation in degrees) of an (aligned) estimate."""
    trans_m, rot_deg, _ = rpe_errors(T_ref, T_est, delta, delta_unit)
    return Stats.of(trans_m), Stats.of(rot_deg)

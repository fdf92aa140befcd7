"""Trajectory evaluation that agrees with evo (github MichaelGrupp/evo) to 1e-6 relative.

Python API (poses are ``(n, 4, 4)`` float arrays ``T_c0_ci``; stamps ``(n,)`` in seconds):

- ``vo.eval.io``: ``read_kitti_poses(path) -> T``, ``read_tum(path) -> (stamps_s, T)``,
  ``read_euroc_csv(path) -> (stamps_s, T)``, ``write_kitti_poses(path, T)``,
  ``write_tum_poses(path, stamps_s, T)``, ``format_kitti_poses(T) -> str``,
  ``format_tum_poses(stamps_s, T) -> str``.
- ``vo.eval.associate``: ``associate(stamps_ref_s, stamps_est_s, t_max_diff_s=0.01, t_offset_s=0.0)
  -> (i_ref, i_est)`` (evo's nearest-stamp association).
- ``vo.eval.align``: ``align(T_ref, T_est, kind="se3"|"sim3"|"none"|"origin", n_frames=None)
  -> Alignment`` with ``.apply(T_est)``, ``.scale``, ``.R``, ``.t``; ``umeyama(x, y, with_scale)``.
- ``vo.eval.metrics``: ``ate(T_ref, T_est, align="se3") -> Stats`` (metres; ``.rmse``, ``.mean``,
  ``.median``, ``.std``, ``.min``, ``.max``, ``.n``), ``rpe(T_ref, T_est, delta=1, delta_unit="f"|"m")
  -> (Stats trans_m, Stats rot_deg)``, ``ate_errors_m``, ``ate_rot_errors_deg``, ``rpe_errors``.
- ``vo.eval.kitti``: ``kitti_metrics(T_gt, T_est) -> dict`` (devkit protocol, 100..800 m),
  ``rel_metrics(T_gt, T_est) -> dict`` (10..50 % of the path), ``segment_errors(...)``.
- ``vo.eval.evaluate``: ``load_pair(gt_path, est_path, fmt=None) -> PosePair`` (read + associate) and
  ``evaluate(T_ref, T_est, align_kind="se3") -> Evaluation`` (everything; ``.as_dict()`` is the
  ``vo eval --json`` document of CONTRACT.md; ``.ate.rmse`` the headline number).
- ``vo.eval.plots.plot_evaluation(evaluation, "out.png")``; ``vo.eval.runs.summarise_runs(...)``.

Example::

    from vo.eval.evaluate import evaluate, load_pair
    pair = load_pair("ROOT/poses/00.txt", "OUT/00.txt")          # KITTI files: counts must match
    result = evaluate(pair.T_ref, pair.T_est, "se3")
    print(result.ate.rmse, result.kitti["t_err_pct"])
"""

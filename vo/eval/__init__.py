"""Trajectory evaluation that agrees with evo (github MichaelGrupp/evo) to 1e-6 relative.

Python API (all poses are ``(n, 4, 4)`` float arrays ``T_c0_ci``; stamps ``(n,)`` seconds):

- ``vo.eval.io``: ``read_kitti_poses(path)``, ``read_tum(path)``, ``read_euroc_csv(path)``,
  ``write_kitti_poses(path, T)``, ``write_tum_poses(path, stamps_s, T)``, ``format_kitti_poses(T)``,
  ``format_tum_poses(stamps_s, T)``.
"""

"""VO validation inside users' own test suites: ``assert_vo`` and the ``vo_validate`` pytest fixture.

``assert_vo(scene, mode, max_ate_m=...)`` does what ``vo validate`` does (render cached, run,
evaluate, judge) and raises ``AssertionError`` whose message is the table when a threshold is passed
or a run fails::

    from vo.testing import assert_vo

    def test_my_vo_on_the_street():
        assert_vo("scenes/kitti_urban.yaml", "stereo", max_ate_m=0.10, max_lost=0,
                  set=["frames=60", "rig.resolution_px=[620, 188]", ...])

The fixture keeps renders in pytest's cache (``.pytest_cache/d/synthvo_validate``, so a second
session renders nothing). Enable it in a ``conftest.py`` with ``pytest_plugins = ["vo.testing"]`` (or
``pytest -p vo.testing``)::

    def test_street(vo_validate):
        vo_validate("scenes/kitti_urban.yaml", "stereo", max_ate_m=0.10)

It is not registered as a ``pytest11`` entry point on purpose: installing synthvo should not load a
plugin into every pytest session of the environment.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from vo.validate import Report, Thresholds, validate_dataset, validate_scenes


def assert_vo(
    scene: str | os.PathLike,
    mode: str | Sequence[str] = "stereo",
    *,
    max_ate_m: float | None = None,
    max_drift_pct: float | None = None,
    max_scale_err_pct: float | None = None,
    max_lost: int | None = None,
    min_inlier_pct: float | None = None,
    config: str | os.PathLike | None = None,
    set: Sequence[str] = (),  # noqa: A002 - the command line's --set
    cache_dir: str | os.PathLike | None = None,
    sequence: str | None = None,
    align: str | None = None,
    faults=None,
) -> Report:
    """Validate ``scene`` (a scene file, or a dataset root with ground truth) in ``mode`` (one or
    several) and return the ``Report``; ``AssertionError`` with the table when anything fails.

    The thresholds replace the scene file's ``validate:`` ones; ``set`` takes scene and VO keys as
    ``vo validate --set`` does; ``faults`` a ``vo.faults.Faults`` (for testing the test).
    """
    modes = (mode,) if isinstance(mode, str) else tuple(mode)
    thresholds = Thresholds(max_ate_m, max_drift_pct, max_scale_err_pct, max_lost, min_inlier_pct)
    if Path(scene).is_dir():
        report = validate_dataset(
            scene, sequences=[sequence] if sequence else None, modes=modes, config_path=config,
            assignments=set, thresholds=thresholds, faults=faults, align=align or "se3",
        )
    else:
        report = validate_scenes(
            [scene], modes=modes, config_path=config, assignments=set, thresholds=thresholds,
            cache_dir=cache_dir, faults=faults, align=align,
        )
    if not report.passed:
        raise AssertionError(f"{report.summary_line()}\n{report.table()}")
    return report


try:
    import pytest
except ImportError:  # assert_vo works without pytest; only the fixture needs it
    pytest = None

if pytest is not None:

    @pytest.fixture
    def vo_validate(request, tmp_path_factory):
        """``assert_vo`` with renders cached in pytest's cache folder (a temporary one when the cache
        plugin is off)."""
        cache = getattr(request.config, "cache", None)
        if cache is not None:
            cache_dir = cache.mkdir("synthvo_validate")
        else:
            cache_dir = tmp_path_factory.mktemp("vo_cache")

        def check(scene, mode="stereo", **kwargs):
            kwargs.setdefault("cache_dir", cache_dir)
            return assert_vo(scene, mode, **kwargs)

        return check

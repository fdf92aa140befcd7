"""vo ablate's worker settings change how a run reads its input, never its result: decoded frames
from a process-wide cache (``vo.dataset.FrameCache``), no background loading thread, one OpenCV
thread give the same poses byte for byte as ``vo run``'s defaults; the cache is bounded and never
hands out a stale or writable frame."""

from __future__ import annotations

import os
import pickle

import cv2
import numpy as np
import pytest

from vo.ablate import RunSettings, settings_for
from vo.config import load_config
from vo.dataset import FrameCache, open_mono_lidar, open_sequence
from vo.errors import InputError
from vo.faults import Faults, apply_faults


@pytest.fixture
def cv_threads():
    """OpenCV's thread count restored after the test."""
    saved = cv2.getNumThreads()
    yield
    cv2.setNumThreads(saved)


def _poses(root, mode, cache, *, prefetch, noise_dn=0):
    config = load_config(None, [])
    if mode == "mono_lidar":
        from vo.estimators.mono_lidar import run_mono_lidar

        ds = apply_faults(open_mono_lidar(root, "00", cache), Faults(input_noise_dn=noise_dn, noise_seed=3))
        return run_mono_lidar(ds, config, prefetch=prefetch).T_c0_ci.tobytes()
    from vo.pipeline import run_sequence

    ds = apply_faults(open_sequence(root, "00", cache), Faults(input_noise_dn=noise_dn, noise_seed=3))
    return run_sequence(ds, config, mode, prefetch=prefetch).T_c0_ci.tobytes()


MODES_NOISE = [("stereo", 0), ("stereo", 1), ("descriptor", 0), ("mono_lidar", 0)]


@pytest.mark.parametrize("mode,noise_dn", MODES_NOISE)
def test_cached_frames_give_the_same_poses_byte_for_byte(short_street_half, mode, noise_dn, cv_threads):
    reference = _poses(short_street_half, mode, None, prefetch=True, noise_dn=noise_dn)  # vo run's way
    cache = FrameCache(1 << 30)
    cv2.setNumThreads(1)
    first = _poses(short_street_half, mode, cache, prefetch=False, noise_dn=noise_dn)  # fills the cache
    misses = cache.misses
    second = _poses(short_street_half, mode, cache, prefetch=False, noise_dn=noise_dn)  # every frame a hit
    n = len(open_sequence(short_street_half))
    # every left image (or image and scan) and the right images the estimator decoded (the flow
    # front end's at keyframes, noise added when decoded; the descriptor's at every frame) once,
    # then a hit each
    assert (n < misses < 2 * n) if mode == "stereo" else misses == 2 * n
    assert cache.misses == misses and cache.hits == misses
    assert first == reference and second == reference
    third = _poses(short_street_half, mode, cache, prefetch=True, noise_dn=noise_dn)  # cache and prefetch
    assert third == reference
    ds = pickle.loads(pickle.dumps(open_sequence(short_street_half, "00", cache)))  # readers still pickle
    assert len(ds) == n and len(ds.frame_cache) == 0


def _png(path, value, shape=(10, 20)):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.full(shape, value, np.uint8))
    return path


def test_frame_cache_is_bounded_read_only_and_never_stale(tmp_path):
    from vo.kitti_format import read_gray

    a = [_png(tmp_path / "a" / "image_0" / f"{i}.png", i) for i in range(4)]
    b = [_png(tmp_path / "b" / "image_0" / f"{i}.png", 100 + i) for i in range(2)]
    cache = FrameCache(3 * 200)  # three 10x20 images
    img = cache.get(a[0], read_gray)
    assert img[0, 0] == 0 and not img.flags.writeable
    with pytest.raises(ValueError):
        img[0, 0] = 1  # a shared frame cannot be changed by one run for the next
    assert cache.get(a[0], read_gray) is img and (cache.hits, cache.misses) == (1, 1)
    # A sequence larger than the budget is cached in part: its first frames stay, the rest is read
    # every time (no eviction of its own frames, so no thrashing).
    for p in a:
        cache.get(p, read_gray)
    assert len(cache) == 3 and cache.nbytes == 600
    assert cache.get(a[3], read_gray)[0, 0] == 3 and cache.get(a[1], read_gray) is cache.get(a[1], read_gray)
    # Another sequence's frames evict the old sequence's, least recently used first.
    cache.get(b[0], read_gray)
    assert len(cache) == 3 and cache.nbytes <= cache.max_bytes
    assert cache.get(b[0], read_gray)[0, 0] == 100
    # A file rewritten in place is read again (key: path, size, modification time).
    _png(a[1], 77, shape=(10, 21))
    assert cache.get(a[1], read_gray)[0, 0] == 77
    # A file that cannot be read raises every time and is not cached.
    bad = tmp_path / "a" / "image_0" / "bad.png"
    bad.write_bytes(b"not a png")
    for _ in range(2):
        with pytest.raises(InputError, match="bad.png"):
            cache.get(bad, read_gray)
    with pytest.raises(InputError, match="missing.png"):
        cache.get(tmp_path / "missing.png", read_gray)
    assert cache.nbytes <= cache.max_bytes
    # A reader sent to another process (pickled) takes an empty cache of the same size along.
    other = pickle.loads(pickle.dumps(cache))
    assert len(other) == 0 and other.max_bytes == cache.max_bytes and len(cache) > 0


def test_worker_settings_share_out_the_cores():
    assert settings_for(2, 2) == RunSettings(cv_threads=1, prefetch=False, frame_cache=True)
    assert settings_for(2, 1) == RunSettings(cv_threads=2, prefetch=True, frame_cache=True)
    assert settings_for(8, 2) == RunSettings(cv_threads=4, prefetch=True, frame_cache=True)
    assert settings_for(2, 6) == RunSettings(cv_threads=1, prefetch=False, frame_cache=True)
    from vo.ablate import VO_RUN, worker_settings

    assert VO_RUN == RunSettings(cv_threads=None, prefetch=True, frame_cache=False)
    cores = len(os.sched_getaffinity(0))
    assert worker_settings() == settings_for(cores, 1)  # outside a worker: this process alone

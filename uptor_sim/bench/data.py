"""The data-layer benchmark: loading every CMU BVH cold and cached against a bare ``np.fromstring`` parse.

Each pass times, in this order and on the same files, the *bare parse* (read each file and run
``np.fromstring`` over its motion section: the least any loader must do), the *cold load*
(``load_clip(path, cache=False)``: header, parse, checks, forward kinematics) and the *cached load*
(``load_clip`` from a populated temporary cache). The ratios of the best passes, cold / bare and
cached / bare, are the figures to compare: unlike seconds, they hold on any machine and under load,
because all three run side by side.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.errors import DataNotFoundError, UptorSimError
from uptor_sim.motion.io import load_clip
from uptor_sim.motion.sources import FETCH_HINT

__all__ = ["bare_parse", "bench_cmu", "bench_eth_ucy", "run_bench"]


@contextmanager
def _environment(name: str, value: str) -> Iterator[None]:
    """Set an environment variable for the duration of a block, then restore it."""
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if before is None:
            del os.environ[name]
        else:
            os.environ[name] = before


def _timed(task: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    result = task()
    return time.perf_counter() - start, result


def bare_parse(path: Path) -> np.ndarray:
    """The reference cost: read a BVH file and parse its motion numbers with ``np.fromstring``, nothing else."""
    text = path.read_text()
    body = text[text.index("MOTION") :].split("\n", 3)[3]
    return np.fromstring(body, sep=" ")


def bench_cmu(root: Path, repeat: int, status: Callable[[str], None] = lambda message: None) -> dict[str, Any]:
    """Best-of-``repeat`` seconds of the bare parse, the cold load and the cached load of every CMU BVH, and ratios."""
    files = sorted((root / "cmu" / "bvh").glob("*/*.bvh"))
    if not files:
        raise DataNotFoundError(f"no CMU BVH files under {root / 'cmu' / 'bvh'}; run `{FETCH_HINT}`")
    runs: dict[str, list[float]] = {"bare": [], "cold": [], "cached": []}
    with tempfile.TemporaryDirectory(prefix="uptor-bench-cache-") as cache, _environment("UPTOR_SIM_CACHE", cache):
        status(f"populating a temporary cache with {len(files)} CMU BVH files")
        populate_s, _ = _timed(lambda: [load_clip(f) for f in files])
        for k in range(repeat):
            status(f"pass {k + 1} of {repeat}: bare parse, cold load, cached load")
            runs["bare"].append(_timed(lambda: [bare_parse(f) for f in files])[0])
            cold_s, clips = _timed(lambda: [load_clip(f, cache=False) for f in files])
            cached_s, cached = _timed(lambda: [load_clip(f) for f in files])
            runs["cold"].append(cold_s)
            runs["cached"].append(cached_s)
    changed = [f for f, a, b in zip(files, clips, cached, strict=True) if not np.array_equal(a.joints, b.joints)]
    if changed:
        raise UptorSimError(f"{changed[0]}: the cached clip differs from the clip parsed from text")
    best = {name: min(seconds) for name, seconds in runs.items()}
    frames = sum(c.num_frames for c in clips)
    cold_ratio, cached_ratio = best["cold"] / best["bare"], best["cached"] / best["bare"]
    return {
        "files": len(files),
        "frames": frames,
        "bare_s": best["bare"],
        "cold_s": best["cold"],
        "cached_s": best["cached"],
        "runs_s": runs,
        "cache_populate_s": populate_s,
        "cold_frames_per_s": frames / best["cold"],
        "cached_frames_per_s": frames / best["cached"],
        "cold_ratio": cold_ratio,
        "cached_ratio": cached_ratio,
    }


def bench_eth_ucy(root: Path, repeat: int) -> dict[str, Any]:
    """Best-of-``repeat`` seconds to load the train, val and test tracks of every ETH/UCY fold present."""
    from uptor_sim.motion.eth_ucy import FOLDS, SPLITS, load_fold

    results = {}
    for fold in (f for f in FOLDS if (root / "eth_ucy" / f).is_dir()):
        seconds, tracks = [], []
        for _ in range(repeat):
            with warnings.catch_warnings():  # malformed lines are dropped with a warning
                warnings.simplefilter("ignore")
                elapsed_s, tracks = _timed(lambda fold=fold: [t for s in SPLITS for t in load_fold(root, fold, s)])
            seconds.append(elapsed_s)
        results[fold] = {
            "tracks": len(tracks),
            "points": sum(len(t.timestamps) for t in tracks),
            "seconds": min(seconds),
        }
    return results


def run_bench(root: Path, repeat: int, status: Callable[[str], None] = lambda message: None) -> dict[str, Any]:
    """The whole data benchmark as one JSON-ready record (machine, CMU BVH, ETH/UCY when present)."""
    result: dict[str, Any] = {
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
        },
        "root": str(root),
        "repeat": repeat,
        "cmu_bvh": bench_cmu(root, repeat, status),
    }
    if (root / "eth_ucy").is_dir():
        status(f"loading the ETH/UCY folds, {repeat} pass(es)")
        result["eth_ucy"] = bench_eth_ucy(root, repeat)
    return result

"""Sweeps: every (scenario, predictor, drop rate, seed) of a suite as picklable tasks, run in local processes.

Each episode depends only on its own task, so results are reproducible whatever the number of workers.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from uptor_sim.bench.closed_loop import EpisodeResult, Jitter, Suite, load_suite, run_episode, scenario_file
from uptor_sim.control.planner import Forecaster, PlannerConfig, make_forecaster

__all__ = ["EpisodeTask", "predictor_label", "run_suite", "suite_tasks"]


@dataclass(frozen=True)
class EpisodeTask:
    """Everything one episode depends on (picklable, for worker processes)."""

    scenario: str
    predictor: str
    seed: int
    drop_rate: float
    jitter: Jitter
    time_limit_s: float | None
    config: PlannerConfig


_FORECASTERS: dict[str, Forecaster] = {}


def predictor_label(spec: str) -> tuple[str, str]:
    """``"uptor=path/to.pt"`` -> ``("uptor", "path/to.pt")``; a bare name is its own label."""
    label, _, source = spec.partition("=")
    return (label, source) if source else (spec, spec)


def _forecaster(spec: str) -> Forecaster:
    """The forecaster of a predictor spec, made once per process."""
    if spec not in _FORECASTERS:
        _FORECASTERS[spec] = make_forecaster(predictor_label(spec)[1])
    return _FORECASTERS[spec]


def _init_worker() -> None:
    """One thread per worker for torch and BLAS, so that workers do not fight over the cores."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a declared dependency
        return
    torch.set_num_threads(1)


def _run_task(task: EpisodeTask) -> EpisodeResult:
    """Run one task, loading each predictor once per process."""
    return run_episode(
        task.scenario,
        _forecaster(task.predictor),
        task.seed,
        task.drop_rate,
        jitter=task.jitter,
        time_limit_s=task.time_limit_s,
        config=task.config,
        predictor_name=predictor_label(task.predictor)[0],
    )


def suite_tasks(
    suite: Suite,
    predictors: Sequence[str],
    drop_rates: Sequence[float],
    seeds: Iterable[int],
    config: PlannerConfig | None = None,
) -> list[EpisodeTask]:
    """Every (scenario, predictor, drop rate, seed) of a sweep, in a fixed order."""
    config = config or PlannerConfig()
    seeds = list(seeds)
    return [
        EpisodeTask(str(scenario_file(e.scenario)), p, s, float(r), suite.jitter, e.time_limit_s, config)
        for e in suite.scenarios
        for p in predictors
        for r in drop_rates
        for s in seeds
    ]


def run_suite(
    suite: str | Suite,
    predictors: Sequence[str],
    drop_rates: Sequence[float] = (0.0,),
    seeds: int | Iterable[int] = 1,
    workers: int = 1,
    *,
    config: PlannerConfig | None = None,
    progress: bool = True,
) -> list[EpisodeResult]:
    """Run every combination of a suite, in ``workers`` local processes (``forkserver``), with a progress bar.

    ``predictors`` are names or checkpoint paths, optionally labelled (``uptor=path/to.pt``); ``seeds`` is a
    count (seeds 0..n-1) or the seeds themselves. Results come back in task order.
    """
    from tqdm import tqdm

    suite = load_suite(suite) if isinstance(suite, str) else suite
    seeds = range(seeds) if isinstance(seeds, int) else seeds
    for spec in predictors:  # fail before starting workers, e.g. on a missing checkpoint
        _forecaster(spec)
    tasks = suite_tasks(suite, predictors, drop_rates, seeds, config)
    bar = tqdm(total=len(tasks), desc=f"closed loop ({suite.name})", unit="episode", disable=not progress)
    results: list[EpisodeResult | None] = [None] * len(tasks)
    if workers <= 1:
        for i, task in enumerate(tasks):
            results[i] = _run_task(task)
            bar.update()
    else:
        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        context = multiprocessing.get_context(method)
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker) as pool:
            futures = {pool.submit(_run_task, task): i for i, task in enumerate(tasks)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update()
    bar.close()
    return [r for r in results if r is not None]

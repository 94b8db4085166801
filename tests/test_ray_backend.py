"""Sweeps on Ray (a local Ray of 2 CPUs): records identical to the local backend's, episode by episode, and a
sweep stopped by SIGTERM keeps its finished episodes and resumes; a training sweep's run matches a local one."""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from uptor_sim.bench.closed_loop import TIMING_FIELDS, load_suite
from uptor_sim.bench.records import RESULTS_JSONL, read_records
from uptor_sim.bench.sweep import SweepInterrupted, run_sweep, suite_tasks

ray = pytest.importorskip("ray")

pytestmark = pytest.mark.data

SHORT_S = 2.0  # seconds of simulated time per episode


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _stripped(path: Path) -> dict[str, dict]:
    """Every record of a results.jsonl by key, timing fields left out (the JSON text of every float: every bit)."""
    rows = read_records(path / RESULTS_JSONL)
    return {row["key"]: {k: v for k, v in row["record"].items() if k not in TIMING_FIELDS} for row in rows}


def _terminate_after_first_record(path: Path) -> threading.Thread:
    """SIGTERM to this process once ``path`` holds a record (the sweep's main thread is waiting on Ray then)."""

    def watch() -> None:
        deadline = time.monotonic() + 300.0
        while not read_records(path) and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_ray_records_match_the_local_backend_and_survive_sigterm(
    data_root: Path, local_ray: None, tmp_path: Path
) -> None:
    from uptor_sim.bench.ray_backend import RayBackend

    tasks = suite_tasks(load_suite("tiny"), ["constant_velocity", "uptor"], [0.5], range(1))
    tasks = [dataclasses.replace(task, time_limit_s=SHORT_S) for task in tasks]
    run_sweep(tasks, tmp_path / "local", workers=1)

    watcher = _terminate_after_first_record(tmp_path / "ray" / RESULTS_JSONL)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SweepInterrupted, match="SIGTERM: stopped after"):
        run_sweep(tasks, tmp_path / "ray", backend=RayBackend(2))
    watcher.join()
    assert signal.getsignal(signal.SIGTERM) == before
    kept = _stripped(tmp_path / "ray")
    assert 1 <= len(kept) < len(tasks)

    backend = RayBackend(2)
    resumed = run_sweep(tasks, tmp_path / "ray", backend=backend, resume=True)
    assert not backend._running and ray.is_initialized()  # nothing left running; the test's Ray stays up
    local, on_ray = _stripped(tmp_path / "local"), _stripped(tmp_path / "ray")
    assert len(local) == len(tasks) and on_ray == local
    assert all(kept[key] == local[key] for key in kept)
    assert {r.predictor for r in resumed} == {"constant_velocity", "uptor"} and all(r.forecasts > 0 for r in resumed)


def test_a_training_run_on_ray_matches_the_local_one(
    data_root: Path, local_ray: None, tmp_path: Path, train_sweep_file: Path
) -> None:
    from uptor_sim.bench.ray_backend import RayBackend
    from uptor_sim.bench.train_sweep import load_train_sweep, run_train_sweep, run_training

    local = run_train_sweep(load_train_sweep(train_sweep_file, tmp_path / "local")[:1], tmp_path / "local")
    runs = load_train_sweep(train_sweep_file, tmp_path / "ray")[:1]
    on_ray = run_train_sweep(runs, tmp_path / "ray", backend=RayBackend(1, runner=run_training))
    assert [o.best_val_score for o in on_ray] == [o.best_val_score for o in local]
    assert [o.last_train_loss for o in on_ray] == [o.last_train_loss for o in local]
    assert Path(on_ray[0].best_path).is_file() and on_ray[0].best_path.startswith(str(tmp_path / "ray"))

"""Sweeps: a suite's scenario x planner x predictor x sensor x drop rate x seed as picklable tasks.

A backend executes tasks and returns records, nothing else: :class:`LocalBackend` runs them in this process
(``workers=1``) or in ``forkserver`` worker processes, one torch thread each and in the main process alike, so
that records are bit-identical whatever the number of workers. Scheduling, streaming, retries and resume live
in :func:`run_sweep`, in one place, so another backend (e.g. Ray) can run the same tasks into the same records.
Every finished episode is appended to ``OUT/results.jsonl`` and flushed to disk as it finishes
(:mod:`uptor_sim.bench.records`); SIGINT and SIGTERM stop the workers and keep what finished.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import multiprocessing
import multiprocessing.connection
import os
import pickle
import signal
import threading
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

from uptor_sim.bench.closed_loop import (
    DEFAULT_PLANNER,
    EpisodeResult,
    Jitter,
    Suite,
    load_suite,
    prepare_episode,
    run_episode,
)
from uptor_sim.bench.records import RecordLog, existing_records
from uptor_sim.control.planner import Forecaster, make_forecaster, planner_config
from uptor_sim.control.policy import check_planner, is_policy_spec, planner_label, policy_file
from uptor_sim.errors import ScenarioError, SweepError, UptorSimError

__all__ = [
    "SCENARIO_SENSOR",
    "Backend",
    "EpisodeTask",
    "LocalBackend",
    "SweepInterrupted",
    "TaskFailure",
    "episode_arguments",
    "predictor_label",
    "run_suite",
    "run_sweep",
    "run_task",
    "stream_tasks",
    "suite_task",
    "suite_tasks",
]

SCENARIO_SENSOR = "scenario"  # the sensor the scenario file declares, with no preset replacing it


@dataclass(frozen=True)
class EpisodeTask:
    """Everything one episode depends on (picklable, for worker processes and other backends)."""

    scenario: str  # a scenario file
    predictor: str  # a predictor name, a checkpoint path, or LABEL=SOURCE
    planner: str = DEFAULT_PLANNER  # a name of control.planner.PLANNER_VARIANTS, straight, or LABEL=policy.zip
    sensor: str = SCENARIO_SENSOR  # a sensor preset replacing the scenario's sensor, or "scenario"
    drop_rate: float | None = None  # replaces the sensor's whole-frame drop rate
    seed: int = 0
    jitter: Jitter = field(default_factory=Jitter)
    time_limit_s: float | None = None

    @property
    def key(self) -> str:
        """The task's identity in a sweep's records, e.g. ``crossing/uptor/sampling/kinect-metrabs/drop0.2/seed3``."""
        drop = "scenario" if self.drop_rate is None else f"{self.drop_rate:g}"
        label = predictor_label(self.predictor)[0]
        planner = planner_label(self.planner)
        return f"{Path(self.scenario).stem}/{label}/{planner}/{self.sensor}/drop{drop}/seed{self.seed}"

    def settings(self) -> dict[str, Any]:
        """What a stored record must match to stand for this task on resume: the task and its inputs' contents."""
        return {
            "scenario": Path(self.scenario).name,  # by name and content, so a moved checkout resumes
            "scenario_sha256": _file_sha256(self.scenario),
            "predictor": self.predictor,
            "predictor_sha256": _file_sha256(_predictor_file(self.predictor)),
            "planner": self.planner,
            "planner_sha256": _file_sha256(policy_file(self.planner)),
            "sensor": self.sensor,
            "drop_rate": self.drop_rate,
            "seed": self.seed,
            "jitter": self.jitter.model_dump(),
            "time_limit_s": self.time_limit_s,
        }


def _file_sha256(path: str | Path | None) -> str | None:
    """The SHA-256 of a file's bytes, or None when there is no such file."""
    if path is None or not Path(path).is_file():
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _predictor_file(spec: str) -> Path | None:
    """The checkpoint a predictor spec loads, or None for the analytic predictors and the oracles."""
    source = predictor_label(spec)[1]
    if source == "uptor":
        from uptor_sim.forecast.predictor import DEFAULT_CHECKPOINT

        return Path(DEFAULT_CHECKPOINT)
    return Path(source) if Path(source).suffix else None


def predictor_label(spec: str) -> tuple[str, str]:
    """``"uptor=path/to.pt"`` -> ``("uptor", "path/to.pt")``; a bare name is its own label."""
    label, _, source = spec.partition("=")
    return (label, source) if source else (spec, spec)


# --- executing one task (in any process) --------------------------------------------------------------------

_FORECASTERS: dict[str, Forecaster] = {}


def _forecaster(spec: str) -> Forecaster:
    """The forecaster of a predictor spec, made once per process."""
    if spec not in _FORECASTERS:
        _FORECASTERS[spec] = make_forecaster(predictor_label(spec)[1])
    return _FORECASTERS[spec]


def episode_arguments(task: EpisodeTask, forecaster: Forecaster | None = None) -> dict[str, Any]:
    """The :func:`run_episode` arguments of a task (``forecaster`` stands in for its predictor spec when given).

    :func:`uptor_sim.viz.rerun.record_episode` takes the same, so a recorded episode is the sweep's episode.
    """
    return {
        "scenario": task.scenario,
        "predictor": forecaster if forecaster is not None else predictor_label(task.predictor)[1],
        "seed": task.seed,
        "drop_rate": task.drop_rate,
        "sensor": None if task.sensor == SCENARIO_SENSOR else task.sensor,
        "jitter": task.jitter,
        "time_limit_s": task.time_limit_s,
        "config": None if is_policy_spec(task.planner) else planner_config(task.planner),
        "predictor_name": predictor_label(task.predictor)[0],
        "planner": task.planner,
    }


def run_task(task: EpisodeTask) -> EpisodeResult:
    """Run one task, loading each predictor once per process."""
    return run_episode(**episode_arguments(task, _forecaster(task.predictor)))


def check_tasks(tasks: Sequence[EpisodeTask]) -> None:
    """Fail before any work on what would fail later: unknown planners, predictors, sensors and drop rates.

    Each distinct (scenario, sensor, drop rate, time limit) is prepared once, which loads its clips (and so
    fills the clip cache the workers read).
    """
    keys = collections.Counter(task.key for task in tasks)
    duplicates = [key for key, count in keys.items() if count > 1]
    if duplicates:
        raise SweepError(f"the sweep lists the same task more than once: {duplicates[0]}")
    for name in dict.fromkeys(task.planner for task in tasks):
        check_planner(name)
    for spec in dict.fromkeys(task.predictor for task in tasks):
        _forecaster(spec)
    episodes = dict.fromkeys((t.scenario, t.sensor, t.drop_rate, t.time_limit_s, t.jitter) for t in tasks)
    for scenario, sensor, drop_rate, time_limit_s, jitter in episodes:
        preset = None if sensor == SCENARIO_SENSOR else sensor
        prepare_episode(scenario, 0, drop_rate, sensor=preset, jitter=jitter, time_limit_s=time_limit_s)


# --- backends -----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskFailure:
    """A task that did not produce a record: its error (raised again above) or a lost worker (retried)."""

    error: BaseException | None  # the exception the episode raised; None when the worker process died
    detail: str  # a traceback or the worker's exit code


class Backend(Protocol):
    """Executes tasks and hands back each one's record (or failure) as it finishes; nothing else."""

    def submit(self, key: str, task: EpisodeTask) -> None: ...

    def next_done(self) -> tuple[str, EpisodeResult | TaskFailure]: ...

    def close(self) -> None: ...


def _single_thread() -> int:
    """One thread for torch, OpenMP and BLAS, so that workers do not fight over cores and results do not depend
    on the thread count; returns the previous torch thread count."""
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    return previous


def _exit_when_closed(lifeline: multiprocessing.connection.Connection) -> None:
    """Exit this worker as soon as the main process closes its end of ``lifeline`` or dies (even by SIGKILL)."""

    def watch() -> None:
        with contextlib.suppress(EOFError, OSError):
            lifeline.recv()
        os._exit(0)

    threading.Thread(target=watch, name="lifeline", daemon=True).start()


def _worker_main(
    tasks: multiprocessing.connection.Connection,
    lifeline: multiprocessing.connection.Connection,
    runner: Callable[[Any], Any] = run_task,
) -> None:
    """A worker process: run the tasks received on ``tasks`` one by one and send back each record or failure."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the main one decides
    _exit_when_closed(lifeline)
    _single_thread()
    while True:
        try:
            key, task = tasks.recv()
        except EOFError:
            return
        try:
            outcome: Any = runner(task)
        except Exception as exc:
            outcome = TaskFailure(_picklable(exc), traceback.format_exc())
        tasks.send((key, outcome))


def _picklable(exc: BaseException) -> BaseException:
    """``exc`` itself when it survives pickling, else a RuntimeError with its text."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


@dataclass
class _Worker:
    process: Any
    tasks: multiprocessing.connection.Connection
    lifeline: multiprocessing.connection.Connection
    key: str | None = None  # the task it runs


class LocalBackend:
    """Runs tasks in this process (``workers=1``) or in ``workers`` ``forkserver`` processes.

    Each process loads a predictor once and uses one torch thread. A worker exits when the main process closes
    its lifeline pipe or dies, so neither :meth:`close` nor a SIGKILL of the main process leaves workers behind.
    A task is an episode unless ``runner`` (a picklable function of a task) says otherwise, e.g. a training run.
    """

    def __init__(self, workers: int = 1, runner: Callable[[Any], Any] = run_task) -> None:
        if workers < 1:
            raise SweepError(f"workers: expected at least 1, found {workers}")
        self.workers, self._runner = workers, runner
        self._queue: collections.deque[tuple[str, EpisodeTask]] = collections.deque()
        self._pool: list[_Worker] = []
        self._main_threads = _single_thread() if workers == 1 else None
        method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
        self._context = multiprocessing.get_context(method)

    def submit(self, key: str, task: EpisodeTask) -> None:
        self._queue.append((key, task))

    def worker_pids(self) -> list[int]:
        """The process ids of the running workers (none with ``workers=1``)."""
        return [worker.process.pid for worker in self._pool]

    def next_done(self) -> tuple[str, EpisodeResult | TaskFailure]:
        """Block until a task finishes; its key and record (or failure)."""
        if self.workers == 1:
            key, task = self._queue.popleft()
            try:
                return key, self._runner(task)
            except Exception as exc:
                return key, TaskFailure(exc, traceback.format_exc())
        self._dispatch()
        busy = [w for w in self._pool if w.key is not None]
        if not busy:
            raise SweepError("no task is running: nothing to wait for")
        ready = multiprocessing.connection.wait([w.tasks for w in busy] + [w.process.sentinel for w in busy])
        lost = next((w for w in busy if w.process.sentinel in ready), None)
        for worker in busy:
            if worker.tasks in ready:
                try:
                    key, outcome = worker.tasks.recv()
                except (EOFError, OSError):
                    lost = worker  # it died before answering
                    break
                worker.key = None
                return key, outcome
        assert lost is not None and lost.key is not None
        key = lost.key
        self._retire(lost)
        return key, TaskFailure(None, f"worker process {lost.process.pid} exited with {lost.process.exitcode}")

    def _dispatch(self) -> None:
        """Give queued tasks to idle workers, starting workers up to ``self.workers``."""
        while self._queue:
            idle = next((w for w in self._pool if w.key is None), None)
            if idle is None and len(self._pool) < self.workers:
                idle = self._start_worker()
            if idle is None:
                return
            key, task = self._queue.popleft()
            try:
                idle.tasks.send((key, task))
            except OSError:  # the worker died while idle: start another for the task
                self._queue.appendleft((key, task))
                self._retire(idle)
                continue
            idle.key = key

    def _start_worker(self) -> _Worker:
        mine, theirs = self._context.Pipe()
        lifeline_r, lifeline_w = self._context.Pipe(duplex=False)
        process = self._context.Process(target=_worker_main, args=(theirs, lifeline_r, self._runner), daemon=True)
        process.start()
        theirs.close()
        lifeline_r.close()
        worker = _Worker(process, mine, lifeline_w)
        self._pool.append(worker)
        return worker

    def _retire(self, worker: _Worker) -> None:
        """Forget a dead worker (its process is reaped)."""
        worker.lifeline.close()
        worker.process.join(timeout=5.0)
        worker.tasks.close()
        self._pool.remove(worker)

    def close(self) -> None:
        """Stop every worker now (a running episode is abandoned) and restore the main process's threads."""
        for worker in self._pool:
            worker.lifeline.close()  # the worker exits at once
        for worker in list(self._pool):
            worker.process.join(timeout=5.0)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()
            worker.tasks.close()
            self._pool.remove(worker)
        self._queue.clear()
        if self._main_threads is not None:
            import torch

            torch.set_num_threads(self._main_threads)
            self._main_threads = None

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- scheduling: what runs, streaming, retries, resume ----------------------------------------------------------


class SweepInterrupted(UptorSimError):
    """SIGINT or SIGTERM stopped a sweep; the finished episodes are kept in ``results.jsonl``."""

    def __init__(self, signal_name: str, done: int, total: int, path: Path) -> None:
        super().__init__(f"{signal_name}: stopped after {done} of {total} episodes; they are kept in {path}")
        self.signal_name, self.done, self.total, self.path = signal_name, done, total, path


class _Stop(BaseException):
    """Raised by the signal handler in the main thread."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signal_name = signal.Signals(signum).name


def _raise_stop(signum: int, _frame: FrameType | None) -> None:
    raise _Stop(signum)


class _StopOnSignals:
    """Turns SIGINT and SIGTERM into :class:`_Stop` while a sweep runs (in the main thread only)."""

    def __enter__(self) -> None:
        self.saved: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self.saved[signum] = signal.signal(signum, _raise_stop)

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self.saved.items():
            signal.signal(signum, handler)


def run_sweep(
    tasks: Sequence[EpisodeTask],
    out_dir: str | Path,
    *,
    backend: Backend | None = None,
    workers: int = 1,
    resume: bool = False,
    replace: bool = False,
    retries: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> list[EpisodeResult]:
    """Run ``tasks`` into ``OUT/results.jsonl`` and return every record, in task order.

    Records already in the file are kept and their tasks skipped when ``resume`` (their settings must match);
    ``replace`` starts the file afresh; otherwise a folder that already holds records is refused. A task whose
    worker died is run again up to ``retries`` times; an error raised by an episode stops the sweep. SIGINT and
    SIGTERM stop it too (:class:`SweepInterrupted`); what finished stays on disk either way.
    """
    log = RecordLog(out_dir)
    done = {} if replace else existing_records(log, tasks, resume=resume)
    check_tasks(tasks)
    if replace:
        log.clear()
    stream_tasks(tasks, log, done, backend or LocalBackend(workers), retries=retries, progress=progress)
    return [done[task.key] for task in tasks]


def stream_tasks(
    tasks: Sequence[Any],
    log: RecordLog,
    done: dict[str, Any],
    backend: Backend,
    *,
    retries: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """Run the ``tasks`` (each with a ``key``) not yet in ``done`` on ``backend``, appending each result to ``log``
    and to ``done`` as it finishes; the backend is closed at the end, whatever happens.

    A task whose worker died is run again up to ``retries`` times; an error raised by a task stops the run, and
    SIGINT and SIGTERM stop it too (:class:`SweepInterrupted`). Episodes and training runs alike go through here.
    """
    by_key = {task.key: task for task in tasks}
    attempts = collections.Counter[str]()
    if progress is not None:
        progress(len(done), len(tasks))
    with _StopOnSignals():
        try:
            with log.appending():
                for task in tasks:
                    if task.key not in done:
                        backend.submit(task.key, task)
                while len(done) < len(tasks):
                    key, outcome = backend.next_done()
                    if isinstance(outcome, TaskFailure):
                        attempts[key] += 1
                        if outcome.error is None and attempts[key] <= retries:
                            backend.submit(key, by_key[key])
                            continue
                        raise _task_error(key, outcome)
                    log.append(by_key[key], outcome)
                    done[key] = outcome
                    if progress is not None:
                        progress(len(done), len(tasks))
        except _Stop as stop:
            raise SweepInterrupted(stop.signal_name, len(done), len(tasks), log.path) from None
        finally:
            backend.close()


def _task_error(key: str, failure: TaskFailure) -> BaseException:
    """The error to raise for a failed task: the episode's own error with the task named, or a SweepError."""
    if isinstance(failure.error, UptorSimError):
        return type(failure.error)(f"task {key}: {failure.error}") if _rebuildable(failure.error) else failure.error
    if failure.error is None:
        return SweepError(f"task {key}: {failure.detail}, again after retrying")
    return SweepError(f"task {key} failed:\n{failure.detail}")


def _rebuildable(error: BaseException) -> bool:
    return len(error.args) == 1 and isinstance(error.args[0], str)


# --- suites -----------------------------------------------------------------------------------------------------


def suite_tasks(
    suite: Suite,
    predictors: Sequence[str],
    drop_rates: Sequence[float],
    seeds: Iterable[int],
    *,
    planners: Sequence[str] = (DEFAULT_PLANNER,),
    sensors: Sequence[str] = (SCENARIO_SENSOR,),
) -> list[EpisodeTask]:
    """Every (scenario, planner, predictor, sensor, drop rate, seed) of a sweep, in a fixed order."""
    seeds = list(seeds)
    return [
        EpisodeTask(entry.scenario, p, planner, sensor, float(r), s, suite.jitter, entry.time_limit_s)
        for entry in suite.scenarios
        for planner in planners
        for p in predictors
        for sensor in sensors
        for r in drop_rates
        for s in seeds
    ]


def suite_task(
    suite: str | Suite,
    suites_path: str | Path,
    scenario: str,
    predictor: str,
    *,
    planner: str = DEFAULT_PLANNER,
    sensor: str | None = None,
    drop_rate: float | None = None,
    seed: int = 0,
) -> EpisodeTask:
    """The task of episode ``seed`` of ``scenario`` in a suite: the suite's jitter and the entry's time limit."""
    suite = load_suite(suite, suites_path) if isinstance(suite, str) else suite
    wanted = Path(scenario).stem
    entry = next((e for e in suite.scenarios if Path(e.scenario).stem == wanted), None)
    if entry is None:
        found = ", ".join(Path(e.scenario).stem for e in suite.scenarios)
        raise ScenarioError(f"suite {suite.name!r} has no scenario {wanted!r}; it has {found}")
    sensor = sensor or SCENARIO_SENSOR
    return EpisodeTask(entry.scenario, predictor, planner, sensor, drop_rate, seed, suite.jitter, entry.time_limit_s)


def run_suite(
    suite: str | Suite,
    predictors: Sequence[str],
    drop_rates: Sequence[float] = (0.0,),
    seeds: int | Iterable[int] = 1,
    workers: int = 1,
    *,
    out_dir: str | Path,
    planners: Sequence[str] = (DEFAULT_PLANNER,),
    sensors: Sequence[str] = (SCENARIO_SENSOR,),
    resume: bool = False,
    replace: bool = False,
    progress: bool = True,
    backend: Backend | None = None,
) -> list[EpisodeResult]:
    """Run every combination of a suite into ``OUT/results.jsonl`` (see :func:`run_sweep`), with a progress bar.

    ``predictors`` are names or checkpoint paths, optionally labelled (``uptor=path/to.pt``); ``seeds`` is a
    count (seeds 0..n-1) or the seeds themselves; ``backend`` (e.g. a Ray one) replaces the local ``workers``.
    Records come back in task order.
    """
    suite = load_suite(suite) if isinstance(suite, str) else suite
    seeds = range(seeds) if isinstance(seeds, int) else seeds
    tasks = suite_tasks(suite, predictors, drop_rates, seeds, planners=planners, sensors=sensors)
    with _ProgressBar(f"closed loop ({suite.name})", progress) as bar:
        return run_sweep(tasks, out_dir, backend=backend, workers=workers, resume=resume, replace=replace, progress=bar)


class _ProgressBar:
    """A callable ``(done, total)`` moving a :func:`uptor_sim.progress.progress` bar (None when disabled)."""

    def __init__(self, description: str, enabled: bool) -> None:
        self.description, self.enabled = description, enabled
        self.bar: Any = None
        self.shown = 0

    def __enter__(self) -> Callable[[int, int], None] | None:
        return self.update if self.enabled else None

    def update(self, done: int, total: int) -> None:
        if self.bar is None:
            from uptor_sim.progress import progress

            self.bar = progress(total=total, desc=self.description, unit="episode")
        self.bar.update(done - self.shown)
        self.shown = done

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()

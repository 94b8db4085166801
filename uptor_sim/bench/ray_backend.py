"""Sweeps on Ray: the tasks of :mod:`uptor_sim.bench.sweep` run as Ray tasks, on this machine or a cluster.

:class:`RayBackend` is a :class:`~uptor_sim.bench.sweep.Backend`: :func:`~uptor_sim.bench.sweep.run_sweep`
schedules, streams, retries and resumes exactly as with the local backend. Each task runs ``runner(task)``
(one episode by default) in a Ray worker process with one torch thread; Ray reuses its worker processes, so the
per-process cache of :func:`~uptor_sim.bench.sweep.run_task` loads each predictor once per process, and a record
is bit-identical to the local backend's. At most ``workers`` tasks are in flight at once; the cluster runs them
as its CPUs allow, and an autoscaling cluster grows to them. Ray is an optional dependency (``pip install
'uptor-sim[ray]'``); see docs/scaling.md.
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import threading
import traceback
from collections.abc import Callable, Iterator
from typing import Any

from uptor_sim.bench.sweep import TaskFailure, _picklable, _single_thread, run_task
from uptor_sim.errors import ConfigError, SweepError

__all__ = ["FORWARDED_ENV", "RayBackend", "import_ray"]

FORWARDED_ENV = ("UPTOR_SIM_DATA", "UPTOR_SIM_CACHE")
"""Variables of the driver's environment that every Ray task sees (the data must be at that path on every node)
when the backend joins a Ray started elsewhere (a local Ray it starts inherits the whole environment)."""

WAIT_S = 0.5  # longest blocking wait, so that SIGINT and SIGTERM reach the sweep at once


def import_ray() -> Any:
    """The ``ray`` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--backend ray needs Ray: pip install 'uptor-sim[ray]' (or `make venv`, which installs it)"
        ) from None
    return ray


@contextlib.contextmanager
def _signals_held(caught: list[int]) -> Iterator[None]:
    """Catch SIGINT and SIGTERM into ``caught`` while Ray blocks, for :meth:`RayBackend._deliver` to hand on.

    Ray runs Python's signal handlers inside its blocking calls and carries only a KeyboardInterrupt out of them;
    the exception a sweep's handler raises would surface there as a SystemError.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {signum: signal.signal(signum, lambda n, _: caught.append(n)) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)


def _execute(runner: Callable[[Any], Any], task: Any) -> Any:
    """One task in a Ray worker process: its result, or the :class:`TaskFailure` of the error it raised."""
    _single_thread()
    try:
        return runner(task)
    except Exception as exc:
        return TaskFailure(_picklable(exc), traceback.format_exc())


class RayBackend:
    """Runs tasks as Ray tasks (``num_cpus`` and ``num_gpus`` each), at most ``workers`` at a time.

    Connects to the cluster at ``address`` (``auto``, ``HOST:PORT`` or ``ray://HOST:10001``), to the Ray this
    process already started, or starts a local one with all this machine's CPUs; only a Ray it started is
    shut down by :meth:`close`. ``workers=None`` is the cluster's CPUs divided by ``num_cpus``.
    """

    def __init__(
        self,
        workers: int | None = None,
        *,
        address: str | None = None,
        runner: Callable[[Any], Any] = run_task,
        num_cpus: float = 1.0,
        num_gpus: float = 0.0,
    ) -> None:
        if workers is not None and workers < 1:
            raise SweepError(f"workers: expected at least 1, found {workers}")
        self._ray = ray = import_ray()
        self._started = not ray.is_initialized()
        if self._started:
            ray.init(address=address, **({"include_dashboard": False} if address is None else {}))
        self.cluster_cpus = float(ray.cluster_resources().get("CPU", 1.0))
        self.workers = workers or max(1, int(self.cluster_cpus // num_cpus))
        # a Ray started here inherits this process's environment; one started elsewhere is told the data's path
        env = {} if self._started else {name: os.environ[name] for name in FORWARDED_ENV if name in os.environ}
        self._remote = ray.remote(_execute).options(
            num_cpus=num_cpus, num_gpus=num_gpus, max_retries=0, runtime_env={"env_vars": env} if env else None
        )
        self._runner = runner
        self._queue: collections.deque[tuple[str, Any]] = collections.deque()
        self._running: dict[Any, str] = {}  # object ref -> task key
        self._caught: list[int] = []  # signals that arrived while Ray blocked

    def submit(self, key: str, task: Any) -> None:
        self._queue.append((key, task))

    def next_done(self) -> tuple[str, Any]:
        """Block until a task finishes; its key and result, or a failure (a lost worker has no error: retried)."""
        self._deliver()
        while self._queue and len(self._running) < self.workers:
            key, task = self._queue.popleft()
            self._running[self._remote.remote(self._runner, task)] = key
        if not self._running:
            raise SweepError("no task is running: nothing to wait for")
        while True:
            with _signals_held(self._caught):
                ready, _ = self._ray.wait(list(self._running), num_returns=1, timeout=WAIT_S)
            if ready:
                break
            self._deliver()
        key = self._running.pop(ready[0])
        with _signals_held(self._caught):  # delivered on the next call, once this result is on disk
            try:
                return key, self._ray.get(ready[0])
            except self._ray.exceptions.RayTaskError as exc:  # the task could not start there, e.g. an import failed
                return key, TaskFailure(RuntimeError(str(exc)), str(exc))
            except self._ray.exceptions.RayError as exc:  # the worker process or its node died
                return key, TaskFailure(None, f"Ray lost the task: {type(exc).__name__}: {exc}")

    def _deliver(self) -> None:
        """Hand a signal caught while Ray blocked to the handler in place now (a sweep's: it stops the sweep)."""
        if self._caught:
            signum = self._caught[0]
            self._caught.clear()
            signal.raise_signal(signum)

    def close(self) -> None:
        """Cancel every task still queued or running (its worker process is stopped) and shut down a Ray we started."""
        for ref in self._running:
            self._ray.cancel(ref, force=True)
        self._running.clear()
        self._queue.clear()
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Sweeps that lose nothing: records streamed to results.jsonl, resume with checked settings, clean stops.

The scheduler tests use a scripted backend (no episodes run); the others run real, short episodes of the
``tiny`` suite: bit-identical records whatever the number of workers, and a benchmark process stopped by
SIGTERM and SIGKILL mid-sweep, then resumed, with no process of it left behind.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path

import pytest

from uptor_sim.bench.closed_loop import TIMING_FIELDS, EpisodeResult, load_suite
from uptor_sim.bench.records import RESULTS_JSONL, RecordLog, read_records, write_atomic
from uptor_sim.bench.sweep import EpisodeTask, LocalBackend, TaskFailure, run_sweep, suite_tasks
from uptor_sim.errors import ScenarioError, SweepError

SHORT_S = 3.0  # time limit of the real episodes here: enough for the robot to meet the person


def _tiny_tasks(predictors: list[str], drop_rates: list[float], seeds: int) -> list[EpisodeTask]:
    tasks = suite_tasks(load_suite("tiny"), predictors, drop_rates, range(seeds))
    return [dataclasses.replace(task, time_limit_s=SHORT_S) for task in tasks]


def _record(task: EpisodeTask, collision: bool = False) -> EpisodeResult:
    """A made-up record for a task (the scheduler tests never run an episode)."""
    values = {name: math.nan for name, f in EpisodeResult.__dataclass_fields__.items() if f.type == "float"}
    labels = {
        "scenario": Path(task.scenario).stem,
        "predictor": task.predictor,
        "planner": task.planner,
        "sensor": task.sensor,
        "seed": task.seed,
        "drop_rate": task.drop_rate,
    }
    flags = {"success": not collision, "collision": collision, "wall_collision": False}
    counts = {"forecasts": 0, "steps": 1}
    words = {"outcome": "collision" if collision else "goal", "collision_fault": "robot" if collision else "none"}
    return EpisodeResult(**{**values, **labels, **flags, **counts, **words})


class ScriptedBackend:
    """A backend that returns made-up records in submission order, and the failures it is told to."""

    def __init__(self, failures: dict[str, list[TaskFailure]] | None = None) -> None:
        self.failures = failures or {}
        self.queue: deque[tuple[str, EpisodeTask]] = deque()
        self.submitted: list[str] = []
        self.closed = False

    def submit(self, key: str, task: EpisodeTask) -> None:
        self.submitted.append(key)
        self.queue.append((key, task))

    def next_done(self) -> tuple[str, EpisodeResult | TaskFailure]:
        key, task = self.queue.popleft()
        if self.failures.get(key):
            return key, self.failures[key].pop(0)
        return key, _record(task)

    def close(self) -> None:
        self.closed = True


@pytest.fixture
def tasks(data_root: Path) -> list[EpisodeTask]:
    return _tiny_tasks(["none", "constant_velocity"], [0.0, 0.5], 2)


def test_records_stream_to_disk_and_a_folder_with_records_is_not_overwritten(
    tasks: list[EpisodeTask], tmp_path: Path
) -> None:
    backend = ScriptedBackend()
    results = run_sweep(tasks, tmp_path, backend=backend)
    rows = read_records(tmp_path / RESULTS_JSONL)
    assert [row["key"] for row in rows] == [task.key for task in tasks] == backend.submitted
    assert [EpisodeResult.from_dict(row["record"]) for row in rows][:1] == results[:1]
    assert rows[0]["settings"]["scenario_sha256"] and rows[0]["settings"]["time_limit_s"] == SHORT_S
    assert backend.closed
    with pytest.raises(SweepError, match="already holds 16 finished episodes: pass --resume"):
        run_sweep(tasks, tmp_path, backend=ScriptedBackend())
    assert len(read_records(tmp_path / RESULTS_JSONL)) == 16  # nothing lost
    run_sweep(tasks[:3], tmp_path, backend=ScriptedBackend(), replace=True)
    assert len(read_records(tmp_path / RESULTS_JSONL)) == 3


def test_resume_runs_only_the_missing_tasks_and_checks_their_settings(tasks: list[EpisodeTask], tmp_path: Path) -> None:
    run_sweep(tasks[:5], tmp_path, backend=ScriptedBackend())
    path = tmp_path / RESULTS_JSONL
    path.write_bytes(path.read_bytes() + b'{"key": "cut short by a ki')  # the writer was killed mid-line
    backend = ScriptedBackend()
    results = run_sweep(tasks, tmp_path, backend=backend, resume=True)
    assert backend.submitted == [task.key for task in tasks[5:]]
    assert len(results) == len(tasks) and len(read_records(path)) == len(tasks)
    assert path.read_bytes().endswith(b"}\n")

    longer = [dataclasses.replace(task, time_limit_s=SHORT_S + 1) for task in tasks]
    with pytest.raises(SweepError, match=r"time_limit_s = 3\.0, this sweep has 4\.0"):
        run_sweep(longer, tmp_path, backend=ScriptedBackend(), resume=True)
    with pytest.raises(SweepError, match="which this sweep does not run"):
        run_sweep(tasks[:4], tmp_path, backend=ScriptedBackend(), resume=True)


def test_a_lost_worker_is_retried_and_an_episode_error_stops_the_sweep_keeping_the_rest(
    tasks: list[EpisodeTask], tmp_path: Path
) -> None:
    lost = TaskFailure(None, "worker process 1 exited with -9")
    backend = ScriptedBackend({tasks[1].key: [lost]})
    assert len(run_sweep(tasks, tmp_path / "retried", backend=backend)) == len(tasks)
    assert backend.submitted.count(tasks[1].key) == 2

    broken = TaskFailure(ScenarioError("people[0].clip: no such clip"), "Traceback ...")
    backend = ScriptedBackend({tasks[3].key: [broken]})
    with pytest.raises(ScenarioError, match=f"task {tasks[3].key}: people"):
        run_sweep(tasks, tmp_path / "broken", backend=backend)
    assert [row["key"] for row in read_records(tmp_path / "broken" / RESULTS_JSONL)] == [t.key for t in tasks[:3]]
    assert backend.closed


def test_bad_outputs_and_tasks_are_refused_before_any_work(tasks: list[EpisodeTask], tmp_path: Path) -> None:
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    for out, message in ((a_file, "found an existing file"), (a_file / "sub", "cannot write there")):
        with pytest.raises(SweepError, match=message):
            run_sweep(tasks, out, backend=ScriptedBackend())
    unknown = [dataclasses.replace(tasks[0], planner="no-such-planner")]
    with pytest.raises(ScenarioError, match="no-such-planner"):
        run_sweep(unknown, tmp_path / "planner", backend=ScriptedBackend())
    with pytest.raises(SweepError, match="more than once"):
        run_sweep(tasks[:1] * 2, tmp_path / "twice", backend=ScriptedBackend())
    assert not (tmp_path / "planner" / RESULTS_JSONL).exists()


def test_write_atomic_replaces_the_whole_file(tmp_path: Path) -> None:
    path = write_atomic(tmp_path / "a" / "summary.json", json.dumps({"v": 1}))
    write_atomic(path, json.dumps({"v": 2}))
    assert json.loads(path.read_text()) == {"v": 2}
    assert [p.name for p in path.parent.iterdir()] == ["summary.json"]
    with pytest.raises(SweepError, match="outside"):
        RecordLog(tmp_path / "log").append(EpisodeTask("x.yaml", "none"), _record(EpisodeTask("x.yaml", "none")))


def test_records_are_bit_identical_with_one_or_two_workers(data_root: Path, tmp_path: Path) -> None:
    tasks = _tiny_tasks(["constant_velocity", "uptor"], [0.5], 1)
    one = run_sweep(tasks, tmp_path / "one", workers=1)
    two = run_sweep(tasks, tmp_path / "two", workers=2)

    def stripped(rows: list[dict]) -> dict[str, dict]:
        return {row["key"]: {k: v for k, v in row["record"].items() if k not in TIMING_FIELDS} for row in rows}

    lines_one, lines_two = (read_records(tmp_path / name / RESULTS_JSONL) for name in ("one", "two"))
    assert stripped(lines_one) == stripped(lines_two)  # the JSON text of every float, so every bit
    assert len(lines_one) == len(tasks) and [r.seed for r in one] == [r.seed for r in two]
    assert all(r.forecasts > 0 for r in one) and {r.predictor for r in two} == {"constant_velocity", "uptor"}


def test_a_worker_killed_mid_episode_is_replaced_and_its_task_run_again(data_root: Path, tmp_path: Path) -> None:
    tasks = _tiny_tasks(["none"], [0.0], 1)[:1]
    backend = LocalBackend(workers=2)
    killed: list[int] = []

    def kill_first_worker() -> None:
        while not backend.worker_pids():
            time.sleep(0.05)
        killed.append(backend.worker_pids()[0])
        os.kill(killed[0], signal.SIGKILL)

    killer = threading.Thread(target=kill_first_worker)
    killer.start()
    (result,) = run_sweep(tasks, tmp_path, backend=backend)
    killer.join()
    assert result.steps > 0 and len(killed) == 1  # the sweep finished although its first worker was killed
    assert not _alive(set(killed))


# --- a benchmark process stopped mid-sweep ----------------------------------------------------------------------


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (children, grandchildren, ...), from /proc."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(pid)
    return alive


def _wait_gone(pids: set[int], timeout_s: float = 20.0) -> set[int]:
    deadline = time.monotonic() + timeout_s
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    return _alive(pids)


def _start(argv: list[str]) -> subprocess.Popen[str]:
    command = [sys.executable, "-c", "import sys; from uptor_sim.cli import main; sys.exit(main(sys.argv[1:]))"]
    return subprocess.Popen([*command, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_records(path: Path, count: int, process: subprocess.Popen[str], timeout_s: float = 600.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(read_records(path)) < count:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no episode finished in time"
        time.sleep(0.1)


@pytest.fixture
def short_suites(data_root: Path, tmp_path: Path) -> Path:
    """A suites file with the suite ``short``: the ``tiny`` scenarios cut to 2 s."""
    suites = tmp_path / "suites.yaml"
    scenarios = [{"scenario": entry.scenario, "time_limit_s": 2.0} for entry in load_suite("tiny").scenarios]
    suites.write_text(json.dumps({"short": {"jitter": {"position_m": 0.2}, "scenarios": scenarios}}))
    return suites


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process tree from /proc")
def test_sigterm_and_sigkill_mid_sweep_leave_no_processes_and_resume_finishes(
    short_suites: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    options = "--predictors none,oracle --sensors scenario --drop-rates 0 --seeds 2 --workers 2"
    argv = ["bench", "closed-loop", "--suite", "short", "--suites-file", str(short_suites), *options.split()]
    argv += ["--out", str(out)]
    jsonl = out / RESULTS_JSONL

    process = _start(argv)
    _wait_for_records(jsonl, 1, process)
    family = _descendants(process.pid)
    assert len(family) >= 3  # the forkserver, the resource tracker, the workers
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, err
    assert "SIGTERM: stopped after" in err and "resume with: uptor-sim bench closed-loop" in err and "--resume" in err
    assert "Traceback" not in err
    assert not _wait_gone(family)
    kept = len(read_records(jsonl))
    assert 1 <= kept < 8

    process = _start([*argv, "--resume"])
    _wait_for_records(jsonl, kept + 1, process)
    family = _descendants(process.pid)
    process.kill()
    process.wait(timeout=30)
    assert not _wait_gone(family), "workers outlived the killed benchmark"
    kept = len(read_records(jsonl))

    process = _start([*argv, "--resume"])
    out_text, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    rows = read_records(jsonl)
    assert len(rows) == 8 and len({row["key"] for row in rows}) == 8
    assert len(json.loads((out / "results.json").read_text())["episodes"]) == 8
    assert (out / "report.md").is_file() and "8 episodes" in out_text
    assert kept < 8


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process tree from /proc")
def test_ctrl_c_stops_a_sweep_run_in_the_main_process_and_says_how_to_resume(
    short_suites: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    options = "--predictors none --sensors scenario --drop-rates 0 --seeds 3 --workers 1"
    argv = ["bench", "closed-loop", "--suite", "short", "--suites-file", str(short_suites), *options.split()]
    argv += ["--out", str(out)]
    process = _start(argv)
    _wait_for_records(out / RESULTS_JSONL, 1, process)
    family = _descendants(process.pid)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGINT, err
    assert "SIGINT: stopped after" in err and "--resume" in err and "Traceback" not in err
    assert not _wait_gone(family)
    assert 1 <= len(read_records(out / RESULTS_JSONL)) < 6


def test_sweep_in_this_process_restores_its_signal_handlers(tasks: list[EpisodeTask], tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    run_sweep(tasks[:2], tmp_path, backend=ScriptedBackend())
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before

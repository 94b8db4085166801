"""Sweeps of training runs (seeds, configurations) as tasks of a sweep backend: local processes or Ray.

A sweep file (YAML) holds ``base``, the :class:`~uptor_sim.forecast.train.TrainSettings` fields every run shares,
and ``grid``, lists of values whose every combination is one run::

    base: {protocol: nav-2s, epochs: 5, sensors: none}
    grid: {seed: [0, 1, 2], lr: [0.001, 0.0005]}

Run ``seed1-lr0.0005`` trains into ``OUT/runs/seed1-lr0.0005/`` (best.pt, last.pt, log.jsonl) and its outcome
becomes one line of ``OUT/results.jsonl``, streamed, resumed and stopped by the same code as an episode sweep
(:func:`~uptor_sim.bench.sweep.stream_tasks`); a run stopped half-way continues from its ``last.pt``.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from uptor_sim.bench.records import RecordLog, existing_records
from uptor_sim.bench.sweep import Backend, LocalBackend, stream_tasks
from uptor_sim.errors import ConfigError
from uptor_sim.forecast.train import TrainSettings, train

__all__ = ["TrainOutcome", "TrainRun", "load_train_sweep", "run_train_sweep", "run_training", "sensor_presets"]

RUNS_DIR = "runs"  # OUT/runs/NAME: one training run's folder


@dataclass(frozen=True)
class TrainRun:
    """One training run of a sweep (picklable, for worker processes and Ray)."""

    name: str
    config: TrainSettings
    out_dir: str

    @property
    def key(self) -> str:
        return self.name

    def settings(self) -> dict[str, Any]:
        """What a stored outcome must match to stand for this run on resume."""
        return self.config.to_dict()


@dataclass(frozen=True)
class TrainOutcome:
    """What one finished training run gave: its best epoch and score, and where its checkpoints are."""

    name: str
    best_path: str
    epochs: int  # epochs in its log (with any before a resume)
    best_epoch: int
    best_val_score: float
    last_train_loss: float
    stopped_early: bool  # by the time budget
    wall_s: float  # this process's training time (after a resume: the resumed part only)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainOutcome:
        return cls(**data)


def run_training(run: TrainRun) -> TrainOutcome:
    """Train one run (continuing from its ``last.pt`` when one is there) and sum it up."""
    start = time.perf_counter()
    result = train(run.config, run.out_dir, resume=True, progress=False)
    best = min(result.log, key=lambda record: record["val_score"])
    return TrainOutcome(
        name=run.name,
        best_path=str(result.best_path),
        epochs=len(result.log),
        best_epoch=int(best["epoch"]),
        best_val_score=float(best["val_score"]),
        last_train_loss=float(result.log[-1]["train_loss"]),
        stopped_early=result.stopped_early,
        wall_s=time.perf_counter() - start,
    )


def sensor_presets(spec: str | Sequence[str]) -> tuple[dict[str, Any], ...]:
    """The numbers of the simulator's sensor presets named by ``spec`` (``all``, ``none``, a comma list or a list),
    as :attr:`TrainSettings.sensors` takes them."""
    from uptor_sim.sim.sensor import SENSOR_PRESETS, SensorConfig

    if isinstance(spec, str):
        names = {"all": SENSOR_PRESETS, "none": ()}.get(spec, tuple(n.strip() for n in spec.split(",") if n.strip()))
    else:
        names = tuple(spec)
    return tuple({"preset": name, **SensorConfig.preset(name).model_dump()} for name in names)


def _settings(path: Path, fields: Mapping[str, Any]) -> TrainSettings:
    """TrainSettings from a sweep file's fields (lists for the tuple fields; ``sensors`` by preset names)."""
    known = {f.name for f in dataclasses.fields(TrainSettings)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown training setting(s) {unknown}; expected some of {sorted(known)}")
    values = dict(fields)
    if "sources" in values:
        values["sources"] = tuple(values["sources"])
    if "sensors" in values:
        values["sensors"] = sensor_presets(values["sensors"])
    try:
        return TrainSettings(**values)
    except TypeError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _run_name(choice: Mapping[str, Any]) -> str:
    """``{"seed": 1, "lr": 0.0005}`` -> ``seed1-lr0.0005`` (``base`` for a sweep without a grid)."""
    parts = [f"{k}{','.join(map(str, v)) if isinstance(v, list | tuple) else v}" for k, v in choice.items()]
    return "-".join(parts) or "base"


def load_train_sweep(path: str | Path, out_dir: str | Path) -> list[TrainRun]:
    """Every run of a sweep file, each training into ``OUT/runs/NAME``."""
    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: not a readable YAML sweep file ({exc})") from None
    if not isinstance(spec, dict) or not set(spec) <= {"base", "grid"}:
        raise ConfigError(f"{path}: expected a mapping with 'base' and 'grid', found {type(spec).__name__} {spec!r}")
    base, grid = spec.get("base") or {}, spec.get("grid") or {}
    if not isinstance(base, dict) or not isinstance(grid, dict):
        raise ConfigError(f"{path}: 'base' and 'grid' must be mappings")
    bad = [name for name, values in grid.items() if not isinstance(values, list) or not values]
    if bad:
        raise ConfigError(f"{path}: grid entries must be non-empty lists of values, found {bad[0]}: {grid[bad[0]]!r}")
    runs = []
    for values in itertools.product(*grid.values()):
        choice = dict(zip(grid, values, strict=True))
        name = _run_name(choice)
        runs.append(TrainRun(name, _settings(path, {**base, **choice}), str(Path(out_dir) / RUNS_DIR / name)))
    return runs


def run_train_sweep(
    runs: Sequence[TrainRun],
    out_dir: str | Path,
    *,
    backend: Backend | None = None,
    workers: int = 1,
    resume: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> list[TrainOutcome]:
    """Train every run into ``OUT/results.jsonl`` (one line per finished run) and return the outcomes in order.

    ``backend`` runs them (e.g. :class:`~uptor_sim.bench.ray_backend.RayBackend` with
    ``runner=run_training``); by default ``workers`` local processes do.
    """
    log = RecordLog(out_dir)
    done = existing_records(log, runs, resume=resume, parse=TrainOutcome.from_dict)
    backend = backend or LocalBackend(workers, runner=run_training)
    stream_tasks(runs, log, done, backend, progress=progress)
    return [done[run.key] for run in runs]

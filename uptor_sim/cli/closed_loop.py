"""``uptor-sim bench closed-loop`` (a suite's sweep, streamed to disk, resumable) and ``uptor-sim run`` (one episode).

The sweep and the report live in :mod:`uptor_sim.bench.sweep` and :mod:`uptor_sim.bench.report`; this module
parses, checks and prints.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uptor_sim.cli.args import file_with_suffix, fraction, non_negative_int, output_folder, positive_int
from uptor_sim.errors import ConfigError

DEFAULT_PREDICTORS = "none,constant_velocity,uptor,oracle,oracle_privileged"
DEFAULT_SENSORS = "kinect-metrabs"
DEFAULT_DROP_RATES = "0,0.2,0.5"
DEFAULT_SEEDS = 23  # docs/control.md, "How many seeds": the pilot's estimate for a 10-point collision difference


def _names(text: str) -> list[str]:
    """A comma-separated list of at least one name; repeated names are refused."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected one or more comma-separated names, found {text!r}")
    if len(set(names)) < len(names):
        raise argparse.ArgumentTypeError(f"expected distinct names, found {text!r}")
    return names


def _fractions(text: str) -> list[float]:
    """A comma-separated list of at least one distinct fraction from 0 to 1 (drop rates)."""
    values = [fraction(value) for value in _names(text)]
    if len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"expected distinct drop rates, found {text!r}")
    return values


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    parser = bench.add_parser(
        "closed-loop", help="the human-aware controller over a scenario suite: planners x predictors x sensors"
    )
    parser.add_argument("--suite", default="standard", help="suite name in scenarios/suites.yaml (default standard)")
    parser.add_argument("--suites-file", type=Path, default=None, help="another suites file")
    parser.add_argument(
        "--predictors",
        type=_names,
        default=_names(DEFAULT_PREDICTORS),
        help="comma-separated: none, constant_velocity, uptor, oracle, oracle_privileged, a checkpoint "
        f"path, or LABEL=PATH (default {DEFAULT_PREDICTORS})",
    )
    parser.add_argument(
        "--planners",
        type=_names,
        default=_names("sampling"),
        help="comma-separated planners: variants of control.planner.PLANNER_VARIANTS, straight (straight to the "
        "goal), or a learned LABEL=DIR/policy.zip of train-planner (default sampling)",
    )
    parser.add_argument(
        "--sensors",
        type=_names,
        default=_names(DEFAULT_SENSORS),
        help="comma-separated sensor presets replacing the scenarios' sensors, one report track each "
        f"(perfect, full-view, kinect-metrabs, degraded, ring-360; 'scenario' keeps each scenario's "
        f"own; default {DEFAULT_SENSORS})",
    )
    parser.add_argument(
        "--drop-rates",
        type=_fractions,
        default=_fractions(DEFAULT_DROP_RATES),
        help=f"comma-separated whole-frame drop rates (default {DEFAULT_DROP_RATES})",
    )
    parser.add_argument(
        "--seeds",
        type=positive_int,
        default=DEFAULT_SEEDS,
        help=f"seeds per combination, 0..N-1 (default {DEFAULT_SEEDS}, see docs/control.md)",
    )
    parser.add_argument(
        "--workers", type=positive_int, default=2, help="local worker processes, or Ray tasks at once (default 2)"
    )
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="run the episodes in local worker processes or as Ray tasks (docs/scaling.md; default local)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the Ray cluster to use (auto, HOST:PORT or ray://HOST:10001; default a local Ray)",
    )
    parser.add_argument(
        "--out",
        type=output_folder,
        default=Path("runs/closed_loop"),
        help="folder for results.jsonl, results.json, summary.json, report.md and plots",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue the sweep in --out: skip the episodes already in results.jsonl"
    )
    parser.add_argument(
        "--reference",
        default="constant_velocity",
        help="the predictor the others are compared with, episode by episode (default constant_velocity)",
    )
    parser.add_argument(
        "--rerun-episodes",
        type=non_negative_int,
        default=0,
        help="record the N episodes with the least clearance to OUT/episodes/*.rrd (default 0)",
    )
    parser.set_defaults(func=_bench)

    run = commands.add_parser("run", help="one closed-loop episode of a scenario with one predictor")
    run.add_argument("scenario", help="a scenario name in scenarios/ or a scenario file")
    run.add_argument(
        "--predictor",
        default="constant_velocity",
        help="none, constant_velocity, uptor, oracle, oracle_privileged or a checkpoint path",
    )
    run.add_argument("--planner", default="sampling", help="a planner variant (default sampling)")
    run.add_argument("--sensor", default=None, help="a sensor preset replacing the scenario's sensor")
    run.add_argument(
        "--suite",
        default=None,
        help="apply this suite's jitter and time limit: --seed N is then episode N of the suite",
    )
    run.add_argument("--suites-file", type=Path, default=None, help="another suites file")
    run.add_argument("--seed", type=non_negative_int, default=0)
    run.add_argument("--drop-rate", type=fraction, default=None, help="replace the sensor's whole-frame drop rate")
    run.add_argument("--out", type=output_folder, default=None, help="folder for episode.json")
    run.add_argument(
        "--rerun",
        type=file_with_suffix(".rrd"),
        default=None,
        help="also write a rerun recording (.rrd) of the episode",
    )
    run.add_argument(
        "--plot", type=file_with_suffix(".png"), default=None, help="also write a top-down plot (.png) of the episode"
    )
    run.set_defaults(func=_run)


# --- the sweep ---------------------------------------------------------------------------------------------


def _command(args: argparse.Namespace, *, resume: bool) -> str:
    """The ``uptor-sim bench closed-loop`` command that runs this sweep (with ``--resume``: continues it)."""
    parts = ["uptor-sim", "bench", "closed-loop", "--suite", args.suite]
    if args.suites_file is not None:
        parts += ["--suites-file", str(args.suites_file)]
    parts += [
        "--predictors",
        ",".join(args.predictors),
        "--planners",
        ",".join(args.planners),
        "--sensors",
        ",".join(args.sensors),
        "--drop-rates",
        ",".join(f"{r:g}" for r in args.drop_rates),
        "--seeds",
        str(args.seeds),
        "--workers",
        str(args.workers),
        "--out",
        str(args.out),
        "--reference",
        args.reference,
    ]
    if args.backend != "local":
        parts += ["--backend", args.backend, *(["--address", args.address] if args.address else [])]
    return shlex.join([*parts, *(["--resume"] if resume else [])])


def _bench(args: argparse.Namespace) -> int:
    from uptor_sim.bench.closed_loop import load_suite
    from uptor_sim.bench.report import write_outputs
    from uptor_sim.bench.sweep import SweepInterrupted, run_suite, suite_tasks
    from uptor_sim.resources import suites_file

    suite = load_suite(args.suite, args.suites_file or suites_file())
    tasks = suite_tasks(
        suite, args.predictors, args.drop_rates, range(args.seeds), planners=args.planners, sensors=args.sensors
    )
    grid = (
        f"{len(suite.scenarios)} scenarios x {len(args.planners)} planners x {len(args.predictors)} predictors x "
        f"{len(args.sensors)} sensors x {len(args.drop_rates)} drop rates x {args.seeds} seeds"
    )
    print(f"suite {suite.name}: {grid} = {len(tasks)} episodes on {args.workers} workers, into {args.out}")
    backend = _backend(args)
    start = time.perf_counter()
    try:
        results = run_suite(
            suite,
            args.predictors,
            args.drop_rates,
            args.seeds,
            args.workers,
            out_dir=args.out,
            planners=args.planners,
            sensors=args.sensors,
            resume=args.resume,
            backend=backend,
        )
    except SweepInterrupted as stop:
        print(f"uptor-sim: {stop}\nresume with: {_command(args, resume=True)}", file=sys.stderr)
        return 128 + signal.Signals[stop.signal_name].value
    wall_s = time.perf_counter() - start
    meta = {
        "suite": suite.name,
        "predictors": args.predictors,
        "planners": args.planners,
        "sensors": args.sensors,
        "drop_rates": args.drop_rates,
        "seeds": list(range(args.seeds)),
        "workers": args.workers,
        "backend": args.backend,
        "reference": args.reference,
        "wall_s": round(wall_s, 1),
        "command": _command(args, resume=False),
    }
    print(f"\n{len(results)} episodes in {wall_s:.0f} s\n")
    summary = write_outputs(results, args.out, meta, args.reference)
    print_summary(summary)
    print(f"\nwrote {args.out / 'results.jsonl'}, results.json, summary.json, report.md and its plots")
    for path in _record_closest(tasks, results, args.rerun_episodes, args.out / "episodes"):
        print(f"wrote {path}")
    return 0


def _backend(args: argparse.Namespace) -> Any:
    """The Ray backend (connected or started now, so that start-up is not counted as sweep time), or None: local."""
    if args.backend == "local":
        if args.address is not None:
            raise ConfigError("--address: only with --backend ray")
        return None
    from uptor_sim.bench.ray_backend import RayBackend

    backend = RayBackend(args.workers, address=args.address)
    print(f"ray: {backend.cluster_cpus:g} CPUs, {backend.workers} tasks at once")
    return backend


def print_summary(summary: dict[str, Any]) -> None:
    """The pooled rows and the paired differences of every track, as markdown tables."""
    from uptor_sim.bench.report import POOLED, SAFETY, format_gap, format_paired, format_table

    for track in summary["tracks"]:
        pooled = [row for row in track["rows"] if row["drop_rate"] == POOLED] or track["rows"]
        print(f"\nsensor {track['sensor']}, planner {track['planner']} (drop rates pooled):")
        print(format_table(pooled, ("predictor", "drop_rate"), SAFETY[:2] + SAFETY[4:5]))
        if track["paired"]:
            print(format_paired(track["paired"]))
        if track["gap_closed"]:
            print(format_gap(track["gap_closed"]))


def _record_closest(tasks: Sequence[Any], results: Sequence[Any], count: int, out_dir: Path) -> list[Path]:
    """Run again and record the ``count`` episodes whose minimum clearance was smallest (the closest calls)."""
    from uptor_sim.bench.sweep import episode_arguments
    from uptor_sim.viz.rerun import record_episode

    pairs = sorted(zip(tasks, results, strict=True), key=lambda pair: pair[1].min_clearance_m)[:count]
    written = []
    for task, _ in pairs:
        path = out_dir / f"{task.key.replace('/', '_')}.rrd"
        path.parent.mkdir(parents=True, exist_ok=True)
        record_episode(path, **episode_arguments(task))
        written.append(path)
    return written


# --- one episode -------------------------------------------------------------------------------------------


def _run(args: argparse.Namespace) -> int:
    from uptor_sim.bench.sweep import EpisodeTask, episode_arguments, run_task, suite_task
    from uptor_sim.resources import suites_file

    if args.suite is not None:
        task = suite_task(
            args.suite,
            args.suites_file or suites_file(),
            args.scenario,
            args.predictor,
            planner=args.planner,
            sensor=args.sensor,
            drop_rate=args.drop_rate,
            seed=args.seed,
        )
    else:
        task = EpisodeTask(
            str(args.scenario), args.predictor, args.planner, args.sensor or "scenario", args.drop_rate, args.seed
        )
    if args.rerun is None and args.plot is None:
        result = run_task(task)
    else:  # the same episode, once, with a recorder attached
        from uptor_sim.viz.plots import plot_trace
        from uptor_sim.viz.rerun import record_episode

        result, trace = record_episode(args.rerun, **episode_arguments(task))
    record = result.to_dict()
    width = max(len(k) for k in record)
    for key, value in record.items():
        print(f"{key:<{width}}  {value:.3f}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    if args.rerun is not None:
        print(f"wrote {args.rerun}")
    if args.plot is not None:
        print(f"wrote {plot_trace(args.plot, trace, title=f'{trace.scenario.name}, {task.key}')}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "episode.json").write_text(json.dumps(record, indent=1, allow_nan=False))
        print(f"wrote {args.out / 'episode.json'}")
    return 0

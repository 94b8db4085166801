"""``uptor-sim bench closed-loop`` (predictors x drop rates x seeds of a suite) and ``uptor-sim run`` (one episode)."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

DEFAULT_PREDICTORS = "none,constant_velocity,uptor,oracle"


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    parser = bench.add_parser("closed-loop", help="the human-aware controller over a scenario suite, per predictor")
    parser.add_argument("--suite", default="standard", help="suite name in scenarios/suites.yaml (default standard)")
    parser.add_argument("--suites-file", type=Path, default=None, help="another suites file")
    parser.add_argument(
        "--predictors",
        default=DEFAULT_PREDICTORS,
        help="comma-separated: none, constant_velocity, uptor, oracle, a checkpoint path, or LABEL=PATH "
        f"(default {DEFAULT_PREDICTORS})",
    )
    parser.add_argument("--drop-rates", default="0,0.2,0.5", help="comma-separated whole-frame drop rates")
    parser.add_argument("--seeds", type=int, default=10, help="number of seeds per combination (0..n-1)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    parser.add_argument("--out", type=Path, default=Path("runs/closed_loop"), help="folder for results and report")
    parser.add_argument(
        "--rerun-episodes",
        type=int,
        default=0,
        help="record the N episodes with the least clearance to OUT/episodes/*.rrd (default 0)",
    )
    parser.set_defaults(func=_bench)

    run = commands.add_parser("run", help="one closed-loop episode of a scenario with one predictor")
    run.add_argument("scenario", help="a scenario name in scenarios/ or a scenario file")
    run.add_argument(
        "--predictor", default="constant_velocity", help="none, constant_velocity, uptor, oracle or a path"
    )
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--drop-rate", type=float, default=None, help="replace the sensor's whole-frame drop rate")
    run.add_argument("--out", type=Path, default=None, help="folder for episode.json")
    run.add_argument("--rerun", type=Path, default=None, help="also write a rerun recording (.rrd) of the episode")
    run.add_argument("--plot", type=Path, default=None, help="also write a top-down plot (.png) of the episode")
    run.set_defaults(func=_run)


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"uptor-sim: {what}: expected comma-separated numbers, found {text!r}") from None


def _bench(args: argparse.Namespace) -> int:
    from uptor_sim.bench.closed_loop import SUITES_FILE, load_suite
    from uptor_sim.bench.sweep import run_suite

    suite = load_suite(args.suite, args.suites_file or SUITES_FILE)
    predictors = [p.strip() for p in args.predictors.split(",") if p.strip()]
    drop_rates = _floats(args.drop_rates, "--drop-rates")
    episodes = len(suite.scenarios) * len(predictors) * len(drop_rates) * args.seeds
    grid = f"{len(suite.scenarios)} scenarios x {len(predictors)} predictors x {len(drop_rates)} drop rates"
    print(f"suite {suite.name}: {grid} x {args.seeds} seeds = {episodes} episodes on {args.workers} workers")
    start = time.perf_counter()
    results = run_suite(suite, predictors, drop_rates, args.seeds, args.workers)
    wall_s = time.perf_counter() - start
    meta = {
        "suite": suite.name,
        "predictors": predictors,
        "drop_rates": drop_rates,
        "seeds": list(range(args.seeds)),
        "workers": args.workers,
        "wall_s": round(wall_s, 1),
        "command": "uptor-sim " + shlex.join(sys.argv[1:]) if sys.argv[0].endswith("uptor-sim") else "",
    }
    print(f"\n{len(results)} episodes in {wall_s:.0f} s\n")
    report = report_results(results, args.out, meta)
    print(f"\nwrote {args.out / 'results.json'}, {args.out / 'summary.json'}, {report} and its plots")
    for path in _record_closest(results, suite, predictors, args.rerun_episodes, args.out / "episodes"):
        print(f"wrote {path}")
    return 0


def _record_closest(results: list, suite: Any, predictors: list[str], count: int, out_dir: Path) -> list[Path]:
    """Replay and record the ``count`` episodes whose minimum clearance was smallest (the closest calls)."""
    from uptor_sim.bench.sweep import predictor_label

    specs = {predictor_label(p)[0]: p for p in predictors}
    entries = {Path(e.scenario).stem: e for e in suite.scenarios}
    written = []
    for result in sorted(results, key=lambda r: r.min_clearance_m)[: max(count, 0)]:
        entry = entries[Path(result.scenario).stem]
        path = (
            out_dir / f"{Path(result.scenario).stem}_{result.predictor}_drop{result.drop_rate:g}_seed{result.seed}.rrd"
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        replay_episode(entry.scenario, specs[result.predictor], result.seed, result.drop_rate, path,
                       jitter=suite.jitter, time_limit_s=entry.time_limit_s)  # fmt: skip
        written.append(path)
    return written


def report_results(results: list, out_dir: Path, meta: dict[str, Any]) -> Path:
    """Print the table and the targets; write results.json, summary.json, report.md and its plots to ``out_dir``."""
    from uptor_sim.bench.report import (
        evaluate_targets,
        format_table,
        format_targets,
        save_results,
        summarise,
        write_report,
    )

    rows = summarise(results)
    print(format_table(rows))
    print("\n" + format_targets(evaluate_targets(rows)))
    save_results(results, out_dir / "results.json", meta)
    (out_dir / "summary.json").write_text(json.dumps({"meta": meta, "rows": _finite(rows)}, indent=1))
    return write_report(results, out_dir, meta)


def _finite(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows with NaN and inf replaced by None (strict JSON)."""
    return [{k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()} for row in rows]


def _run(args: argparse.Namespace) -> int:
    from uptor_sim.bench.closed_loop import run_episode

    result = run_episode(args.scenario, args.predictor, args.seed, args.drop_rate)
    record = result.to_dict()
    width = max(len(k) for k in record)
    for key, value in record.items():
        print(f"{key:<{width}}  {value:.3f}" if isinstance(value, float) else f"{key:<{width}}  {value}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "episode.json").write_text(json.dumps(record, indent=1))
        print(f"wrote {args.out / 'episode.json'}")
    if args.rerun is not None or args.plot is not None:
        trace, scenario = replay_episode(args.scenario, args.predictor, args.seed, args.drop_rate, args.rerun)
        if args.rerun is not None:
            print(f"wrote {args.rerun}")
        if args.plot is not None:
            print(f"wrote {plot_trace(args.plot, trace, scenario, args.predictor, args.seed)}")
    return 0


def replay_episode(
    scenario_ref: str,
    predictor: str,
    seed: int,
    drop_rate: float | None,
    rrd_path: Path | None,
    *,
    jitter: Any = None,
    time_limit_s: float | None = None,
) -> tuple[Any, Any]:
    """Run the seeded episode through ``record_episode`` (the benchmark's own loop), recording it to ``rrd_path``.

    Returns the episode's trace and its scenario.
    """
    from uptor_sim.viz.rerun import record_episode

    _, trace = record_episode(rrd_path, scenario_ref, predictor, seed, drop_rate, jitter=jitter,
                              time_limit_s=time_limit_s)  # fmt: skip
    return trace, trace.scenario


def plot_trace(path: Path, trace: Any, scenario: Any, predictor: str, seed: int) -> Path:
    """The episode from above, with the closest approach marked."""
    from uptor_sim.viz.plots import plot_episode_topdown

    return plot_episode_topdown(path, trace.robot_pose[:, :2], list(trace.people_root_xy), scenario.arena,
                                trace.closest_approach(), goal_xy=(scenario.robot.goal.x, scenario.robot.goal.y),
                                title=f"{scenario.name}, {predictor} predictor, seed {seed}")  # fmt: skip

"""``uptor-sim demo``: the README's main command, the testbed end to end on real data in a few minutes.

It loads real clips, scores the shipped UPTor checkpoint against the baselines on test windows,
runs a short closed-loop benchmark (every predictor, clean and gappy sensing), and records one
episode for rerun and as a top-down plot. Everything lands in ``--out`` with a markdown report.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from uptor_sim.errors import DataNotFoundError

PREDICTORS = ("none", "constant_velocity", "uptor", "oracle")
SENSORS = ("full-view", "kinect-metrabs")  # perception apart from prediction: a 360-degree view, then the real one
DROP_RATES = (0.0, 0.5)
RECORDED = ("turn_veer", "uptor", 0)  # scenario, predictor, seed of the recorded episode


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("demo", help="the testbed end to end on real data, in a few minutes")
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="folder for the demo's outputs")
    parser.add_argument("--seeds", type=int, default=2, help="seeds per closed-loop combination (default 2)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    parser.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from uptor_sim.motion.sources import FETCH_HINT, data_root

    try:
        root = data_root()
    except DataNotFoundError as exc:
        print(f"uptor-sim demo needs motion data: {exc}\nSet UPTOR_SIM_DATA to the data folder, or run `{FETCH_HINT}`.")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    summary: dict[str, Any] = {"data_root": str(root)}
    summary["data"] = _data_stage()
    summary["forecast"] = _forecast_stage(args.out / "forecast")
    summary["closed_loop"] = _closed_loop_stage(args.out / "closed_loop", args.seeds, args.workers)
    summary["recording"] = _recording_stage(args.out)
    summary["wall_s"] = round(time.perf_counter() - start, 1)
    (args.out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"\n== done in {summary['wall_s']:.0f} s; outputs in {args.out}/")
    print(f"   report     {summary['closed_loop']['report']}")
    print(f"   plots      {', '.join(summary['closed_loop']['plots'] + [summary['recording']['plot']])}")
    print(f"   recording  {summary['recording']['rrd']}  (open with `rerun {summary['recording']['rrd']}`)")
    print(f"   summary    {args.out / 'demo.json'}")
    return 0


def _data_stage() -> dict[str, Any]:
    """What the data layer sees: catalog counts per source, activity and split, and three real clips."""
    from uptor_sim.motion.io import load_clip
    from uptor_sim.motion.sources import catalog
    from uptor_sim.motion.summary import clip_summary

    entries = catalog("all", locomotion_only=True)
    counts: dict[str, int] = {}
    for entry in entries:
        key = f"{entry.source}/{entry.activity}/{entry.split}"
        counts[key] = counts.get(key, 0) + 1
    print(f"== 1/4 data: {len(entries)} locomotion clips (CMU and Bandai), split by trial into train and test")
    picks = [next(e for e in entries if e.source == "cmu" and e.activity == a) for a in ("walk", "run")]
    picks.append(next(e for e in entries if e.source == "bandai" and e.activity == "turn"))
    rows = []
    for entry in picks:
        info = clip_summary(load_clip(entry.path))
        rows.append(info)
        print(f"   {entry.clip_id:<40} {info['frames']:>5} frames at {info['rate_hz']:.0f} Hz, "
              f"{info['mean_speed_mps']:.2f} m/s mean, pelvis {info['pelvis_height_m']:.2f} m")  # fmt: skip
    return {"counts": counts, "clips": rows}


def _forecast_stage(out_dir: Path) -> dict[str, Any]:
    """The shipped checkpoint against the baselines on every 4th nav-2s test window, 30 % of frames dropped."""
    from uptor_sim.forecast.evaluate import run_evaluation

    print("\n== 2/4 forecasting: shipped UPTor checkpoint on nav-2s test windows (stride 4), 30 % frames dropped")
    run_evaluation(checkpoint="default", protocol="nav-2s", drop_rate=0.3, stride=4, robustness=False,
                   predictors="uptor,constant_velocity,zero_velocity", out_dir=out_dir)  # fmt: skip
    metrics = json.loads((out_dir / "metrics.json").read_text())
    condition = next(iter(k for k in metrics["results"] if k != "clean"), "clean")
    table = {}
    print(f"   {metrics['windows']} windows; errors at 2 s, {condition} input (m)")
    print(f"   {'predictor':<18} {'ade_tr':>7} {'mpjpe_pose':>11} {'mpjpe_global':>13}")
    for name, result in metrics["results"][condition].items():
        row = result["by_activity"]["overall"]["2.0s"]
        table[name] = row
        print(f"   {name:<18} {row['ade_tr']:>7.3f} {row['mpjpe_pose']:>11.3f} {row['mpjpe_global']:>13.3f}")
    return {"windows": metrics["windows"], "condition": condition, "at_2s": table, "metrics": str(out_dir)}


def _closed_loop_stage(out_dir: Path, seeds: int, workers: int) -> dict[str, Any]:
    """The short ``demo`` suite for every predictor and two sensor tracks, clean and with half the frames dropped."""
    from uptor_sim.bench.closed_loop import load_suite
    from uptor_sim.bench.report import write_outputs
    from uptor_sim.bench.sweep import run_suite
    from uptor_sim.cli.closed_loop import print_summary

    suite = load_suite("demo")
    count = len(suite.scenarios) * len(PREDICTORS) * len(SENSORS) * len(DROP_RATES) * seeds
    print(f"\n== 3/4 closed loop: suite 'demo' ({', '.join(Path(s.scenario).stem for s in suite.scenarios)}), "
          f"sensors {', '.join(SENSORS)}, {count} episodes")  # fmt: skip
    print("   (scenarios chosen because prediction matters in them: a showcase, not the benchmark;")
    print("    the full one is `uptor-sim bench closed-loop --suite standard`)")
    results = run_suite(suite, PREDICTORS, DROP_RATES, seeds, workers, out_dir=out_dir, sensors=SENSORS, replace=True)
    meta = {"suite": suite.name, "predictors": list(PREDICTORS), "sensors": list(SENSORS),
            "drop_rates": list(DROP_RATES), "seeds": list(range(seeds)), "workers": workers,
            "command": "uptor-sim demo"}  # fmt: skip
    print_summary(write_outputs(results, out_dir, meta))
    plots = sorted(str(p) for p in out_dir.glob("*.png"))
    report = out_dir / "report.md"
    return {"episodes": len(results), "report": str(report), "plots": plots, "results": str(out_dir / "results.json")}


def _recording_stage(out_dir: Path) -> dict[str, Any]:
    """One UPTor episode recorded for rerun, and its top-down plot with the closest approach marked."""
    from uptor_sim.viz.plots import plot_trace
    from uptor_sim.viz.rerun import record_episode

    name, predictor, seed = RECORDED
    print(f"\n== 4/4 recording: scenario {name!r} with the {predictor} predictor, seed {seed}")
    rrd = out_dir / f"{name}_{predictor}.rrd"
    _, trace = record_episode(rrd, name, predictor, seed)
    title = f"{trace.scenario.name}, {predictor} predictor, seed {seed}"
    plot = plot_trace(out_dir / f"{name}_{predictor}_topdown.png", trace, title=title)
    closest = trace.closest_approach()
    print(f"   {len(trace.times_s)} steps, closest approach {closest.clearance_m:.2f} m at {closest.time_s:.1f} s")
    return {"rrd": str(rrd), "plot": str(plot), "closest_clearance_m": float(closest.clearance_m)}

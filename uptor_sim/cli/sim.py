"""``uptor-sim render`` (a PNG of a scenario at a sim time) and ``uptor-sim bench env`` (env steps per second)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from uptor_sim.cli.args import file_with_suffix, non_negative_float, non_negative_int, output_folder, positive_int


def register(commands: Any, bench: Any) -> None:
    render = commands.add_parser("render", help="save a PNG of a scenario at a sim time")
    render.add_argument("scenario", type=Path, help="scenario YAML file")
    render.add_argument("--out", type=file_with_suffix(".png"), required=True, help="PNG file to write")
    render.add_argument("--camera", choices=("track", "top"), default="track")
    render.add_argument(
        "--time-s", type=non_negative_float, default=0.0, help="sim time of the frame (the robot drives to it)"
    )
    render.add_argument("--width", type=positive_int, default=960, help="image width in pixels")
    render.add_argument("--height", type=positive_int, default=720, help="image height in pixels")
    render.add_argument(
        "--seed", type=non_negative_int, default=None, help="episode seed (default: the scenario's seed)"
    )
    render.add_argument("--detections", action="store_true", help="mark the sensor's latest keypoints in yellow")
    render.set_defaults(func=_render)

    env = bench.add_parser("env", help="HumanNav-v0 steps per second with 1, 5 and 10 people; mj_step share")
    env.add_argument("--out", type=output_folder, default=Path("runs/bench"), help="folder for bench_env.json")
    env.add_argument("--steps", type=positive_int, default=2000, help="timed env steps per people count")
    env.add_argument("--seed", type=non_negative_int, default=0)
    env.add_argument(
        "--warmup",
        type=non_negative_int,
        default=200,
        help="resets of the process and of every worker before the random-scenario timing",
    )
    env.set_defaults(func=_bench_env)


# --- render ------------------------------------------------------------------------------------------


def _render(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import matplotlib.image

    import uptor_sim.envs.nav  # noqa: F401  (first: picks the offscreen GL backend before mujoco loads)
    from uptor_sim.bench.env import toward_goal
    from uptor_sim.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    env = gym.make(
        "uptor_sim/HumanNav-v0",
        scenario=scenario,
        render_mode="rgb_array",
        render_width=args.width,
        render_height=args.height,
        camera=args.camera,
    )
    obs, info = env.reset(seed=scenario.seed if args.seed is None else args.seed)
    steps = round(args.time_s * scenario.control_rate_hz)
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(toward_goal(obs))
        if terminated or truncated:
            break
    frame = env.unwrapped.render_frame(args.camera, detections=args.detections)
    env.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(args.out, frame)
    seen = int((obs["track_ids"] >= 0).sum())
    print(
        f"{args.out}: {frame.shape[1]}x{frame.shape[0]} {args.camera} view of {scenario.name!r} at "
        f"t={info['time_s']:.2f} s; {seen} tracked, min clearance {info['min_clearance_m']:.2f} m"
        + (", episode ended early" if info["time_s"] + 1e-9 < steps / scenario.control_rate_hz else "")
    )
    return 0


# --- bench -----------------------------------------------------------------------------------------------


def _bench_env(args: argparse.Namespace) -> int:
    from uptor_sim.bench.env import run_bench

    report = run_bench(args.steps, args.seed, args.warmup)
    results = report["results"]
    print(f"{'people':>6} {'steps/s':>9} {'cpu steps/s':>12} {'us/step':>9} {'mj_step':>8} {'python':>7} {'resets':>6}")
    for row in results:
        print(
            f"{row['people']:>6} {row['steps_per_s']:>9.0f} {row['cpu_steps_per_s']:>12.0f} {row['us_per_step']:>9.0f} "
            f"{row['mj_step_share']:>8.0%} {row['python_share']:>7.0%} {row['resets']:>6}"
        )
    _print_random(report["random"])
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_env.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


def _interval(summary: dict[str, Any], key: str = "mean", digits: int = 0) -> str:
    """``value [low, high]`` of a bench summary (``-`` where undefined)."""
    low, high = summary["ci95"]
    value = summary[key]
    text = "-" if value is None else f"{value:.{digits}f}"
    return text if low is None else f"{text} [{low:.{digits}f}, {high:.{digits}f}]"


def _print_random(random: dict[str, Any]) -> None:
    """The default random scenario's table: reset, one process, and the vectorised envs."""
    print(f"\ndefault random scenario (1-min load average {random['load_average_1min']:.1f} at the start)")
    rows = (
        (f"reset, median of {random['reset_ms']['n']} (ms)", _interval(random["reset_ms"], "median", 1)),
        ("reset CPU time, median (ms)", _interval(random["reset_cpu_ms"], "median", 1)),
        ("first (cold) reset (ms)", f"{random['cold_reset_ms']:.1f}"),
        ("steps/s with resets, one process", _interval(random["steps_per_s_with_resets"])),
        ("CPU steps/s with resets", _interval(random["cpu_steps_per_s_with_resets"])),
    )
    for label, value in rows:
        print(f"  {label:<34} {value}")
    for backend, rates in random["vector_steps_per_s"].items():
        counts = ", ".join(f"{count} worker(s) {rate:.0f}" for count, rate in rates.items())
        scaling = random["vector_scaling"][backend]
        print(f"  {backend} steps/s: {counts} (x{scaling:.2f} of one process)")

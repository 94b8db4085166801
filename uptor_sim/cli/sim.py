"""``uptor-sim render`` (a PNG of a scenario at a sim time) and ``uptor-sim bench env`` (env steps per second)."""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.cli.args import file_with_suffix, non_negative_float, output_folder, positive_int

BENCH_PEOPLE = (1, 5, 10)
BENCH_CLIPS = ("cmu:07_01", "cmu:07_02", "cmu:08_01", "cmu:08_02", "cmu:09_01", "cmu:07_03", "cmu:08_03")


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
    render.add_argument("--seed", type=int, default=None, help="episode seed (default: the scenario's seed)")
    render.add_argument("--detections", action="store_true", help="mark the sensor's latest keypoints in yellow")
    render.set_defaults(func=_render)

    env = bench.add_parser("env", help="HumanNav-v0 steps per second with 1, 5 and 10 people; mj_step share")
    env.add_argument("--out", type=output_folder, default=Path("runs/bench"), help="folder for bench_env.json")
    env.add_argument("--steps", type=positive_int, default=2000, help="timed env steps per people count")
    env.add_argument("--seed", type=int, default=0)
    env.set_defaults(func=_bench_env)


# --- render ------------------------------------------------------------------------------------------


def _toward_goal(obs: dict[str, np.ndarray]) -> np.ndarray:
    """A normalised command that turns toward the goal and drives at 60 % speed (no avoidance)."""
    forward_m, left_m = (float(v) for v in obs["goal"])
    heading_error = math.atan2(left_m, forward_m)
    return np.array([0.6 * max(0.0, math.cos(heading_error)), np.clip(1.5 * heading_error, -1.0, 1.0)], np.float32)


def _render(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import matplotlib.image

    import uptor_sim.envs.nav  # noqa: F401  (first: picks the offscreen GL backend before mujoco loads)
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
        obs, _, terminated, truncated, info = env.step(_toward_goal(obs))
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


def bench_scenario(num_people: int) -> dict[str, Any]:
    """A 20 x 20 m walled arena, the robot crossing it along +x, ``num_people`` looping CMU walkers around its path."""
    angles = np.linspace(0.0, 2.0 * math.pi, num_people, endpoint=False)
    people = [
        {
            "clip": BENCH_CLIPS[i % len(BENCH_CLIPS)],
            "placement": {"x": -4.0 + 1.5 * i, "y": 3.0 * math.sin(a), "heading_rad": a + math.pi / 2},
            "on_end": "loop",
        }
        for i, a in enumerate(angles)
    ]
    return {
        "name": f"bench-{num_people}",
        "arena": {"size_m": [20.0, 20.0], "walls": True},
        "robot": {"start": {"x": -8.0, "y": 0.0}, "goal": {"x": 8.0, "y": 0.0}},
        "people": people,
        "sensor": "kinect-metrabs",
        "control_rate_hz": 10.0,
        "physics_timestep_s": 0.01,
        "time_limit_s": 40.0,
    }


def _bench_one(num_people: int, steps: int, seed: int) -> dict[str, Any]:
    """Time ``steps`` env steps (resets excluded) with seeded noisy go-to-goal actions."""
    import gymnasium as gym

    import uptor_sim  # noqa: F401

    env = gym.make("uptor_sim/HumanNav-v0", scenario=bench_scenario(num_people)).unwrapped
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    resets, step_s, step_cpu_s, reset_s = 0, 0.0, 0.0, 0.0
    physics_before = env.physics_time_s
    for _ in range(steps):
        action = np.clip(_toward_goal(obs) + rng.normal(0.0, 0.3, 2), -1.0, 1.0).astype(np.float32)
        start, start_cpu = time.perf_counter(), time.process_time()
        obs, _, terminated, truncated, _ = env.step(action)
        step_s += time.perf_counter() - start
        step_cpu_s += time.process_time() - start_cpu
        if terminated or truncated:
            start = time.perf_counter()
            obs, _ = env.reset()
            reset_s += time.perf_counter() - start
            resets += 1
    physics_s = env.physics_time_s - physics_before
    env.close()
    return {
        "people": num_people,
        "steps": steps,
        "steps_per_s": steps / step_s,
        "cpu_steps_per_s": steps / step_cpu_s,
        "us_per_step": 1e6 * step_s / steps,
        "mj_step_share": physics_s / step_s,
        "python_share": 1.0 - physics_s / step_s,
        "resets": resets,
        "ms_per_reset": 1e3 * reset_s / max(resets, 1),
    }


def _bench_env(args: argparse.Namespace) -> int:
    _bench_one(1, 50, args.seed)  # warm up: imports, clip loading, first compile
    results = [_bench_one(count, args.steps, args.seed) for count in BENCH_PEOPLE]
    report = {
        "benchmark": "env",
        "env": "uptor_sim/HumanNav-v0",
        "sensor": "kinect-metrabs",
        "control_rate_hz": 10.0,
        "physics_timestep_s": 0.01,
        "rendering": False,
        "predictor": None,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
        "results": results,
    }
    print(f"{'people':>6} {'steps/s':>9} {'cpu steps/s':>12} {'us/step':>9} {'mj_step':>8} {'python':>7} {'resets':>6}")
    for row in results:
        print(
            f"{row['people']:>6} {row['steps_per_s']:>9.0f} {row['cpu_steps_per_s']:>12.0f} {row['us_per_step']:>9.0f} "
            f"{row['mj_step_share']:>8.0%} {row['python_share']:>7.0%} {row['resets']:>6}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_env.json"
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    return 0

"""The environment benchmark: ``HumanNav-v0`` steps per second with 1, 5 and 10 people, and the mj_step share.

A 20 x 20 m walled arena, the robot crossing it, looping CMU walkers around its path, the
``kinect-metrabs`` sensor, no rendering and no predictor; actions are seeded noisy go-to-goal
commands. ``uptor-sim bench env`` prints and writes the report (``docs/environment.md``).
"""

from __future__ import annotations

import math
import platform
import time
from typing import Any

import numpy as np

__all__ = ["BENCH_CLIPS", "BENCH_PEOPLE", "bench_one", "bench_random", "bench_scenario", "run_bench", "toward_goal"]

BENCH_PEOPLE = (1, 5, 10)
BENCH_CLIPS = ("cmu:07_01", "cmu:07_02", "cmu:08_01", "cmu:08_02", "cmu:09_01", "cmu:07_03", "cmu:08_03")


def toward_goal(obs: dict[str, np.ndarray]) -> np.ndarray:
    """A normalised command that turns toward the goal and drives at 60 % speed (no avoidance)."""
    forward_m, left_m = (float(v) for v in obs["goal"])
    heading_error = math.atan2(left_m, forward_m)
    return np.array([0.6 * max(0.0, math.cos(heading_error)), np.clip(1.5 * heading_error, -1.0, 1.0)], np.float32)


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


def bench_one(num_people: int, steps: int, seed: int) -> dict[str, Any]:
    """Time ``steps`` env steps (resets excluded) with seeded noisy go-to-goal actions."""
    import gymnasium as gym

    import uptor_sim  # noqa: F401

    env = gym.make("uptor_sim/HumanNav-v0", scenario=bench_scenario(num_people)).unwrapped
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    resets, step_s, step_cpu_s, reset_s = 0, 0.0, 0.0, 0.0
    physics_before = env.physics_time_s
    for _ in range(steps):
        action = np.clip(toward_goal(obs) + rng.normal(0.0, 0.3, 2), -1.0, 1.0).astype(np.float32)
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


def _noisy_toward_goal(obs: dict[str, np.ndarray], rng: np.random.Generator) -> np.ndarray:
    return np.clip(toward_goal(obs) + rng.normal(0.0, 0.3, 2), -1.0, 1.0).astype(np.float32)


def bench_random(steps: int, seed: int, workers: int = 2) -> dict[str, Any]:
    """The default random scenario (a new one at every reset, as training sees it): the median reset, steps/s
    with those resets in one process, and steps/s of ``workers`` worker processes (Gymnasium's async vector env).

    Wall and process CPU time are both reported (CPU time is what the code costs on a shared machine), with
    the 1-minute load average at the start.
    """
    import os

    import gymnasium as gym

    import uptor_sim  # noqa: F401

    load = os.getloadavg()[0]
    rng = np.random.default_rng(seed)
    env = gym.make("uptor_sim/HumanNav-v0").unwrapped
    obs, _ = env.reset(seed=seed)
    reset_s, reset_cpu_s = [], []
    start, start_cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(_noisy_toward_goal(obs, rng))
        if terminated or truncated:
            begin, begin_cpu = time.perf_counter(), time.process_time()
            obs, _ = env.reset()
            reset_s.append(time.perf_counter() - begin)
            reset_cpu_s.append(time.process_time() - begin_cpu)
    wall_s, cpu_s = time.perf_counter() - start, time.process_time() - start_cpu
    env.close()
    vector = gym.make_vec("uptor_sim/HumanNav-v0", num_envs=workers, vectorization_mode="async")
    obs, _ = vector.reset(seed=seed)
    rounds = max(1, steps // workers)
    start = time.perf_counter()
    for _ in range(rounds):
        actions = np.stack([_noisy_toward_goal({"goal": goal}, rng) for goal in obs["goal"]])
        obs, *_ = vector.step(actions)
    vector_steps_per_s = rounds * workers / (time.perf_counter() - start)
    vector.close()
    single = steps / wall_s
    return {
        "steps": steps,
        "resets": len(reset_s),
        "reset_ms_median": 1e3 * float(np.median(reset_s)) if reset_s else math.nan,
        "reset_cpu_ms_median": 1e3 * float(np.median(reset_cpu_s)) if reset_cpu_s else math.nan,
        "steps_per_s_with_resets": single,
        "cpu_steps_per_s_with_resets": steps / cpu_s,
        "workers": workers,
        "vector_steps_per_s": vector_steps_per_s,
        "vector_scaling": vector_steps_per_s / single,
        "load_average_1min": load,
    }


def run_bench(steps: int, seed: int) -> dict[str, Any]:
    """The env benchmark as one JSON-ready report: a warm-up, then ``steps`` timed steps per people count."""
    bench_one(1, 50, seed)  # warm up: imports, clip loading, first compile
    results = [bench_one(count, steps, seed) for count in BENCH_PEOPLE]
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
        "random": bench_random(steps, seed),
    }
    return report

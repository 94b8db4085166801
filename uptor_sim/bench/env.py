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

__all__ = [
    "BENCH_CLIPS",
    "BENCH_PEOPLE",
    "bench_one",
    "bench_random",
    "bench_scenario",
    "mean_interval",
    "median_interval",
    "run_bench",
    "toward_goal",
    "vector_backends",
]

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


T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)  # t(0.975, df), df = 1..10


def mean_interval(values: list[float]) -> dict[str, Any]:
    """``{"mean", "ci95", "n"}`` of repeated measurements: Student's t interval (df above 10 take df = 10's
    quantile, slightly wide), None where undefined."""
    array = np.asarray(values, dtype=np.float64)
    mean = float(array.mean()) if array.size else math.nan
    if array.size < 2:
        return {"mean": mean if math.isfinite(mean) else None, "ci95": [None, None], "n": int(array.size)}
    half = T95[min(array.size - 1, len(T95)) - 1] * float(array.std(ddof=1)) / math.sqrt(array.size)
    return {"mean": mean, "ci95": [mean - half, mean + half], "n": int(array.size)}


def median_interval(values: list[float], seed: int = 0, n_boot: int = 2000) -> dict[str, Any]:
    """``{"median", "ci95", "n"}`` with a bootstrap percentile interval of the median."""
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        return {"median": None, "ci95": [None, None], "n": 0}
    draws = np.random.default_rng(seed).integers(0, array.size, size=(n_boot, array.size))
    low, high = np.quantile(np.median(array[draws], axis=1), [0.025, 0.975])
    return {"median": float(np.median(array)), "ci95": [float(low), float(high)], "n": int(array.size)}


def _vector_steps_per_s(backend: str, workers: int, rounds: int, warmup_resets: int, seed: int) -> float:
    """Env steps/s of ``workers`` worker processes of the default random scenario, timed over ``rounds`` rounds
    after ``warmup_resets`` resets of every worker (and as many rounds again)."""
    import gymnasium as gym

    rng = np.random.default_rng(seed)
    if backend == "sb3-subproc":
        from stable_baselines3.common.vec_env import SubprocVecEnv

        vector = SubprocVecEnv([_random_env] * workers)
        vector.seed(seed)

        def reset() -> np.ndarray:
            return vector.reset()["goal"]
    else:
        vector = gym.make_vec("uptor_sim/HumanNav-v0", num_envs=workers, vectorization_mode="async")
        vector.reset(seed=seed)

        def reset() -> np.ndarray:
            return vector.reset()[0]["goal"]

    try:
        for _ in range(warmup_resets + 1):
            goals = reset()
        for round_index in range(warmup_resets + rounds):
            if round_index == warmup_resets:
                start = time.perf_counter()
            goals = vector.step(np.stack([_noisy_toward_goal({"goal": goal}, rng) for goal in goals]))[0]["goal"]
        return rounds * workers / (time.perf_counter() - start)
    finally:
        vector.close()


def _random_env() -> Any:
    """``HumanNav-v0`` of the default random scenario, made in a worker (which may not have imported uptor_sim)."""
    import gymnasium as gym

    import uptor_sim  # noqa: F401  (registers the env)

    return gym.make("uptor_sim/HumanNav-v0")


def vector_backends() -> tuple[str, ...]:
    """The vectorised envs to time: Gymnasium's async vector env, and Stable-Baselines3's where it is installed."""
    import importlib.util

    return ("gymnasium-async", "sb3-subproc") if importlib.util.find_spec("stable_baselines3") else ("gymnasium-async",)


def bench_random(
    steps: int, seed: int, workers: int = 2, warmup_resets: int = 200, segments: int = 5
) -> dict[str, Any]:
    """The default random scenario (a new one at every reset, as training sees it): reset time, steps/s with
    resets in one process, and steps/s of 1 and ``workers`` worker processes of each vectorised env.

    The process first does ``warmup_resets`` resets (a training process is past them in its first seconds:
    they load clips and compile the pooled scenes), as does every worker; the first,
    cold reset is reported apart. Steps/s are measured over ``segments`` equal stretches and given as mean
    and 95 % interval; wall and process CPU time are both reported, with the 1-minute load average at the start.
    """
    import os

    import gymnasium as gym

    import uptor_sim  # noqa: F401

    load = os.getloadavg()[0]
    rng = np.random.default_rng(seed)
    env = gym.make("uptor_sim/HumanNav-v0").unwrapped
    begin = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    cold_reset_s = time.perf_counter() - begin
    for _ in range(warmup_resets):
        obs, _ = env.reset()
    reset_s, reset_cpu_s, wall_rates, cpu_rates = [], [], [], []
    stretch = max(1, steps // segments)
    for _ in range(max(1, steps // stretch)):
        start, start_cpu = time.perf_counter(), time.process_time()
        for _ in range(stretch):
            obs, _, terminated, truncated, _ = env.step(_noisy_toward_goal(obs, rng))
            if terminated or truncated:
                begin, begin_cpu = time.perf_counter(), time.process_time()
                obs, _ = env.reset()
                reset_s.append(time.perf_counter() - begin)
                reset_cpu_s.append(time.process_time() - begin_cpu)
        wall_rates.append(stretch / (time.perf_counter() - start))
        cpu_rates.append(stretch / max(time.process_time() - start_cpu, 1e-9))
    env.close()
    single = mean_interval(wall_rates)
    rounds = max(1, steps // workers)
    vector = {
        backend: {
            count: _vector_steps_per_s(backend, count, rounds, warmup_resets, seed) for count in sorted({1, workers})
        }
        for backend in vector_backends()
    }
    return {
        "steps": stretch * len(wall_rates),
        "resets": len(reset_s),
        "cold_reset_ms": 1e3 * cold_reset_s,
        "reset_ms": _scaled(median_interval(reset_s), 1e3),
        "reset_cpu_ms": _scaled(median_interval(reset_cpu_s), 1e3),
        "steps_per_s_with_resets": single,
        "cpu_steps_per_s_with_resets": mean_interval(cpu_rates),
        "workers": workers,
        "vector_steps_per_s": {backend: {str(k): v for k, v in rates.items()} for backend, rates in vector.items()},
        "vector_scaling": {backend: rates[workers] / single["mean"] for backend, rates in vector.items()},
        "load_average_1min": load,
    }


def _scaled(summary: dict[str, Any], factor: float) -> dict[str, Any]:
    """A ``median_interval`` summary with its figures multiplied by ``factor`` (seconds to milliseconds)."""
    median = summary["median"]
    return {
        "median": None if median is None else median * factor,
        "ci95": [None if v is None else v * factor for v in summary["ci95"]],
        "n": summary["n"],
    }


def run_bench(steps: int, seed: int, warmup_resets: int = 200) -> dict[str, Any]:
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
        "random": bench_random(steps, seed, warmup_resets=warmup_resets),
    }
    return report

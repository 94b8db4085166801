"""uptor_sim: a testbed for human-aware robot navigation around replayed, full-body human motion.

The public API is listed in ``__all__``; each name is imported on first use so that
``import uptor_sim`` stays cheap (no torch or MuJoCo until they are needed).
Importing the package registers the Gymnasium environment ``uptor_sim/HumanNav-v0``.
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
import sys
from typing import Any

__version__ = "0.1.0"

_PUBLIC: dict[str, str] = {
    # errors
    "UptorSimError": "uptor_sim.errors",
    "DataFormatError": "uptor_sim.errors",
    "ScenarioError": "uptor_sim.errors",
    "CheckpointError": "uptor_sim.errors",
    "DataNotFoundError": "uptor_sim.errors",
    "ConfigError": "uptor_sim.errors",
    "ActionError": "uptor_sim.errors",
    # skeletons and motion data
    "Skeleton": "uptor_sim.skeletons",
    "get_skeleton": "uptor_sim.skeletons",
    "joint_map": "uptor_sim.skeletons",
    "MotionClip": "uptor_sim.motion.clip",
    "ClipMeta": "uptor_sim.motion.clip",
    "load_clip": "uptor_sim.motion.io",
    "load_darko": "uptor_sim.motion.darko",
    "save_darko": "uptor_sim.motion.darko",
    "Track": "uptor_sim.motion.eth_ucy",
    "load_tracks": "uptor_sim.motion.eth_ucy",
    "load_fold": "uptor_sim.motion.eth_ucy",
    "data_root": "uptor_sim.motion.sources",
    "catalog": "uptor_sim.motion.sources",
    "CatalogEntry": "uptor_sim.motion.sources",
    "split_of": "uptor_sim.motion.sources",
    "fold_of": "uptor_sim.motion.sources",
    # forecasting
    "History": "uptor_sim.forecast.predictor",
    "Forecast": "uptor_sim.forecast.predictor",
    "Predictor": "uptor_sim.forecast.predictor",
    "load_predictor": "uptor_sim.forecast.predictor",
    "train_parallel": "uptor_sim.forecast.distributed",
    # simulation
    "Scenario": "uptor_sim.sim.scenario",
    "load_scenario": "uptor_sim.sim.scenario",
    "random_scenario": "uptor_sim.sim.scenario",
    "SensorConfig": "uptor_sim.sim.sensor",
    "KeypointSensor": "uptor_sim.sim.sensor",
    "HumanNavEnv": "uptor_sim.envs.nav",
    "RewardConfig": "uptor_sim.envs.nav",
    "EgocentricObservation": "uptor_sim.envs.wrappers",
    "ForecastObservation": "uptor_sim.envs.wrappers",
    "EncoderConfig": "uptor_sim.control.features",
    # control and benchmark
    "clearance": "uptor_sim.geometry",
    "HumanAwareController": "uptor_sim.control.planner",
    "PlannerConfig": "uptor_sim.control.planner",
    "PLANNER_VARIANTS": "uptor_sim.control.planner",
    "planner_config": "uptor_sim.control.planner",
    "Policy": "uptor_sim.control.policy",
    "StraightToGoal": "uptor_sim.control.policy",
    "load_policy": "uptor_sim.control.policy",
    "make_policy": "uptor_sim.control.policy",
    "train_planner": "uptor_sim.rl.train",
    "run_episode": "uptor_sim.bench.closed_loop",
    "prepare_episode": "uptor_sim.bench.closed_loop",
    "NullRecorder": "uptor_sim.bench.closed_loop",
    "run_suite": "uptor_sim.bench.sweep",
    "run_sweep": "uptor_sim.bench.sweep",
    "EpisodeTask": "uptor_sim.bench.sweep",
    "RayBackend": "uptor_sim.bench.ray_backend",
    "run_train_sweep": "uptor_sim.bench.train_sweep",
    # visualisation
    "EpisodeRecorder": "uptor_sim.viz.rerun",
    "record_episode": "uptor_sim.viz.rerun",
    "RerunRecorder": "uptor_sim.viz.rerun",
    "TraceRecorder": "uptor_sim.viz.plots",
    "record_forecast_windows": "uptor_sim.viz.rerun",
    "plot_episode_topdown": "uptor_sim.viz.plots",
    "plot_forecast_strip": "uptor_sim.viz.plots",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'uptor_sim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


def _choose_gl_backend() -> None:
    """Pick an offscreen OpenGL backend for MuJoCo rendering where there is no display.

    MuJoCo reads ``MUJOCO_GL`` when it is first imported, so this runs on ``import uptor_sim``;
    a value the user set, or a display, is left alone.
    """
    if "MUJOCO_GL" in os.environ or "mujoco" in sys.modules or not sys.platform.startswith("linux"):
        return
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ["MUJOCO_GL"] = "egl" if ctypes.util.find_library("EGL") else "osmesa"


def _register_envs() -> None:
    """Register ``uptor_sim/HumanNav-v0`` and its flat-observation views with Gymnasium (imported lazily by make)."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a declared dependency
        return
    entry_points = {
        "uptor_sim/HumanNav-v0": "uptor_sim.envs.nav:HumanNavEnv",
        "uptor_sim/HumanNavFlat-v0": "uptor_sim.envs.wrappers:EgocentricObservation",
        "uptor_sim/HumanNavForecast-v0": "uptor_sim.envs.wrappers:ForecastObservation",
    }
    for env_id, entry_point in entry_points.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_choose_gl_backend()
_register_envs()

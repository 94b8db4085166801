"""Closed-loop episodes and sweeps: the human-aware controller driving ``HumanNav-v0``, scored per episode.

:func:`run_episode` drives one episode of a scenario with one predictor and returns an
:class:`EpisodeResult` with the metrics of ``docs/control.md``: success, collision, ``min_clearance_m``
(exact robot-cylinder to body-capsule distance on the true nav17 bodies), ``intrusion_time_s`` (time with
clearance under 0.5 m), time to goal, path length, mean absolute jerk, the online forecast errors
``ade_tr_m`` and ``mpjpe_global_m`` (every fresh forecast against the true future in ``info``) and the
controller's compute time. Sweeps over many episodes live in :mod:`uptor_sim.bench.sweep`.

Suites live in ``scenarios/suites.yaml``: a list of scenarios (with optional overrides) and a jitter
that each seed applies to the people's placements and timing, so that seeds vary the encounters and not
only the sensor's noise.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from uptor_sim.bench.metrics import EpisodeStates, social_metrics
from uptor_sim.control.planner import (
    CostToGo,
    Forecaster,
    HumanAwareController,
    PlannerConfig,
    PlanStep,
    StaticMap,
    make_forecaster,
    planner_config,
)
from uptor_sim.control.policy import is_policy_spec, make_policy, planner_label
from uptor_sim.errors import ScenarioError
from uptor_sim.forecast.metrics import step_errors
from uptor_sim.forecast.predictor import Predictor
from uptor_sim.geometry import NAV17_RADII_M, body_capsules, person_clearance
from uptor_sim.resources import scenarios_dir, suites_file
from uptor_sim.sim.robot import ROBOT_HEIGHT_M
from uptor_sim.sim.scenario import Scenario, load_scenario
from uptor_sim.sim.sensor import SensorConfig
from uptor_sim.skeletons import get_skeleton

__all__ = [
    "DEFAULT_PLANNER",
    "INTRUSION_DISTANCE_M",
    "SCENARIOS_DIR",
    "SUITES_FILE",
    "TIMING_FIELDS",
    "EpisodeResult",
    "Jitter",
    "NullRecorder",
    "Recorder",
    "Recorders",
    "Suite",
    "SuiteEntry",
    "episode_scenario",
    "load_suite",
    "make_env",
    "prepare_episode",
    "run_episode",
    "scenario_file",
    "static_shortest_path_m",
]

SCENARIOS_DIR = scenarios_dir()
SUITES_FILE = suites_file()
INTRUSION_DISTANCE_M = 0.5
ROBOT_HEIGHT_RANGE_M = (0.0, ROBOT_HEIGHT_M)  # the robot chassis, from the floor to its top
NAV17_ROOT = get_skeleton("nav17").root  # the joint whose planar position is a person's position
HISTORY_S = 1.0  # how much sensor history the observation keeps (what nav-2s observes)
DEFAULT_PLANNER = "sampling"
TIMING_FIELDS = ("controller_ms_mean", "controller_ms_p95", "predict_ms_mean", "wall_s")


# --- suites -------------------------------------------------------------------------------------------


class Jitter(BaseModel):
    """Per-seed perturbation of every person: uniform offsets within these bounds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    time_offset_s: float = Field(0.0, ge=0, description="shift of the person's clip timing")
    position_m: float = Field(0.0, ge=0, description="shift of the placement along x and along y")
    heading_rad: float = Field(0.0, ge=0, description="turn of the placement heading")


class SuiteEntry(BaseModel):
    """One scenario of a suite: its file and the fields it overrides (only the time limit, for short runs)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scenario: str
    time_limit_s: float | None = Field(None, gt=0)


class Suite(BaseModel):
    """A named list of scenarios and the jitter each seed applies to them."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    jitter: Jitter = Field(default_factory=Jitter)
    scenarios: tuple[SuiteEntry, ...]


def load_suite(name: str, path: str | Path = SUITES_FILE) -> Suite:
    """The suite ``name`` of a suites file (``scenarios/suites.yaml`` by default), validated.

    A scenario given by name is the YAML file of that stem beside the suites file.
    """
    path = Path(path)
    try:
        suites = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read suites file ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ScenarioError(f"{path}: expected a YAML suites file ({type(exc).__name__}: {exc})") from None
    if not isinstance(suites, dict) or name not in suites:
        found = sorted(map(str, suites)) if isinstance(suites, dict) else type(suites).__name__
        raise ScenarioError(f"{path}: no suite named {name!r}; found {found}")
    spec = suites[name]
    if not isinstance(spec, dict):
        raise ScenarioError(f"{path}: {name}: expected a mapping with 'scenarios', found {spec!r}")
    listed = spec.get("scenarios")
    if not isinstance(listed, list) or not listed:
        raise ScenarioError(f"{path}: {name}.scenarios: expected a non-empty list of scenarios, found {listed!r}")
    bad = next((k for k, e in enumerate(listed) if not isinstance(e, str | dict)), None)
    if bad is not None:
        raise ScenarioError(f"{path}: {name}.scenarios[{bad}]: expected a name or mapping, found {listed[bad]!r}")
    spec = dict(spec)
    entries = [{"scenario": e} if isinstance(e, str) else dict(e) for e in listed]
    for entry in entries:  # names are files beside the suites file
        if isinstance(entry.get("scenario"), str) and not Path(entry["scenario"]).suffix:
            entry["scenario"] = str(path.parent / f"{entry['scenario']}.yaml")
    spec["scenarios"] = entries
    try:
        return Suite.model_validate({"name": name, **spec})
    except ValidationError as exc:
        problems = "; ".join(f"{name}.{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ScenarioError(f"{path}: {problems}") from None


def scenario_file(reference: str) -> Path:
    """``crossing`` -> ``scenarios/crossing.yaml``; a reference with a suffix is a path."""
    path = Path(reference)
    return path if path.suffix else SCENARIOS_DIR / f"{reference}.yaml"


def episode_scenario(
    base: Scenario, seed: int, drop_rate: float | None = None, jitter: Jitter | None = None
) -> Scenario:
    """``base`` with the seed's jitter applied to every person and the sensor's whole-frame drop rate set.

    The jitter draws from a generator seeded by ``(seed, crc32(scenario name))``, so a seed means the same
    perturbation for every predictor and drop rate.
    """
    spec = base.model_dump(mode="json")
    if jitter is not None and base.people:
        rng = np.random.default_rng([seed, zlib.crc32(base.name.encode())])
        draws = rng.uniform(-1.0, 1.0, size=(len(base.people), 4))
        for person, (dt, dx, dy, dh) in zip(spec["people"], draws, strict=True):
            person["time_offset_s"] += float(dt) * jitter.time_offset_s
            person["placement"]["x"] += float(dx) * jitter.position_m
            person["placement"]["y"] += float(dy) * jitter.position_m
            person["placement"]["heading_rad"] += float(dh) * jitter.heading_rad
    if drop_rate is not None:
        sensor = SensorConfig.from_spec({**base.sensor.model_dump(), "drop_rate": float(drop_rate)}, "sensor")
        spec["sensor"] = sensor.model_dump(mode="json")
    return load_scenario(spec)


# --- one episode --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeResult:
    """Metrics of one episode (``docs/control.md``); NaN where a metric is undefined (e.g. no forecast made)."""

    scenario: str
    predictor: str
    planner: str  # the controller variant (control.planner.PLANNER_VARIANTS)
    sensor: str  # the sensor preset that replaced the scenario's, or "scenario" for its own
    seed: int
    drop_rate: float
    success: bool
    collision: bool
    wall_collision: bool
    outcome: str  # goal, collision, wall or timeout
    min_clearance_m: float
    intrusion_time_s: float
    time_to_goal_s: float
    path_length_m: float
    mean_abs_jerk_mps3: float
    collision_fault: str  # robot, person or none (bench.metrics.SocialMetrics, docs/control.md)
    contact_speed_mps: float
    min_ttc_s: float
    spl: float
    shortest_path_m: float
    path_irregularity_rad_per_m: float
    time_not_moving_s: float
    time_within_0_5m_robot_s: float
    time_within_0_5m_person_s: float
    time_within_1_2m_robot_s: float
    time_within_1_2m_person_s: float
    ade_tr_m: float
    mpjpe_global_m: float
    forecasts: int
    infeasible_fraction: float
    steps: int
    sim_time_s: float
    controller_ms_mean: float
    controller_ms_p95: float
    predict_ms_mean: float
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record (NaN and inf become None)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> EpisodeResult:
        return cls(**{k: (math.nan if v is None else v) for k, v in record.items() if k in cls.__dataclass_fields__})


class Recorder(Protocol):
    """What :func:`run_episode` tells an observer of the episode: the scenario, each control step, the result.

    ``record`` is called before each action with the controller's decision (``plan``) and once more for
    the state after the last step with ``plan=None``; ``end`` gets the result, or None if the episode
    raised. A recorder only reads: nothing it does feeds back into the episode.
    """

    def begin(self, scenario: Scenario) -> None: ...

    def record(
        self, step: int, observation: Mapping[str, np.ndarray], info: Mapping[str, Any], plan: PlanStep | None
    ) -> None: ...

    def end(self, result: EpisodeResult | None) -> None: ...


class NullRecorder:
    """The default :class:`Recorder`: records nothing."""

    def begin(self, scenario: Scenario) -> None:
        """Nothing to set up."""

    def record(
        self, step: int, observation: Mapping[str, np.ndarray], info: Mapping[str, Any], plan: PlanStep | None
    ) -> None:
        """Discard the step."""

    def end(self, result: EpisodeResult | None) -> None:
        """Nothing to finish."""


class Recorders:
    """Several recorders fed by one episode, in the order given (e.g. a rerun recording and a plot trace)."""

    def __init__(self, *recorders: Recorder) -> None:
        self.recorders = recorders

    def begin(self, scenario: Scenario) -> None:
        for recorder in self.recorders:
            recorder.begin(scenario)

    def record(
        self, step: int, observation: Mapping[str, np.ndarray], info: Mapping[str, Any], plan: PlanStep | None
    ) -> None:
        for recorder in self.recorders:
            recorder.record(step, observation, info, plan)

    def end(self, result: EpisodeResult | None) -> None:
        for recorder in self.recorders:
            recorder.end(result)


def make_env(scenario: Scenario, horizon_s: float) -> Any:
    """The ``HumanNav-v0`` env of ``scenario``, with a second of sensor history and ``horizon_s`` of true future."""
    import gymnasium as gym

    import uptor_sim  # noqa: F401  (registers the env)

    history_len = max(2, math.ceil(HISTORY_S * scenario.sensor.rate_hz) + 1)
    return gym.make(
        "uptor_sim/HumanNav-v0",
        scenario=scenario,
        max_people=max(1, len(scenario.people)),
        history_len=history_len,
        info_future_s=horizon_s,
        disable_env_checker=True,
    )


def _people_clearance(info: Mapping[str, Any], robot_radius_m: float) -> np.ndarray:
    """``[P]`` exact clearance from the robot's cylinder to each person's true nav17 body (inf if absent)."""
    people = int(info["num_people"])
    capsules = body_capsules(info["people_keypoints"][:people], NAV17_RADII_M, present=info["people_active"][:people])
    xy = np.asarray(info["robot_pose"][:2])
    return person_clearance(xy, robot_radius_m, capsules, height_range_m=ROBOT_HEIGHT_RANGE_M).reshape(people)


class _Scores:
    """Accumulates one episode's per-step quantities: the states for the metrics, forecast errors, timings."""

    def __init__(self, info: Mapping[str, Any], robot_radius_m: float) -> None:
        self.robot_radius_m = robot_radius_m
        self.poses: list[np.ndarray] = []
        self.people_xy: list[np.ndarray] = []
        self.active: list[np.ndarray] = []
        self.clearances: list[np.ndarray] = []
        self.contacts: list[np.ndarray] = []
        self.ade: list[np.ndarray] = []
        self.mpjpe: list[np.ndarray] = []
        self.compute_s: list[float] = []
        self.predict_s: list[float] = []
        self.infeasible = 0
        self.step(info)

    def forecast_errors(self, controller: HumanAwareController, info: Mapping[str, Any]) -> None:
        """Score this step's fresh forecasts against the true future of the same people."""
        forecast = controller.last.forecast
        ids = np.asarray(info["people_track_ids"])
        alive = np.asarray(info["people_active"], dtype=bool) & (ids >= 0)
        match = (forecast.track_ids[:, None] == ids[None, :]) & alive[None, :] & forecast.fresh[:, None]
        rows, people = np.nonzero(match)
        if rows.size == 0:
            return
        truth = np.asarray(info["people_future"])[people]
        steps = min(truth.shape[1], forecast.keypoints.shape[1] - 1)
        errors = step_errors(forecast.keypoints[rows, 1 : steps + 1], truth[:, :steps])
        self.ade.append(errors["tr"].mean(axis=1))
        self.mpjpe.append(errors["global"].mean(axis=1))

    @property
    def steps(self) -> int:
        """Control steps taken so far."""
        return len(self.poses) - 1

    def step(self, info: Mapping[str, Any]) -> None:
        """Keep the state the env reached: robot pose, people's roots and presence, clearances, contacts."""
        people = int(info["num_people"])
        self.poses.append(np.asarray(info["robot_pose"], dtype=np.float64))
        self.people_xy.append(np.asarray(info["people_keypoints"][:people, NAV17_ROOT, :2], dtype=np.float64))
        self.active.append(np.asarray(info["people_active"][:people], dtype=bool))
        self.clearances.append(_people_clearance(info, self.robot_radius_m))
        self.contacts.append(np.asarray(info["human_contact"][:people], dtype=bool))

    def states(self, dt_s: float) -> EpisodeStates:
        """The episode's states as arrays, for :func:`~uptor_sim.bench.metrics.social_metrics`."""
        poses = np.stack(self.poses)
        return EpisodeStates(
            dt_s=dt_s,
            robot_xy=poses[:, :2],
            robot_yaw_rad=poses[:, 2],
            people_xy=np.stack(self.people_xy),
            active=np.stack(self.active),
            clearance_m=np.stack(self.clearances),
            contact=np.stack(self.contacts),
        )

    def plan(self, plan: PlanStep | None, act_s: float) -> None:
        """One step's compute time (the controller's own, else the policy's whole act) and feasibility."""
        self.compute_s.append(act_s if plan is None else plan.compute_s)
        if plan is not None:
            self.predict_s.append(plan.predict_s)
            self.infeasible += not plan.feasible


def _mean(chunks: Sequence[np.ndarray]) -> float:
    return float(np.concatenate(chunks).mean()) if chunks else math.nan


def prepare_episode(
    scenario: str | Path | Scenario,
    seed: int,
    drop_rate: float | None = None,
    *,
    sensor: str | None = None,
    jitter: Jitter | None = None,
    time_limit_s: float | None = None,
) -> Scenario:
    """The scenario one episode runs: loaded if named, its sensor and time limit replaced, jittered for the seed.

    ``sensor`` is a preset name of :meth:`SensorConfig.preset` that replaces the scenario's sensor;
    ``drop_rate`` then replaces that sensor's whole-frame drop rate. Given a suite's ``jitter`` and its
    entry's ``time_limit_s``, this is exactly the scenario of that suite's episode ``seed``.
    """
    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario_file(str(scenario)))
    if time_limit_s is not None:
        base = base.model_copy(update={"time_limit_s": float(time_limit_s)})
    if sensor is not None:
        base = base.model_copy(update={"sensor": SensorConfig.preset(sensor)})
    return episode_scenario(base, seed, drop_rate, jitter)


def run_episode(
    scenario: str | Path | Scenario,
    predictor: str | Path | Predictor | Forecaster = "constant_velocity",
    seed: int = 0,
    drop_rate: float | None = None,
    *,
    sensor: str | None = None,
    jitter: Jitter | None = None,
    time_limit_s: float | None = None,
    config: PlannerConfig | None = None,
    predictor_name: str | None = None,
    recorder: Recorder | None = None,
    planner: str = DEFAULT_PLANNER,
) -> EpisodeResult:
    """One episode of ``scenario`` (a name in ``scenarios/``, a file or a :class:`Scenario`) and its metrics.

    ``sensor``, ``drop_rate``, ``jitter`` and ``time_limit_s`` prepare the scenario as
    :func:`prepare_episode` does; the env is reset with ``seed``. ``planner`` names the controller variant
    (:data:`~uptor_sim.control.planner.PLANNER_VARIANTS`, resolved by ``planner_config``; ``config``
    replaces its settings), or is another :class:`~uptor_sim.control.policy.Policy` of
    :func:`~uptor_sim.control.policy.make_policy`: ``straight`` or a learned ``LABEL=DIR/policy.zip`` (one that
    observes a forecast gets this episode's predictor; one that does not ignores it). ``recorder`` receives
    the episode's scenario, every control step (observation, info and the controller's decision, None for
    a learned policy) and the result; the default records nothing.
    """
    import time

    start = time.perf_counter()
    recorder = recorder or NullRecorder()
    episode = prepare_episode(scenario, seed, drop_rate, sensor=sensor, jitter=jitter, time_limit_s=time_limit_s)
    config = config or (PlannerConfig() if is_policy_spec(planner) else planner_config(planner))
    forecaster = predictor if hasattr(predictor, "forecast") else make_forecaster(predictor)
    controller = make_policy(planner, episode, forecaster, config)
    env = make_env(episode, config.horizon_s)
    result = None
    try:
        observation, info = env.reset(seed=seed)
        recorder.begin(episode)
        scores = _Scores(info, config.robot_radius_m)
        terminated = truncated = False
        while not (terminated or truncated):
            act_start = time.perf_counter()
            action = controller.act(observation, info)
            plan = getattr(controller, "last", None)  # the sampling controller's decision; learned ones have none
            recorder.record(scores.steps, observation, info, plan)
            scores.plan(plan, time.perf_counter() - act_start)
            if plan is not None:
                scores.forecast_errors(controller, info)
            observation, _, terminated, truncated, info = env.step(action)
            scores.step(info)
        recorder.record(scores.steps, observation, info, None)
        sensor_label = "scenario" if sensor is None else sensor
        labels = _Labels(predictor_name or forecaster.name, planner_label(planner), sensor_label)
        shortest_m = static_shortest_path_m(episode, config)
        result = _result(episode, labels, seed, info, scores, episode.control_dt_s, shortest_m, start)
    finally:
        env.close()
        recorder.end(result)
    return result


class _Labels(NamedTuple):
    """What names an episode's predictor, planner and sensor in its record."""

    predictor: str
    planner: str
    sensor: str


def static_shortest_path_m(scenario: Scenario, config: PlannerConfig) -> float:
    """The shortest way from the robot's start into its goal region around walls and obstacles (no people).

    Read off the controller's static wavefront field (:class:`~uptor_sim.control.planner.CostToGo`) at
    the start, less the goal tolerance: the reference path of ``spl``.
    """
    robot = scenario.robot
    field = CostToGo(
        StaticMap.from_arena(scenario.arena), np.array([robot.goal.x, robot.goal.y]), config.robot_radius_m,
        config.grid_resolution_m,
    )  # fmt: skip
    return max(float(field(np.array([robot.start.x, robot.start.y]))) - robot.goal_tolerance_m, 0.0)


def _result(
    scenario: Scenario,
    labels: _Labels,
    seed: int,
    info: Mapping[str, Any],
    scores: _Scores,
    dt_s: float,
    shortest_path_m: float,
    start_s: float,
) -> EpisodeResult:
    import time

    human = bool(np.asarray(info["human_contact"]).any())
    wall = bool(info["wall_contact"])
    reached = bool(info["goal_reached"]) and not (human or wall)
    outcome = "collision" if human else "wall" if wall else "goal" if reached else "timeout"
    states = scores.states(dt_s)
    goal_xy = np.array([scenario.robot.goal.x, scenario.robot.goal.y])
    social = social_metrics(states, reached, shortest_path_m, goal_xy)
    positions = states.robot_xy
    steps = len(positions) - 1
    clearances = states.clearance_m.min(axis=1, initial=np.inf)
    jerk = np.linalg.norm(np.diff(positions, n=3, axis=0), axis=1) / dt_s**3
    compute_ms = np.asarray(scores.compute_s) * 1e3
    return EpisodeResult(
        scenario=scenario.name,
        predictor=labels.predictor,
        planner=labels.planner,
        sensor=labels.sensor,
        seed=int(seed),
        drop_rate=float(scenario.sensor.drop_rate),
        success=reached,
        collision=human,
        wall_collision=wall,
        outcome=outcome,
        min_clearance_m=float(clearances.min()),
        intrusion_time_s=float((clearances[1:] < INTRUSION_DISTANCE_M).sum() * dt_s),
        time_to_goal_s=float(info["time_s"]) if reached else math.nan,
        path_length_m=float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()),
        mean_abs_jerk_mps3=float(jerk.mean()) if jerk.size else math.nan,
        **asdict(social),
        ade_tr_m=_mean(scores.ade),
        mpjpe_global_m=_mean(scores.mpjpe),
        forecasts=int(sum(len(a) for a in scores.ade)),
        infeasible_fraction=scores.infeasible / max(steps, 1),
        steps=steps,
        sim_time_s=float(info["time_s"]),
        controller_ms_mean=float(compute_ms.mean()) if compute_ms.size else math.nan,
        controller_ms_p95=float(np.percentile(compute_ms, 95)) if compute_ms.size else math.nan,
        predict_ms_mean=float(np.mean(scores.predict_s) * 1e3) if scores.predict_s else math.nan,
        wall_s=time.perf_counter() - start_s,
    )

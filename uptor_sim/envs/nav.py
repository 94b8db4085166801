"""``HumanNavEnv``: drive a differential-drive robot to a goal among replayed people seen through a keypoint sensor.

Registered as ``uptor_sim/HumanNav-v0``. Frames and units (``docs/environment.md`` has the full spec): the
world frame is right-handed, z up, metres; yaw is counter-clockwise from world +x; the robot frame has x
forward and y to the left. People's keypoints in the observation are in the world frame (what predictors
take); the observation also carries the robot's pose, so converting them to the robot frame is one rotation.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from uptor_sim.errors import ActionError, ConfigError, ScenarioError, UptorSimError
from uptor_sim.geometry import vertical_segment_distance
from uptor_sim.sim.humans import People
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M, Robot
from uptor_sim.sim.scenario import Scenario, load_scenario, random_scenario
from uptor_sim.sim.scene import GROUP_HUMANS, GROUP_STATIC, Scene, build_scene
from uptor_sim.sim.sensor import KeypointSensor, RayOccluder, SensorConfig, SensorHistory, sensor_pose
from uptor_sim.skeletons import get_skeleton, joint_map

__all__ = ["HumanNavEnv", "RewardConfig"]

_LOG = logging.getLogger(__name__)
POSITION_BOUND_M = 1000.0  # bound of every position in the observation space (Box limits must be finite)
SPEED_BOUND = 100.0  # bound of the measured linear (m/s) and angular (rad/s) speeds
AGE_BOUND_S = 1000.0
NAV17_JOINTS = get_skeleton("nav17").num_joints
CAMERAS = ("track", "top")
DETECTION_RADIUS_M = 0.035
PEOPLE_FADED_ALPHA = 0.3
DETECTION_RGBA = np.array([1.0, 0.9, 0.1, 1.0], dtype=np.float32)
RANDOM_PEOPLE_CAPACITY = 8  # info rows per person for random scenarios (the generator draws at most 5 people)
_TIME_EPS_S = 1e-9
_REWARD_TERMS = ("progress", "collision", "wall_collision", "clearance", "time", "goal")
SPLITS = ("train", "test")
MAX_RENDER_SIZE = (1280, 960)  # the offscreen buffer build_scene gives the model


def _check_count(name: str, value: object) -> None:
    """``value`` must be an int >= 1 (a bool is not a count)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ConfigError(f"{name}: expected a whole number >= 1, found {value!r}")


def _command(action: object) -> tuple[float, float]:
    """The action as ``(v, omega)`` floats; any other shape, a non-real dtype or a non-finite value is refused."""
    array = np.asarray(action)
    if array.shape != (2,):
        raise ActionError(f"action: expected shape (2,) (v, omega in [-1, 1]), found shape {array.shape}")
    if array.dtype.kind not in "fiu":  # bool, complex, strings and objects are not commands
        raise ActionError(f"action: expected real numbers, found dtype {array.dtype}")
    v, omega = (float(value) for value in array.tolist())
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ActionError(f"action: expected finite values, found {[v, omega]}")
    return v, omega


class RewardConfig(BaseModel):
    """Weights of the reward terms; each step's reward is their sum (see ``docs/environment.md``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    progress_per_m: float = Field(1.0, description="reward per metre the goal distance shrank this step")
    collision: float = Field(10.0, ge=0.0, description="penalty when the robot touches a person (ends the episode)")
    wall_collision: float = Field(5.0, ge=0.0, description="penalty when it touches a wall or obstacle (ends it)")
    comfort_distance_m: float = Field(0.5, ge=0.0, description="clearance below which shaping penalises")
    clearance_per_m_s: float = Field(2.0, ge=0.0, description="penalty per metre under comfort, per second")
    time_per_s: float = Field(0.1, ge=0.0, description="penalty per second of sim time")
    goal_bonus: float = Field(10.0, description="reward on reaching the goal (ends the episode)")


# --- the environment -------------------------------------------------------------------------------------


class HumanNavEnv(gym.Env):
    """Reach the goal without touching anyone, leaving people room, from a noisy view of their bodies.

    ## Description
    A differential-drive robot (``assets/robots/diffdrive.xml``, a 0.35 m radius chassis) drives across a
    MuJoCo arena among people who replay real motion capture (one capsule per bone). It sees them only
    through a simulated keypoint sensor (field of view, occlusion, noise, drops, latency). Each ``step``
    applies one command for one control period (``1 / control_rate_hz``, 0.1 s by default) of physics.
    ``docs/environment.md`` has the full specification, frames and timings.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: normalised ``(v, omega)``. ``v = a0 * max_speed_mps`` for ``a0 >= 0``,
    ``a0 * max_reverse_speed_mps`` below; ``omega = a1 * max_angular_speed_radps``; the robot's speed and
    acceleration limits then apply. An action of another shape, a bool, complex or string dtype, or a
    non-finite value raises :class:`~uptor_sim.errors.ActionError`.

    ## Observation Space
    ``Dict`` (float32 unless noted; zero where missing, never NaN), with ``K = max_people``,
    ``H = history_len``, ``J`` = 17 (nav17) or the native skeleton's joints:
      ``robot [6]`` x m, y m, cos yaw, sin yaw, v m/s, omega rad/s (world frame, measured);
      ``goal [2]`` goal position in the robot frame (x forward, y left), m;
      ``keypoints [K, H, J, 3]`` world-frame joints of up to K tracked people over the last H sensor
      frames that arrived (oldest first), m; ``joint_valid [K, H, J]`` and ``frame_valid [K, H]`` int8 0/1;
      ``ages_s [K, H]`` how long ago each frame was captured (history slots no frame has reached yet
      continue the sensor's nominal schedule backwards, invalid); ``track_ids [K]`` int64, -1 for an empty slot.
      Slots hold the tracks seen in the history, nearest first (by the latest valid view of each).

    ## Rewards
    The sum of the terms of :class:`RewardConfig` (each reported in ``info["reward_terms"]``):
    ``progress`` (+1 per metre the goal distance shrank), ``collision`` (-10 on touching a person),
    ``wall_collision`` (-5 on touching a wall or obstacle), ``clearance`` (-2 per metre under the 0.5 m
    comfort distance, per second), ``time`` (-0.1 per second) and ``goal`` (+10 on arrival).

    ## Starting State
    The scenario's robot start pose at rest; people at their clips' poses at sim time 0 (a clip with a
    positive ``time_offset_s`` starts later, a negative one mid-clip). Without a fixed scenario, each
    ``reset`` draws one with :func:`~uptor_sim.sim.scenario.random_scenario` from ``np_random``;
    ``reset(options={"scenario": ...})`` or ``{"kind": ..., "split": ...}`` choose per episode.

    ## Episode End
    Terminated when the robot is within ``goal_tolerance_m`` of the goal, or touches a person, a wall or an
    obstacle. Truncated at the scenario's ``time_limit_s``.

    ## Information
    ``info`` holds the ground truth for evaluation and for oracle predictors: ``time_s``, ``robot_pose``,
    ``robot_velocity``, ``goal_distance_m``, ``goal_reached``, ``num_people``, ``people_active``,
    ``people_keypoints`` (true nav17 joints), ``people_future`` (the next ``info_future_s`` of them at the
    control rate) with ``future_times_s``, ``people_track_ids``, ``clearance_m`` (a lower bound per person)
    and ``min_clearance_m``, ``human_contact``, ``wall_contact``, ``collision`` and ``reward_terms``.

    ## Arguments
    ``gymnasium.make("uptor_sim/HumanNav-v0", **kwargs)`` passes:
      ``scenario`` a scenario file, mapping or :class:`~uptor_sim.sim.scenario.Scenario` (None: random ones);
      ``scenario_kind`` and ``split`` of the random scenarios (``"mixed"``, ``"train"``);
      ``max_people`` K (5) and ``history_len`` H (10), both >= 1;
      ``sensor`` a preset name, mapping or :class:`~uptor_sim.sim.sensor.SensorConfig` replacing the scenario's;
      ``reward`` the :class:`RewardConfig` weights; ``info_future_s`` >= 0 (2.0);
      ``people_capacity`` rows of the per-person ``info`` arrays (default: the scenario's people, 8 for
      random ones); ``render_mode`` ``"rgb_array"`` or ``"human"``; ``render_width`` and ``render_height``
      in pixels (640 x 480), from 1 to 1280 x 960; ``camera`` ``"track"`` or ``"top"``.
    A value of the wrong type or range raises :class:`~uptor_sim.errors.ConfigError` when the env is made.

    ## Version History
      v0: first release (MuJoCo >= 3.3, Gymnasium >= 1.0); actions and arguments checked on use.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | Path | Mapping[str, Any] | Scenario | None = None,
        *,
        scenario_kind: str = "mixed",
        split: Literal["train", "test"] = "train",
        max_people: int = 5,
        history_len: int = 10,
        sensor: str | Mapping[str, Any] | SensorConfig | None = None,
        reward: Mapping[str, Any] | RewardConfig | None = None,
        info_future_s: float = 2.0,
        people_capacity: int | None = None,
        render_mode: str | None = None,
        render_width: int = 640,
        render_height: int = 480,
        camera: Literal["track", "top"] = "track",
    ) -> None:
        for name, value in (("max_people", max_people), ("history_len", history_len),
                            ("render_width", render_width), ("render_height", render_height)):  # fmt: skip
            _check_count(name, value)
        if people_capacity is not None:
            _check_count("people_capacity", people_capacity)
        if render_width > MAX_RENDER_SIZE[0] or render_height > MAX_RENDER_SIZE[1]:
            raise ConfigError(
                f"render_width x render_height: at most {MAX_RENDER_SIZE[0]} x {MAX_RENDER_SIZE[1]} (the scene's "
                f"offscreen buffer), found {render_width} x {render_height}"
            )
        if (
            isinstance(info_future_s, bool)
            or not isinstance(info_future_s, int | float)
            or not (math.isfinite(info_future_s) and info_future_s >= 0.0)
        ):
            raise ConfigError(f"info_future_s: expected a finite number of seconds >= 0, found {info_future_s!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode: expected one of {self.metadata['render_modes']}, found {render_mode!r}")
        if camera not in CAMERAS:
            raise ConfigError(f"camera: expected one of {CAMERAS}, found {camera!r}")
        if split not in SPLITS:
            raise ConfigError(f"split: expected one of {SPLITS}, found {split!r}")
        self._fixed = None if scenario is None else load_scenario(scenario)
        self._kind, self._split = scenario_kind, split
        self._sensor_override = None if sensor is None else SensorConfig.from_spec(sensor)
        self.reward_config = _reward_config(reward)
        self.max_people, self.history_len = max_people, history_len
        self.info_future_s = float(info_future_s)
        self._people_capacity = people_capacity
        self.render_mode, self._camera = render_mode, camera
        self._render_size = (int(render_height), int(render_width))
        self._num_joints = self._observed_joints()
        self.observation_space = _observation_space(max_people, history_len, self._num_joints)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        if self._fixed is not None:
            self.metadata = {**self.metadata, "render_fps": self._fixed.control_rate_hz}
        self.physics_time_s = 0.0  # wall-clock seconds spent in mj_step since construction (for profiling)
        self._built: tuple[Scenario, Scene, Robot, People] | None = None
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None
        self._no_display_logged = False

    # --- episode set-up -----------------------------------------------------------------------------

    def _observed_joints(self) -> int:
        """J of the observation: 17 for nav17, else the fixed scenario's native skeleton size."""
        config = self._sensor_override or (self._fixed.sensor if self._fixed is not None else None)
        if config is None or config.skeleton == "nav17":
            return NAV17_JOINTS
        if self._fixed is None:
            raise ScenarioError("sensor.skeleton 'native' needs a fixed scenario (the observation size depends on it)")
        return People.from_scenario(self._fixed).joint_mask.shape[1]

    def _episode_scenario(self, options: Mapping[str, Any] | None) -> tuple[Scenario, bool]:
        """The coming episode's scenario (from ``options``, else the fixed one, else drawn) and if it was drawn."""
        options = dict(options or {})
        unknown = set(options) - {"scenario", "kind", "split"}
        if unknown:
            raise ScenarioError(f"reset options: unknown keys {sorted(unknown)}; expected scenario, kind, split")
        if "scenario" in options:
            return load_scenario(options["scenario"]), False
        if self._fixed is not None and "kind" not in options:
            return self._fixed, False
        rng = self.np_random.spawn(1)[0]
        return random_scenario(rng, options.get("kind", self._kind), options.get("split", self._split)), True

    def _build(self, scenario: Scenario) -> tuple[Scenario, Scene, Robot, People]:
        """The scene of ``scenario``, reused while the scenario stays the same (equal, not only identical)."""
        if self._built is not None and (self._built[0] is scenario or self._built[0] == scenario):
            return self._built
        people = People.from_scenario(scenario)
        scene = build_scene(scenario, people)
        self._close_renderer()
        self._built = (scenario, scene, Robot(scene), people)
        return self._built

    def _setup_episode(self, scenario: Scenario, random: bool) -> None:
        """Per-episode state: sensor, history, joint maps, contact flags and reward bookkeeping."""
        _, scene, robot, people = self._build(scenario)
        self._scenario, self._scene, self._robot, self._people = scenario, scene, robot, people
        self._dt_s = scenario.control_dt_s
        self._physics_dt_s = scenario.physics_timestep_s
        config = self._sensor_override or scenario.sensor
        count = people.num_people
        capacity = self._people_capacity or (RANDOM_PEOPLE_CAPACITY if random else count)
        if count > capacity:
            raise ScenarioError(f"scenario {scenario.name!r}: {count} people exceed people_capacity {capacity}")
        self._capacity = capacity
        self._to_nav17 = _nav17_index(people)
        self._all_nav17 = count > 0 and all(skeleton.name == "nav17" for skeleton in people.skeletons)
        native = config.skeleton == "native"
        joints = people.joint_mask.shape[1] if native else NAV17_JOINTS
        if joints != self._num_joints:
            raise ScenarioError(
                f"scenario {scenario.name!r}: the sensor's {config.skeleton} output has {joints} joints, "
                f"the observation space {self._num_joints}"
            )
        self._sensor_index = None if native or self._all_nav17 else self._to_nav17
        self._sensor_joint_mask = people.joint_mask if native else None
        occluder = RayOccluder(
            scene.model,
            scene.data,
            [ids[ids >= 0] for ids in scene.person_geom_ids],
            occluder_groups=(GROUP_STATIC, GROUP_HUMANS),
        )
        self._sensor = KeypointSensor(config, self.np_random.spawn(1)[0], occluder)
        self._history = SensorHistory(self.history_len, count, joints, 1.0 / config.rate_hz)
        width = people.joint_mask.shape[1]
        self._bone_parents, self._bone_children = (
            (people.bones + (np.arange(count) * width)[:, None, None]).reshape(-1, 2).T
        )
        self._nav17_local = self._to_nav17 - (np.arange(count) * width)[:, None]
        # what a capsule's axis distance loses to its radius and the robot's; -inf drops padded bones from the min
        self._bone_reach_m = np.where(people.bone_mask, people.radii_m + FOOTPRINT_RADIUS_M, -np.inf)
        self._robot_height_m = _footprint_height_m(scene)
        self._human_contact = np.zeros(count, dtype=bool)
        self._static_contact = False
        self._future_steps = round(self.info_future_s / self._dt_s)
        self._future_offsets_s = np.arange(1, self._future_steps + 1) * self._dt_s
        self._future: np.ndarray | None = None
        self._future_step = -1
        self._prefetched: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._prefetched_poses: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    # --- Gymnasium API ---------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        scenario, random = self._episode_scenario(options)
        self.metadata = {**self.metadata, "render_fps": scenario.control_rate_hz}
        self._setup_episode(scenario, random)
        self._scene.reset()
        self._robot.reset()
        self._steps, self._time_s = 0, 0.0
        self._pose_people(0.0)
        self._capture_due(0.0)
        self._receive()
        self._goal_distance_m = self._goal_distance()
        self._render_human()
        return self._observation(), self._info(self._clearance(), dict.fromkeys(_REWARD_TERMS, 0.0))

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        v, omega = _command(action)
        limits = self._scenario.robot
        v_mps = v * (limits.max_speed_mps if v >= 0.0 else limits.max_reverse_speed_mps)
        self._robot.apply_command(v_mps, omega * limits.max_angular_speed_radps, self._dt_s)
        self._human_contact[:] = False
        self._static_contact = False
        self._steps += 1
        self._advance(self._steps * self._dt_s)
        self._receive()

        clearance = self._clearance()
        distance_m = self._goal_distance()
        reached = distance_m <= limits.goal_tolerance_m
        terms = self._reward_terms(distance_m, clearance, reached)
        self._goal_distance_m = distance_m
        collided = bool(self._human_contact.any()) or self._static_contact
        terminated = bool(reached or collided)
        truncated = not terminated and self._time_s >= self._scenario.time_limit_s - _TIME_EPS_S
        self._render_human()
        return self._observation(), float(sum(terms.values())), terminated, truncated, self._info(clearance, terms)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.render_frame(self._camera)
        self._render_human()
        return None

    def close(self) -> None:
        self._close_renderer()

    # --- simulation --------------------------------------------------------------------------------

    def _advance(self, end_s: float) -> None:
        """Step physics to ``end_s``, posing people and taking sensor frames at their capture times."""
        self._prefetch_people(end_s)
        while True:
            capture_s = self._sensor.next_capture_s
            target_s = min(capture_s, end_s)
            steps = max(0, math.ceil((target_s - self._time_s) / self._physics_dt_s - 1e-6))
            if steps:
                self._pose_people(target_s)
                self._physics(steps)
                self._time_s += steps * self._physics_dt_s
            if capture_s > end_s + _TIME_EPS_S:
                break
            # the capture was the target: take it even where rounding left the physics a hair short of it
            self._capture_due(max(self._time_s, capture_s))
        self._time_s = end_s
        if self._posed_s != end_s:
            self._pose_people(end_s)

    def _prefetch_people(self, end_s: float) -> None:
        """Sample people once for the times this step is known to need: the next capture if it falls inside the
        step, the step's end (both posed), and the end of the info's future window (one pass instead of three)."""
        capture_s = self._sensor.next_capture_s
        posed = [capture_s, end_s] if capture_s < end_s else [end_s]
        future = [end_s + self._future_steps * self._dt_s] if self._future_steps else []
        times = posed + future
        joints, active = self._people.states_at(np.asarray(times))
        pos, quat = self._people.bone_poses(joints[: len(posed)])
        self._prefetched = {t: (joints[i], active[i]) for i, t in enumerate(times)}
        self._prefetched_poses = {t: (pos[i], quat[i]) for i, t in enumerate(posed)}

    def _state_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(joints [P, J, 3], active [P])`` at ``t_s``, prefetched where this step sampled it."""
        hit = self._prefetched.get(t_s)
        return self._people.state_at(t_s) if hit is None else hit

    def _pose_people(self, t_s: float) -> None:
        """Put every person's capsules at their pose at ``t_s`` and keep the joints for the sensor and info."""
        poses = self._prefetched_poses.get(t_s)
        if poses is None:
            self._joints, self._active = self._scene.set_people(t_s)
        else:
            self._joints, self._active = self._prefetched[t_s]
            self._scene.place_people(*poses, self._active)
        self._posed_s = t_s

    def _physics(self, steps: int) -> None:
        """``steps`` physics steps, recording every contact of the robot with people and static geoms."""
        model, data, scene = self._scene.model, self._scene.data, self._scene
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
            if data.ncon:
                contacts = scene.robot_contacts()
                self._human_contact |= contacts.people
                self._static_contact |= contacts.static
        self.physics_time_s += time.perf_counter() - start

    def _capture_due(self, until_s: float) -> None:
        """Take every sensor frame due by ``until_s``, with true keypoints at each capture time."""
        while self._sensor.next_capture_s <= until_s + _TIME_EPS_S:
            capture_s = self._sensor.next_capture_s
            posed = capture_s == self._posed_s
            joints, active = (self._joints, self._active) if posed else self._state_at(capture_s)
            if self._sensor_index is not None:
                joints = joints.reshape(-1, 3)[self._sensor_index]
            pose = self._robot.pose
            origin, yaw = sensor_pose(self._sensor.config.mount, pose[:2], pose[2])
            self._sensor.capture(joints, active, origin, yaw, self._sensor_joint_mask)

    def _receive(self) -> None:
        """Move the frames that have arrived by now into the history."""
        for frame in self._sensor.pop_arrived(self._time_s):
            self._history.push(frame)

    # --- observation, reward, info -----------------------------------------------------------------------

    def _goal_distance(self) -> float:
        x, y, _ = self._robot.pose
        goal = self._scenario.robot.goal
        return math.hypot(goal.x - x, goal.y - y)

    def _observation(self) -> dict[str, np.ndarray]:
        x, y, yaw = self._robot.pose
        v, omega = self._robot.velocity
        c, s = math.cos(yaw), math.sin(yaw)
        goal = self._scenario.robot.goal
        dx, dy = goal.x - x, goal.y - y
        keypoints, joint_valid, frame_valid, time_s, _ = self._history.window()
        k, h, j = self.max_people, self.history_len, self._num_joints
        slots = _nearest_tracks(keypoints, joint_valid, frame_valid, np.array([x, y]))[:k]
        n = slots.size
        obs_keypoints = np.zeros((k, h, j, 3), dtype=np.float32)
        obs_joint_valid = np.zeros((k, h, j), dtype=np.int8)
        obs_frame_valid = np.zeros((k, h), dtype=np.int8)
        ages = np.zeros((k, h), dtype=np.float32)
        track_ids = np.full(k, -1, dtype=np.int64)
        obs_keypoints[:n] = keypoints[:, slots].transpose(1, 0, 2, 3)
        obs_joint_valid[:n] = joint_valid[:, slots].transpose(1, 0, 2)
        obs_frame_valid[:n] = frame_valid[:, slots].T
        ages[:n] = self._time_s - time_s
        track_ids[:n] = self._history.track_ids[slots]
        return {
            "robot": np.array([x, y, c, s, v, omega], dtype=np.float32),
            "goal": np.array([c * dx + s * dy, -s * dx + c * dy], dtype=np.float32),
            "keypoints": obs_keypoints,
            "joint_valid": obs_joint_valid,
            "frame_valid": obs_frame_valid,
            "ages_s": ages,
            "track_ids": track_ids,
        }

    def _clearance(self) -> np.ndarray:
        """``[P]`` surface distance from the robot's body to each active person's nearest bone capsule (inf if absent).

        The robot's body is taken as every point within its footprint radius of the vertical segment from the
        floor to the top of its chassis: exact beside the chassis, slightly conservative above its top rim.
        """
        flat = self._joints.reshape(-1, 3)
        heights_m = (0.0, self._robot_height_m)
        axis = vertical_segment_distance(
            self._robot.pose[:2], heights_m, flat[self._bone_parents], flat[self._bone_children]
        )
        gap = (axis.reshape(self._bone_reach_m.shape) - self._bone_reach_m).min(axis=1, initial=np.inf)
        return np.where(self._active, gap, np.inf)

    def _reward_terms(self, distance_m: float, clearance: np.ndarray, reached: bool) -> dict[str, float]:
        w = self.reward_config
        nearest = float(clearance.min(initial=np.inf))
        intrusion_m = max(0.0, w.comfort_distance_m - nearest)
        return {
            "progress": w.progress_per_m * (self._goal_distance_m - distance_m),
            "collision": -w.collision * float(self._human_contact.any()),
            "wall_collision": -w.wall_collision * float(self._static_contact),
            "clearance": -w.clearance_per_m_s * intrusion_m * self._dt_s,
            "time": -w.time_per_s * self._dt_s,
            "goal": w.goal_bonus * float(reached),
        }

    def _info(self, clearance: np.ndarray, terms: dict[str, float]) -> dict[str, Any]:
        """Ground truth for evaluation and oracle predictors; per-person arrays padded to ``people_capacity``."""
        count, rows = self._people.num_people, self._capacity
        future = self._future_window()
        if self._all_nav17:
            truth, future_nav17 = self._joints, future
        else:
            truth = self._joints.reshape(-1, 3)[self._to_nav17]
            future_nav17 = np.take_along_axis(future, self._nav17_local[:, None, :, None], axis=2)
        goal = self._scenario.robot
        return {
            "time_s": self._time_s,
            "robot_pose": self._robot.pose,
            "robot_velocity": self._robot.velocity,
            "goal_distance_m": self._goal_distance_m,
            "goal_reached": bool(self._goal_distance_m <= goal.goal_tolerance_m),
            "num_people": count,
            "people_active": _padded(self._active, rows, False),
            "people_keypoints": _padded(truth, rows, 0.0),
            "people_future": _padded(future_nav17, rows, 0.0),
            "future_times_s": self._time_s + self._future_offsets_s,
            "people_track_ids": _padded(self._history.track_ids, rows, -1),
            "clearance_m": _padded(clearance, rows, np.inf),
            "min_clearance_m": float(clearance.min(initial=np.inf)),
            "human_contact": _padded(self._human_contact.copy(), rows, False),
            "wall_contact": self._static_contact,
            "collision": bool(self._human_contact.any() or self._static_contact),
            "reward_terms": terms,
        }

    def _future_window(self) -> np.ndarray:
        """``[P, T, J, 3]`` true joints at the next T control steps, slid by one step per env step."""
        if self._future is None or self._future_step != self._steps - 1:
            self._future = self._people.future(self._time_s, self._future_steps * self._dt_s, 1.0 / self._dt_s)
        elif self._future_steps:
            self._future[:, :-1] = self._future[:, 1:]
            self._future[:, -1] = self._state_at(self._time_s + self._future_steps * self._dt_s)[0]
        self._future_step = self._steps
        return self._future

    # --- rendering -----------------------------------------------------------------------------------------

    def render_frame(self, camera: Literal["track", "top"] = "track", detections: bool = False) -> np.ndarray:
        """An ``[H, W, 3]`` uint8 image of the current state from the tracking or the top-down camera.

        ``detections`` marks the joints of the latest sensor frame that has arrived as yellow spheres and
        shows the people's bodies translucent so that the marks inside them stay visible.
        """
        if camera not in CAMERAS:
            raise ConfigError(f"camera: expected one of {CAMERAS}, found {camera!r}")
        scene = self._scene
        if self._renderer is None:
            height, width = self._render_size
            try:
                self._renderer = mujoco.Renderer(scene.model, height, width)
            except Exception as exc:  # the GL backend's own errors vary by platform
                raise UptorSimError(
                    f"cannot create an offscreen renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {exc}; "
                    "set MUJOCO_GL=egl (or osmesa) before mujoco is imported"
                ) from exc
            self._visual_options = scene.visual_options()
            self._person_geom_set = frozenset(scene.person_geom_ids[scene.person_geom_ids >= 0].tolist())
        camera_id = scene.tracking_camera_id if camera == "track" else scene.topdown_camera_id
        self._renderer.update_scene(scene.data, camera=camera_id, scene_option=self._visual_options)
        if detections:
            _fade_geoms(self._renderer.scene, self._person_geom_set, PEOPLE_FADED_ALPHA)
            _draw_points(self._renderer.scene, self._latest_detections(), DETECTION_RADIUS_M, DETECTION_RGBA)
        return self._renderer.render()

    def _latest_detections(self) -> np.ndarray:
        """``[N, 3]`` the valid joints of the newest frame in the history (empty before any arrived)."""
        keypoints, joint_valid, _, _, filled = self._history.window()
        if not filled[-1]:
            return np.zeros((0, 3))
        return keypoints[-1][joint_valid[-1]]

    def _render_human(self) -> None:
        """Show or refresh the interactive viewer (only with render_mode="human" and a display)."""
        if self.render_mode != "human":
            return
        if self._viewer is None:
            if not _has_display():
                if not self._no_display_logged:
                    _LOG.warning("render_mode='human' needs a display; none found, so nothing is shown")
                    self._no_display_logged = True
                return
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self._scene.model, self._scene.data)
        self._viewer.sync()

    def _close_renderer(self) -> None:
        """Free the offscreen renderer and close the viewer (both are tied to one compiled model)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


# --- helpers ---------------------------------------------------------------------------------------------


def _reward_config(reward: Mapping[str, Any] | RewardConfig | None) -> RewardConfig:
    if isinstance(reward, RewardConfig):
        return reward
    try:
        return RewardConfig(**dict(reward or {}))
    except ValidationError as exc:
        problems = "; ".join(f"reward.{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ScenarioError(problems) from None


def _observation_space(people: int, history: int, joints: int) -> spaces.Dict:
    def box(low: float, high: float, shape: tuple[int, ...]) -> spaces.Box:
        return spaces.Box(low, high, shape, dtype=np.float32)

    robot_high = np.array([POSITION_BOUND_M, POSITION_BOUND_M, 1.0, 1.0, SPEED_BOUND, SPEED_BOUND], dtype=np.float32)
    return spaces.Dict(
        {
            "robot": spaces.Box(-robot_high, robot_high, dtype=np.float32),
            "goal": box(-2 * POSITION_BOUND_M, 2 * POSITION_BOUND_M, (2,)),
            "keypoints": box(-POSITION_BOUND_M, POSITION_BOUND_M, (people, history, joints, 3)),
            "joint_valid": spaces.MultiBinary((people, history, joints)),
            "frame_valid": spaces.MultiBinary((people, history)),
            "ages_s": box(0.0, AGE_BOUND_S, (people, history)),
            "track_ids": spaces.Box(-1, np.iinfo(np.int32).max, (people,), dtype=np.int64),
        }
    )


def _footprint_height_m(scene: Scene) -> float:
    """Top of the robot's footprint-wide cylinders (chassis, bumper) above the floor, from the compiled model."""
    model, ids = scene.model, scene.robot_geom_ids
    wide = (model.geom_type[ids] == mujoco.mjtGeom.mjGEOM_CYLINDER) & (model.geom_size[ids, 0] >= FOOTPRINT_RADIUS_M)
    if not wide.any():
        raise UptorSimError(f"the robot has no cylinder of the footprint radius {FOOTPRINT_RADIUS_M} m")
    return float((model.geom_pos[ids, 2] + model.geom_size[ids, 1])[wide].max())


def _nav17_index(people: People) -> np.ndarray:
    """``[P, 17]`` flat joint rows (into ``joints.reshape(-1, 3)``) of every person's nav17 joints."""
    width = people.joint_mask.shape[1]
    rows = [joint_map(skeleton, "nav17") + p * width for p, skeleton in enumerate(people.skeletons)]
    return np.asarray(rows, dtype=np.int64).reshape(people.num_people, NAV17_JOINTS)


def _nearest_tracks(
    keypoints: np.ndarray, joint_valid: np.ndarray, frame_valid: np.ndarray, robot_xy_m: np.ndarray
) -> np.ndarray:
    """Indices of the people seen in the history window, nearest to the robot first (by their latest view)."""
    seen = np.logical_or.reduce(frame_valid, axis=0)
    count = int(np.count_nonzero(seen))
    if count == 0:
        return np.zeros(0, dtype=np.int64)
    latest = frame_valid.shape[0] - 1 - frame_valid[::-1].argmax(axis=0)
    people = np.arange(frame_valid.shape[1])
    joints, valid = keypoints[latest, people, :, :2], joint_valid[latest, people]
    total = np.add.reduce(joints * valid[..., None], axis=1)
    centre = total / np.maximum(np.add.reduce(valid, axis=1), 1)[:, None]
    offset = centre - robot_xy_m
    distance = np.where(seen, np.hypot(offset[:, 0], offset[:, 1]), np.inf)
    return distance.argsort(kind="stable")[:count]


def _padded(values: np.ndarray, rows: int, fill: float | bool | int) -> np.ndarray:
    """``values`` with its first axis padded to ``rows`` with ``fill``."""
    out = np.empty((rows, *values.shape[1:]), dtype=values.dtype)
    out[: values.shape[0]] = values
    out[values.shape[0] :] = fill
    return out


def _draw_points(scene: mujoco.MjvScene, points_m: np.ndarray, radius_m: float, rgba: np.ndarray) -> None:
    """Add one sphere per point to a visual scene, as many as it has room for (rendering only)."""
    size, rotation = np.array([radius_m, 0.0, 0.0]), np.eye(3).ravel()
    for point in points_m[: max(0, scene.maxgeom - scene.ngeom)]:
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, point, rotation, rgba)
        scene.ngeom += 1


def _fade_geoms(scene: mujoco.MjvScene, geom_ids: frozenset[int], alpha: float) -> None:
    """Make the visual copies of the given model geoms translucent (rendering only)."""
    for index in range(scene.ngeom):
        geom = scene.geoms[index]
        if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid in geom_ids:
            geom.rgba[3] = alpha


def _has_display() -> bool:
    """Whether an interactive window can open here."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True

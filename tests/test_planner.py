"""The human-aware controller on synthetic inputs: rollouts, fields, histories, forecasters and decisions."""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from uptor_sim.control.planner import (
    PLANNER_VARIANTS,
    CostToGo,
    HumanAwareController,
    OracleForecaster,
    PeopleForecast,
    PlannerConfig,
    PredictorForecaster,
    StaticMap,
    make_forecaster,
    observation_history,
    planner_config,
    resample_poses,
)
from uptor_sim.control.tracks import TrackMemory
from uptor_sim.control.visibility import VisibilityMap
from uptor_sim.errors import ScenarioError, UptorSimError
from uptor_sim.forecast.predictor import ConstantVelocityPredictor, Forecast, History, ZeroVelocityPredictor
from uptor_sim.geometry import NAV17_RADII_M, body_capsules, clearance
from uptor_sim.sim.robot import DiffDriveController
from uptor_sim.sim.scenario import RobotConfig
from uptor_sim.sim.sensor import SensorConfig

DT_S = 0.1
HEIGHT = (0.0, 0.35)
# a person standing upright facing +x, nav17 joint order, pelvis at the origin's floor point
STANDING = np.array(
    [
        [0.0, 0.0, 0.95], [0.0, -0.1, 0.9], [0.02, -0.1, 0.5], [0.0, -0.1, 0.08],
        [0.0, 0.1, 0.9], [0.02, 0.1, 0.5], [0.0, 0.1, 0.08], [0.0, 0.0, 1.15],
        [0.0, 0.0, 1.35], [0.0, 0.0, 1.5], [0.02, 0.0, 1.65], [0.0, 0.2, 1.45],
        [0.0, 0.25, 1.2], [0.05, 0.25, 0.95], [0.0, -0.2, 1.45], [0.0, -0.25, 1.2], [0.05, -0.25, 0.95],
    ],
    dtype=np.float32,
)  # fmt: skip


def _robot(**limits: float) -> RobotConfig:
    return RobotConfig(start={"x": -4.0, "y": 0.0}, goal={"x": 4.0, "y": 0.0}, **limits)


class _Scripted:
    """A forecaster that knows where people are at every time: ``paths(t_s) -> [P, J, 3]``."""

    name = "scripted"

    def __init__(self, paths: Any) -> None:
        self.paths = paths

    def forecast(
        self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None, now_s: float, times_s: np.ndarray
    ) -> PeopleForecast:
        bodies = np.stack([self.paths(t) for t in times_s], axis=1).astype(np.float32)  # [P, Q, J, 3]
        return PeopleForecast(np.arange(len(bodies)), times_s, bodies, np.ones(len(bodies), bool))


def _observation(pose: np.ndarray, velocity: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    dx, dy = goal - pose[:2]
    robot = np.array([pose[0], pose[1], c, s, *velocity], dtype=np.float32)
    return {"robot": robot, "goal": np.array([c * dx + s * dy, -s * dx + c * dy], dtype=np.float32)}


def _drive(controller: HumanAwareController, paths: Any, seconds: float) -> tuple[np.ndarray, list[float], bool]:
    """Run the controller on an ideal unicycle under the env's limiter; returns the path, clearances, arrival."""
    robot = controller.robot
    limiter = DiffDriveController.from_config(robot)
    pose = np.array([robot.start.x, robot.start.y, robot.start.yaw_rad])
    goal = np.array([robot.goal.x, robot.goal.y])
    path, clearances = [pose[:2].copy()], []
    for step in range(round(seconds / DT_S)):
        action = controller.act(_observation(pose, np.array([limiter.v_mps, limiter.omega_radps]), goal))
        v = action[0] * (robot.max_speed_mps if action[0] >= 0 else robot.max_reverse_speed_mps)
        v, w = limiter.limit(v, action[1] * robot.max_angular_speed_radps, DT_S)
        mid = pose[2] + 0.5 * w * DT_S
        pose = pose + np.array([v * math.cos(mid), v * math.sin(mid), w]) * DT_S
        path.append(pose[:2].copy())
        people = body_capsules(paths((step + 1) * DT_S), NAV17_RADII_M)
        clearances.append(float(clearance(pose[:2], 0.35, people, height_range_m=HEIGHT)))
        if np.hypot(*(goal - pose[:2])) <= robot.goal_tolerance_m:
            return np.array(path), clearances, True
    return np.array(path), clearances, False


def _controller(paths: Any, **config: Any) -> HumanAwareController:
    return HumanAwareController(_robot(), _Scripted(paths), StaticMap((6.0, 4.0)), DT_S, PlannerConfig(**config))


def test_rollouts_replay_the_env_command_limiter() -> None:
    robot = _robot(max_linear_accel_mps2=0.8, max_angular_accel_radps2=2.0)
    controller = HumanAwareController(robot, _Scripted(lambda t: np.zeros((0, 17, 3))), StaticMap((6, 6)), DT_S)
    controller.command = np.array([0.3, -0.4])
    xy, heading, commands = controller._rollouts(np.zeros(2), 0.5)
    for index in [0, 7, len(controller.candidates) // 2, len(controller.candidates) - 1]:
        target_v, target_w, switch = controller.candidates[index]
        limiter = DiffDriveController.from_config(robot)
        limiter.v_mps, limiter.omega_radps = 0.3, -0.4
        expected = [limiter.limit(target_v, target_w if k < switch else 0.0, DT_S) for k in range(controller.steps)]
        assert np.allclose(commands[index], expected)
        pose = np.array([0.0, 0.0, 0.5])
        for v, w in expected:
            mid = pose[2] + 0.5 * w * DT_S
            pose = pose + np.array([v * math.cos(mid), v * math.sin(mid), w]) * DT_S
        assert np.allclose(xy[index, -1], pose[:2]) and math.isclose(heading[index, -1], pose[2])
    assert np.all(np.abs(np.diff(commands[..., 0], axis=1)) <= 0.8 * DT_S + 1e-9)
    assert np.all(np.abs(commands[..., 0]) <= robot.max_speed_mps + 1e-9)


def test_reaches_the_goal_in_an_empty_room() -> None:
    path, _, arrived = _drive(_controller(lambda t: np.zeros((0, 17, 3))), lambda t: np.zeros((0, 17, 3)), 15.0)
    assert arrived
    assert np.abs(path[:, 1]).max() < 0.05  # straight there


def test_goes_around_a_person_standing_in_the_way() -> None:
    def standing(t: float) -> np.ndarray:
        return (STANDING + np.array([0.0, 0.05, 0.0]))[None]

    path, clearances, arrived = _drive(_controller(standing), standing, 20.0)
    assert arrived
    assert min(clearances) > 0.3
    assert np.abs(path[:, 1]).max() > 0.5  # it left its straight line to do so


def test_lets_a_crossing_walker_pass_when_it_knows_their_path() -> None:
    def crossing(t: float) -> np.ndarray:  # crosses the robot's line at x = 0.5 at t = 4.5 s, 1.2 m/s
        return (STANDING + np.array([0.5, 1.2 * (4.5 - t), 0.0]))[None]

    _, clearances, arrived = _drive(_controller(crossing), crossing, 20.0)
    assert arrived
    assert min(clearances) > 0.3


def test_no_feasible_command_falls_back_to_the_least_violating() -> None:
    inside = (STANDING + np.array([-4.0 + 0.3, 0.0, 0.0]))[None]  # a person overlapping the robot at its start
    controller = _controller(lambda t: inside)
    action = controller.act(_observation(np.array([-4.0, 0.0, 0.0]), np.zeros(2), np.array([4.0, 0.0])))
    assert not controller.last.feasible
    assert np.all(np.abs(action) <= 1.0)
    # backing off is the least violating: the person is ahead
    assert controller.last.command[0] <= 0.0


def test_hard_margin_holds_whenever_a_command_is_feasible() -> None:
    def walker(t: float) -> np.ndarray:  # head-on, slightly to the side
        return (STANDING + np.array([2.0 - 1.0 * t, 0.3, 0.0]))[None]

    controller = _controller(walker)
    action = controller.act(_observation(np.array([-0.5, 0.0, 0.0]), np.array([1.0, 0.0]), np.array([4.0, 0.0])))
    assert controller.last.feasible
    assert controller.last.min_forecast_clearance_m >= controller.config.hard_margin_m
    assert np.isfinite(action).all() and controller.last.compute_s > 0.0


def test_cost_to_go_is_euclidean_in_the_open_and_detours_around_walls() -> None:
    field = CostToGo(StaticMap((5.0, 4.0)), np.array([3.0, 0.0]), 0.35, 0.1)
    points = np.array([[-3.0, 0.0], [-2.0, 2.0], [0.0, -3.0], [2.5, 0.5]])
    euclid = np.hypot(*(points - [3.0, 0.0]).T)
    assert np.allclose(field(points), euclid, rtol=0.04, atol=0.05)
    # a wall across the room at x = 0 with a door at y in [2, 3]: the way round goes through the door
    wall = StaticMap((5.0, 4.0), box_centres_m=np.array([[0.0, -1.0]]), box_yaws_rad=np.zeros(1),
                     box_half_extents_m=np.array([[0.1, 3.0]]))  # fmt: skip
    detour = CostToGo(wall, np.array([3.0, 0.0]), 0.35, 0.1)
    door = np.array([0.0, 2.5])
    expected = np.hypot(*(door - [-3.0, 0.0])) + np.hypot(*(door - [3.0, 0.0]))
    assert detour(np.array([-3.0, 0.0])) == pytest.approx(expected, rel=0.06)
    heading = float(detour.descent_heading(np.array([-3.0, 0.0])))
    assert 0.3 < heading < 1.2  # towards the door, up and right


def test_observation_history_times_validity_and_filled_joints() -> None:
    k, h, j = 3, 5, 17
    keypoints = np.zeros((k, h, j, 3), np.float32)
    walk = STANDING[None] + np.arange(h)[:, None, None] * np.array([0.1, 0.0, 0.0], np.float32)
    keypoints[0] = walk
    joint_valid = np.zeros((k, h, j), np.int8)
    joint_valid[0] = 1
    joint_valid[0, 3, 13] = 0  # the left wrist is missing from frame 3
    frame_valid = np.zeros((k, h), np.int8)
    frame_valid[0, 1:] = 1
    frame_valid[0, 2] = 0  # a dropped frame
    ages = np.zeros((k, h), np.float32)
    ages[:, 1:] = [0.4, 0.3, 0.2, 0.1]  # slot 0 has not been filled yet
    observation = {
        "keypoints": np.where(joint_valid[..., None] > 0, keypoints, 0.0),
        "joint_valid": joint_valid,
        "frame_valid": frame_valid,
        "ages_s": ages,
        "track_ids": np.array([7, -1, -1]),
    }
    history, ids = observation_history(observation, now_s=10.0)
    assert list(ids) == [7] and history.num_people == 1
    assert np.allclose(history.timestamps[0, 1:], [9.6, 9.7, 9.8, 9.9])
    assert np.all(np.diff(history.timestamps[0]) > 0)
    assert list(history.valid[0]) == [False, True, False, True, True]
    assert np.allclose(history.keypoints[0, 3, 13], walk[3, 13], atol=1e-5)  # pelvis plus the neighbours' offset
    assert np.all(history.keypoints[0, [0, 2]] == 0.0)


def test_resample_poses_interpolates_and_extrapolates() -> None:
    times = np.array([[0.0, 1.0, 2.0]])
    poses = np.array([0.0, 1.0, 3.0])[None, :, None, None] * np.ones((1, 3, 2, 3))
    query = np.array([-1.0, 0.5, 1.5, 3.0])
    moving = resample_poses(times, poses, query, extrapolate=True)[0, :, 0, 0]
    held = resample_poses(times, poses, query, extrapolate=False)[0, :, 0, 0]
    assert np.allclose(moving, [0.0, 0.5, 2.0, 5.0])
    assert np.allclose(held, [0.0, 0.5, 2.0, 3.0])


def _walker_observation(latency_s: float) -> dict[str, np.ndarray]:
    """One person walking +x at 1 m/s, seen at 10 Hz with ``latency_s``; the newest frame is from now - latency."""
    h = 10
    ages = latency_s + (h - 1 - np.arange(h)) * 0.1
    capture_times = 5.0 - ages
    keypoints = STANDING[None] + (capture_times[:, None, None] * np.array([1.0, 0.0, 0.0]))
    return {
        "keypoints": keypoints[None].astype(np.float32),
        "joint_valid": np.ones((1, h, 17), np.int8),
        "frame_valid": np.ones((1, h), np.int8),
        "ages_s": ages[None].astype(np.float32),
        "track_ids": np.array([0]),
    }


def test_predictor_forecaster_puts_forecasts_on_the_plan_clock() -> None:
    forecaster = PredictorForecaster(ConstantVelocityPredictor(), "constant_velocity")
    times = 5.0 + np.arange(21) * DT_S
    forecast = forecaster.forecast(_walker_observation(0.12), None, 5.0, times)
    # latency is made up for: the forecast pelvis at plan time t is where the walker is at t
    assert np.allclose(forecast.keypoints[0, :, 0, 0], times, atol=1e-4)
    frozen = PredictorForecaster(ZeroVelocityPredictor(), "none").forecast(_walker_observation(0.12), None, 5.0, times)
    assert np.allclose(frozen.keypoints[0, :, 0, 0], 5.0 - 0.12, atol=1e-4)


def test_make_forecaster_names_and_user_predictors() -> None:
    assert make_forecaster("none").name == "none"
    assert isinstance(make_forecaster("oracle"), OracleForecaster) and make_forecaster("oracle").name == "oracle"
    assert isinstance(make_forecaster("constant_velocity").predictor, ConstantVelocityPredictor)

    class Ahead:
        """Predicts everyone one metre ahead in x, whatever the horizon."""

        def predict(self, history: History, horizon_s: float) -> Forecast:
            times = history.now_s[:, None] + np.arange(1, 21) * 0.1
            last = history.keypoints[:, -1:] + np.array([1.0, 0.0, 0.0], np.float32)
            return Forecast(np.repeat(last, 20, axis=1), times, np.ones(history.num_people, bool))

    user = make_forecaster(Ahead())
    forecast = user.forecast(_walker_observation(0.0), None, 5.0, 5.0 + np.arange(21) * DT_S)
    assert np.allclose(forecast.keypoints[0, 5:, 0, 0], 5.0 + 1.0, atol=1e-4)
    with pytest.raises(UptorSimError, match="predict"):
        make_forecaster(object())
    with pytest.raises(UptorSimError, match="expected one of none, constant_velocity, uptor, oracle"):
        make_forecaster("constant_acceleration")


def _oracle_info() -> dict[str, np.ndarray]:
    """Two people tracked (ids 4 and 9) and one never tracked, walking +x at 1 m/s from ``time_s`` 12."""
    future = STANDING[None, None] + np.arange(1, 21)[None, :, None, None] * np.array([0.1, 0, 0], np.float32)
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, -3.0, 0.0]], np.float32)
    return {
        "time_s": 12.0,
        "people_track_ids": np.array([4, -1, 9]),
        "people_active": np.array([True, True, True]),
        "people_keypoints": STANDING[None] + offsets[:, None],
        "people_future": future + offsets[:, None, None],
        "future_times_s": 12.0 + np.arange(1, 21) * 0.1,
    }


def test_oracle_reads_the_true_future_of_the_people_the_observation_holds() -> None:
    info = _oracle_info()
    observation = {"track_ids": np.array([4, 9, -1]), "frame_valid": np.array([[0, 1], [0, 0], [0, 0]], np.int8)}
    forecast = OracleForecaster().forecast(observation, info, 1.0, 1.0 + np.arange(21) * 0.1)
    assert list(forecast.track_ids) == [4]  # 9 is tracked but not in the observation, the third never tracked
    assert np.allclose(forecast.keypoints[0, :, 0, 0], np.arange(21) * 0.1, atol=1e-6)
    assert np.all(forecast.radius_m == 0.0)  # the truth has no spread
    privileged = make_forecaster("oracle_privileged")
    assert privileged.name == "oracle_privileged"
    assert list(privileged.forecast(observation, info, 1.0, 1.0 + np.arange(21) * 0.1).track_ids) == [4, 9]
    with pytest.raises(UptorSimError, match="info"):
        OracleForecaster().forecast(observation, None, 0.0, np.zeros(3))


def test_planner_variants_switch_one_option_each() -> None:
    full = planner_config("sampling")
    assert full == PlannerConfig()
    options = ("lost_tracks", "visibility", "hold_still", "forecast_spread", "joint_validity")
    for name in PLANNER_VARIANTS:
        changed = {k for k in options if getattr(planner_config(name), k) != getattr(full, k)}
        assert len(changed) == (0 if name == "sampling" else len(options) - 1 if name == "sampling-legacy" else 1)
    with pytest.raises(ScenarioError, match="sampling-no-memory"):
        planner_config("samplng")


def _lost_forecast(times_s: np.ndarray, track: int) -> PeopleForecast:
    bodies = np.broadcast_to(STANDING, (1, len(times_s), 17, 3)).copy()
    return PeopleForecast(np.array([track]), times_s, bodies, np.ones(1, bool), np.full((1, len(times_s), 17), 0.1))


def test_track_memory_grows_a_lost_persons_radius_and_forgets_them() -> None:
    memory = TrackMemory(memory_s=3.0, growth_mps=0.5, max_extra_m=1.0)
    grid = np.arange(21) * DT_S
    memory.update(_lost_forecast(grid, 7), 0.0)
    later = memory.update(PeopleForecast.empty(1.0 + grid).with_radius(np.zeros((0, 21, 17))), 1.0)
    assert list(later.track_ids) == [7] and not later.fresh[0]
    # the base radius (held at the end of the old forecast) plus 0.5 m/s since last seen, capped at 1 m
    assert np.allclose(later.radius_m[0, :, 0], 0.1 + np.minimum(0.5 * (1.0 + grid), 1.0), atol=1e-6)
    empty = PeopleForecast.empty(3.5 + grid).with_radius(np.zeros((0, 21, 17)))
    assert len(memory.update(empty, 3.5).track_ids) == 0  # past memory_s
    memory.update(_lost_forecast(grid, 8), 0.0)
    kept = memory.update(empty, 1.0, seen_empty=lambda xy, r: np.zeros(len(xy), bool))
    assert list(kept.track_ids) == [8]
    gone = memory.update(empty, 1.1, seen_empty=lambda xy, r: np.ones(len(xy), bool))
    assert len(gone.track_ids) == 0 and len(memory.update(empty, 1.2).track_ids) == 0


def test_controller_keeps_a_lost_person_in_the_plan_only_with_lost_tracks() -> None:
    class Vanishing(_Scripted):
        """A person standing beside the robot's line, in the forecast for the first half second only."""

        def forecast(self, observation: Any, info: Any, now_s: float, times_s: np.ndarray) -> PeopleForecast:
            return super().forecast(observation, info, now_s, times_s) if now_s < 0.5 else PeopleForecast.empty(times_s)

    for lost, expected in ((True, 1), (False, 0)):
        forecaster = Vanishing(lambda t: (STANDING + np.array([2.0, 1.5, 0.0]))[None])
        config = PlannerConfig(lost_tracks=lost, track_memory_s=1.5)
        controller = HumanAwareController(_robot(), forecaster, StaticMap((6.0, 4.0)), DT_S, config)
        for step in range(30):
            controller.clock_s = step * DT_S
            controller.act(_observation(np.array([-4.0, 0.0, 0.0]), np.zeros(2), np.array([4.0, 0.0])))
        carried = controller.last.forecast
        assert len(carried.track_ids) == expected
        if lost:  # 2.9 s after last seen: the growth is capped at 1 m, over the fixed inflation's zero spread
            assert not carried.fresh[0] and np.allclose(carried.radius_m[0], 1.0)


def test_visibility_map_sees_the_field_of_view_but_not_behind_walls_or_people() -> None:
    wall = StaticMap((6.0, 6.0), box_centres_m=np.array([[2.0, 1.5]]), box_yaws_rad=np.zeros(1),
                     box_half_extents_m=np.array([[0.1, 0.5]]))  # fmt: skip
    sensor = SensorConfig(fov_deg=90.0, range_m=5.0, mount={"height_m": 1.0, "forward_m": 0.0})
    vis = VisibilityMap(wall, sensor, 0.2)
    vis.observe(np.zeros(2), 0.0, 1.0, np.array([[2.0, -1.0]]), 0.35)
    seen = vis.last_seen_s >= 1.0

    def at(x: float, y: float) -> bool:
        return bool(vis.lookup(seen, np.array([x, y])))

    assert at(1.5, 0.0) and at(4.0, 0.0) and at(1.0, 0.8)  # ahead, within range and the 45-degree half view
    assert not at(-1.0, 0.0) and not at(1.0, 2.0) and not at(5.6, 0.0)  # behind, outside the view, out of range
    assert not at(3.0, 1.9)  # in the wall's shadow
    assert at(1.6, -0.8) and not at(3.0, -1.5)  # the person is seen, what is behind them is not
    assert at(0.0, 0.2)  # the robot's own footprint
    near = vis.near_unseen(1.0, 0.5, 0.5)
    assert bool(vis.lookup(near, np.array([2.6, 1.5]))) and not bool(vis.lookup(near, np.array([3.0, 0.0])))
    hidden = vis.near_unseen(1.0, 0.5, 0.5, within_view=True)  # only what is hidden inside the view counts
    assert bool(vis.lookup(hidden, np.array([2.6, 1.5]))) and not bool(vis.lookup(hidden, np.array([-1.0, 0.0])))
    assert bool(vis.lookup(near, np.array([-1.0, 0.0])))
    assert np.all(vis.seen_empty(np.array([[3.0, 0.0], [3.0, 1.9]]), np.array([0.3, 0.3]), 1.0, np.zeros((0, 2)))
                  == [True, False])  # fmt: skip


def test_speed_is_capped_before_unseen_space_beside_the_path() -> None:
    # two boxes either side of the robot's line, 0.5 m ahead: what lies behind them is hidden from the sensor
    boxes = StaticMap((6.0, 4.0), box_centres_m=np.array([[-2.4, -0.7], [-2.4, 0.7]]), box_yaws_rad=np.zeros(2),
                      box_half_extents_m=np.full((2, 2), 0.3))  # fmt: skip
    sensor = SensorConfig(fov_deg=360.0, range_m=8.0)  # sees all around, so only the boxes' shadows are unseen
    speeds = {}
    for static_map in (boxes, StaticMap((6.0, 4.0))):
        for visibility in (True, False):
            config = PlannerConfig(visibility=visibility, unseen_margin_m=0.4)
            controller = HumanAwareController(
                _robot(), _Scripted(lambda t: np.zeros((0, 17, 3))), static_map, DT_S, config, sensor
            )
            controller.command = np.array([1.0, 0.0])
            controller.act(_observation(np.array([-2.9, 0.0, 0.0]), np.array([1.0, 0.0]), np.array([4.0, 0.0])))
            speeds[static_map is boxes, visibility] = float(controller.last.command[0])
            assert controller.last.unseen_capped == (visibility and static_map is boxes)
    # at 1 m/s and 1 m/s^2 the robot needs 0.6 m to stop: it brakes in front of the gap, only with visibility
    assert speeds[True, True] < 1.0 and speeds[True, False] == speeds[False, True] == 1.0


class _Ahead:
    """Predicts every person one metre further along +x than their last frame, with a 0.2 m radius90."""

    def predict(self, history: History, horizon_s: float) -> Any:
        times = history.now_s[:, None] + np.arange(1, 21) * 0.1
        last = history.keypoints[:, -1:] + np.array([1.0, 0.0, 0.0], np.float32)
        forecast = Forecast(np.repeat(last, 20, axis=1), times, np.ones(history.num_people, bool))
        object.__setattr__(forecast, "radius90", np.full((history.num_people, 20, 17), 0.2, np.float32))
        return forecast


def _standing_observation(noise_m: float) -> dict[str, np.ndarray]:
    """One person standing at x = 2 seen for 1 s at 10 Hz, with per-axis noise."""
    observation = _walker_observation(0.0)
    noise = np.random.default_rng(0).normal(0.0, noise_m, observation["keypoints"].shape).astype(np.float32)
    observation["keypoints"] = (STANDING + np.array([2.0, 0.0, 0.0], np.float32))[None, None] + noise
    return observation


def test_people_seen_standing_are_held_still_and_walkers_are_not() -> None:
    times = 5.0 + np.arange(21) * DT_S
    held = PredictorForecaster(_Ahead(), "ahead").configured(PlannerConfig(hold_still=True))
    free = PredictorForecaster(_Ahead(), "ahead").configured(PlannerConfig(hold_still=False))
    standing = held.forecast(_standing_observation(0.03), None, 5.0, times)
    assert standing.still[0] and np.abs(standing.keypoints[0, :, 0, 0] - 2.0).max() < 0.1
    assert not free.forecast(_standing_observation(0.03), None, 5.0, times).still[0]
    walking = held.forecast(_walker_observation(0.0), None, 5.0, times)  # 1 m/s
    assert not walking.still[0] and walking.keypoints[0, -1, 0, 0] > 5.0


def test_the_forecasts_own_spread_inflates_the_bodies() -> None:
    times = 5.0 + np.arange(21) * DT_S
    forecast = PredictorForecaster(_Ahead(), "ahead").forecast(_walker_observation(0.0), None, 5.0, times)
    assert forecast.radius_m.shape == (1, 21, 17) and np.allclose(forecast.radius_m[0, 2:], 0.2)

    class Bare:
        """A predictor whose forecasts carry no spread (held still)."""

        def predict(self, history: History, horizon_s: float) -> Any:
            times = history.now_s[:, None] + np.arange(1, 21) * 0.1
            keypoints = np.repeat(history.keypoints[:, -1:], 20, axis=1)
            return SimpleNamespace(keypoints=keypoints, timestamps=times, defined=np.ones(history.num_people, bool))

    no_spread = PredictorForecaster(Bare(), "bare").forecast(_walker_observation(0.0), None, 5.0, times)
    assert no_spread.radius_m is None  # the controller falls back to its fixed inflation
    walker = (STANDING + np.array([0.0, 1.0, 0.0]))[None]
    controller = _controller(lambda t: walker)
    body = np.broadcast_to(walker, (1, controller.steps, 17, 3))
    xy, _, _ = controller._rollouts(np.zeros(2), 0.0)
    bare = controller._people_clearance(xy, body, np.zeros((1, controller.steps, 17)))
    grown = controller._people_clearance(xy, body, np.full((1, controller.steps, 17), 0.2))
    close = bare < 1.0  # measured bone by bone (farther, by the enclosing circle), so every bone grew by 0.2 m
    assert close.sum() > 100 and np.allclose((bare - grown)[close], 0.2, atol=1e-6)


def test_history_with_the_sensors_per_joint_validity() -> None:
    observation = _walker_observation(0.0)
    observation["joint_valid"][0, 4, 13] = 0
    observation["keypoints"][0, 4, 13] = 0.0
    history, _ = observation_history(observation, 5.0, fill_joints=False)
    assert history.valid.shape == (1, 10, 17) and not history.valid[0, 4, 13] and history.valid.sum() == 169
    assert np.all(history.keypoints[0, 4, 13] == 0.0)
    filled, _ = observation_history(observation, 5.0)
    assert filled.valid.shape == (1, 10) and filled.valid.all() and np.all(filled.keypoints[0, 4, 13] != 0.0)

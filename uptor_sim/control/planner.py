"""A sampling-based human-aware controller: roll out (v, omega) commands against forecast human bodies.

Every control step the controller

1. turns the observation into a :class:`~uptor_sim.forecast.predictor.History` of the tracked people
   (world frame; timestamps from the frames' ages; joints missing from a detected frame filled from the
   nearest frames' offsets to the pelvis, or the sensor's per-joint validity as it is) and asks its
   forecaster for their bodies and spread over the horizon, resampled onto the plan's time grid
   ``now + k * dt``; people seen standing are held still, people out of sight come from the track
   memory (:mod:`uptor_sim.control.tracks`) with a radius that grows while unseen, and the visibility
   map (:mod:`uptor_sim.control.visibility`) records what the sensor sees;
2. rolls out a grid of target commands (v, omega) through the robot's own command limiter (the unicycle
   model with the scenario's speed and acceleration limits), vectorised over candidates and time;
3. measures each rollout's clearance to every bone capsule (grown by its spread) of every forecast
   person at every step, vectorised over candidates x time x people x bones (people far from a rollout
   are bounded cheaply and skipped);
4. rejects candidates that come within ``hard_margin_m`` of a forecast body (or touch a wall) and those
   too fast to stop before space hidden from the sensor, scores the rest by progress along a cost-to-go
   field around the static obstacles, heading, clearance, personal space, static obstacles and
   smoothness, and sends the cheapest; if none is feasible, the least violating one (which may be to
   stop or back off).

Forecasters: ``none`` (people frozen where last seen), ``constant_velocity``, ``uptor`` (the shipped
checkpoint), ``oracle`` (the true future of the people the observation holds, from the environment's
``info``), ``oracle_privileged`` (the true future of everyone ever tracked), a checkpoint path, or any
object with ``predict(history, horizon_s)``. :data:`PLANNER_VARIANTS` names the controller's ablations.
``docs/control.md`` has the details.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from uptor_sim.control.tracks import PeopleForecast, TrackMemory, resample_poses
from uptor_sim.control.visibility import VisibilityMap
from uptor_sim.errors import ScenarioError, UptorSimError
from uptor_sim.forecast.predictor import History, Predictor, interpolate_gaps
from uptor_sim.geometry import (
    NAV17_RADII_M,
    disk_box_distance,
    disk_circle_distance,
    disk_interior_distance,
    vertical_segment_distance,
)
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M, ROBOT_HEIGHT_M
from uptor_sim.skeletons import get_skeleton

if TYPE_CHECKING:
    from uptor_sim.sim.scenario import Arena, RobotConfig, Scenario
    from uptor_sim.sim.sensor import SensorConfig

__all__ = [
    "PLANNER_VARIANTS",
    "PREDICTOR_NAMES",
    "CostToGo",
    "Forecaster",
    "HumanAwareController",
    "OracleForecaster",
    "PeopleForecast",
    "PlanStep",
    "PlannerConfig",
    "PredictorForecaster",
    "StaticMap",
    "make_forecaster",
    "observation_history",
    "planner_config",
    "resample_poses",
    "root_speed_mps",
]

PREDICTOR_NAMES = ("none", "constant_velocity", "uptor", "oracle", "oracle_privileged")
NAV17 = get_skeleton("nav17")
NAV17_EDGES = np.asarray(NAV17.edges, dtype=np.int64)
_UNSEEN_SPACING_S = 0.1  # time step given to history slots no frame has reached yet (they are invalid)


class PlannerConfig(BaseModel):
    """Settings of :class:`HumanAwareController`; costs are dimensionless and weighted by the ``w_`` fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    horizon_s: float = Field(2.0, gt=0, description="how far ahead rollouts and forecasts reach")
    num_speeds: int = Field(6, ge=2, description="forward target speeds from 0 to the maximum (plus one reverse)")
    num_turn_rates: int = Field(15, ge=3, description="target turn rates from -max to +max (odd keeps 0)")
    straighten_after_s: tuple[float, ...] = Field((0.6, 1.2), description="turns that straighten after these")
    robot_radius_m: float = Field(FOOTPRINT_RADIUS_M, gt=0, description="footprint radius of the robot's body")
    robot_height_range_m: tuple[float, float] = Field((0.0, ROBOT_HEIGHT_M), description="the body's extent in z")
    personal_space_m: float = Field(0.5, ge=0, description="clearance the robot wants to leave every person")
    hard_margin_m: float = Field(0.1, ge=0, description="forecast clearance below which a rollout is rejected")
    static_margin_m: float = Field(0.15, ge=0, description="distance to walls and obstacles below which cost grows")
    static_hard_margin_m: float = Field(0.02, ge=0, description="distance to walls that rejects a rollout")
    influence_m: float = Field(1.5, gt=0, description="people farther than this from a rollout add no cost")
    forecast_inflation_mps: float = Field(
        0.15, ge=0, description="without a forecast spread: bodies grow by this much per second ahead"
    )
    clearance_scale_m: float = Field(0.4, gt=0, description="length scale of the exponential clearance cost")
    time_decay_s: float = Field(1.5, gt=0, description="costs at time t weigh exp(-t / time_decay_s)")
    w_progress: float = Field(4.0, ge=0, description="progress along the cost-to-go field, per horizon at speed")
    w_heading: float = Field(1.0, ge=0, description="heading away from the cost-to-go descent at the end")
    w_clearance: float = Field(1.0, ge=0, description="exp(-clearance / scale), integrated over time per person")
    w_personal_space: float = Field(50.0, ge=0, description="squared intrusion into personal space, integrated")
    w_static: float = Field(4.0, ge=0, description="squared intrusion into the static margin, integrated")
    w_smooth: float = Field(0.2, ge=0, description="squared change of the command, normalised by the limits")
    w_reverse: float = Field(2.0, ge=0, description="driving backwards, per unit of the reverse speed limit")
    track_memory_s: float = Field(
        1.5, ge=0, description="without lost_tracks: how long a person out of sight keeps their forecast"
    )
    lost_tracks: bool = Field(True, description="keep people out of sight in the plan, their radius growing")
    lost_memory_s: float = Field(8.0, ge=0, description="with lost_tracks: longest an unseen person stays planned")
    lost_growth_mps: float = Field(0.5, ge=0, description="growth of an unseen person's radius per second unseen")
    lost_max_extra_m: float = Field(1.0, ge=0, description="cap on that growth")
    visibility: bool = Field(True, description="cap speed so the robot can stop before space it has not seen")
    visibility_resolution_m: float = Field(0.2, gt=0, description="cell size of the visibility grid")
    visibility_memory_s: float = Field(1.0, gt=0, description="how long a cell once in view counts as seen")
    unseen_margin_m: float = Field(0.2, ge=0, description="unseen space this close to the robot's body counts")
    unseen_min_speed_mps: float = Field(0.3, ge=0, description="the cap never goes below this creeping speed")
    hold_still: bool = Field(True, description="people whose root barely moved over the history are held still")
    still_speed_mps: float = Field(0.3, ge=0, description="root speed over still_window_s below which one stands")
    still_window_s: float = Field(0.6, gt=0, description="history span over which that speed is measured")
    forecast_spread: bool = Field(True, description="inflate bodies by the forecast's radius90, where it has one")
    spread_scale: float = Field(1.0, ge=0, description="factor on radius90 before it inflates the bodies")
    spread_max_m: float = Field(0.5, ge=0, description="largest inflation a forecast's spread gives a joint")
    joint_validity: bool = Field(
        False, description="hand the forecaster the sensor's per-joint validity instead of filling missing joints"
    )
    grid_resolution_m: float = Field(0.1, gt=0, description="cell size of the static cost-to-go field")
    window_half_width_m: float = Field(3.0, gt=0, description="half width of the field re-solved with people")
    window_resolution_m: float = Field(0.2, gt=0, description="cell size of that window")
    window_forecast_s: tuple[float, ...] = Field((0.0,), description="forecast times whose bodies block it")
    window_inflation_m: float = Field(0.3, ge=0, description="room beyond body and robot that a person blocks")
    window_person_factor: float = Field(3.0, ge=1, description="cost factor of crossing a person's blocked room")


PLANNER_VARIANTS: dict[str, dict[str, Any]] = {
    "sampling": {},  # the full controller: every option of PlannerConfig at its default
    "sampling-no-memory": {"lost_tracks": False},
    "sampling-no-visibility": {"visibility": False},
    "sampling-no-still": {"hold_still": False},
    "sampling-fixed-spread": {"forecast_spread": False},
    "sampling-joint-validity": {"joint_validity": True},
    "sampling-legacy": {  # the controller before these options: every one of them off
        "lost_tracks": False, "visibility": False, "hold_still": False, "forecast_spread": False,
        "joint_validity": False,
    },
}  # fmt: skip


def planner_config(name: str) -> PlannerConfig:
    """The :class:`PlannerConfig` of a planner name in :data:`PLANNER_VARIANTS`."""
    if name not in PLANNER_VARIANTS:
        raise ScenarioError(f"planner: unknown name {name!r}; expected one of {', '.join(PLANNER_VARIANTS)}")
    return PlannerConfig(**PLANNER_VARIANTS[name])


# --- static world ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StaticMap:
    """Walls (a centred rectangle, or none), boxes and cylinders, as planar shapes."""

    half_extents_m: tuple[float, float]
    walls: bool = True
    box_centres_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    box_yaws_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    box_half_extents_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cylinder_centres_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    cylinder_radii_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def from_arena(cls, arena: Arena) -> StaticMap:
        boxes, cylinders = arena.boxes, arena.cylinders
        return cls(
            half_extents_m=(arena.size_m[0] / 2, arena.size_m[1] / 2),
            walls=arena.walls,
            box_centres_m=np.array([[b.x, b.y] for b in boxes]).reshape(-1, 2),
            box_yaws_rad=np.array([b.yaw_rad for b in boxes]),
            box_half_extents_m=np.array([[b.size_m[0] / 2, b.size_m[1] / 2] for b in boxes]).reshape(-1, 2),
            cylinder_centres_m=np.array([[c.x, c.y] for c in cylinders]).reshape(-1, 2),
            cylinder_radii_m=np.array([c.radius_m for c in cylinders]),
        )

    def distance(self, xy: np.ndarray, radius_m: float) -> np.ndarray:
        """``[...]`` signed distance from a disk at ``xy [..., 2]`` to the nearest wall or obstacle (inf if none)."""
        xy = np.asarray(xy, dtype=np.float64)
        nearest = np.full(xy.shape[:-1], np.inf)
        if self.walls:
            nearest = np.minimum(nearest, disk_interior_distance(xy, radius_m, self.half_extents_m))
        if len(self.box_yaws_rad):
            boxes = disk_box_distance(xy, radius_m, self.box_centres_m, self.box_yaws_rad, self.box_half_extents_m)
            nearest = np.minimum(nearest, boxes.min(axis=-1))
        if len(self.cylinder_radii_m):
            discs = disk_circle_distance(xy, radius_m, self.cylinder_centres_m, self.cylinder_radii_m)
            nearest = np.minimum(nearest, discs.min(axis=-1))
        return nearest


_NEIGHBOURS = np.array(
    [
        *[(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)],  # the 8 neighbours
        *[(2, 1), (2, -1), (-2, 1), (-2, -1), (1, 2), (1, -2), (-1, 2), (-1, -2)],  # and the knight moves
    ]
)
_STEP_CELLS = np.hypot(_NEIGHBOURS[:, 0], _NEIGHBOURS[:, 1])
_BLOCKED_COST_FACTOR = 25.0  # crossing a cell the robot does not fit in costs this many times its length


def _relax(values: np.ndarray, factor: np.ndarray, resolution_m: float) -> np.ndarray:
    """Shortest paths on a grid from the finite cells of ``values`` (Bellman-Ford with 16 neighbours, in place).

    Entering a cell costs the step length times the cell's ``factor``; the knight moves keep the grid's
    metric error within a few per cent.
    """
    nx, ny = values.shape
    moves = []
    for (di, dj), cells in zip(_NEIGHBOURS, _STEP_CELLS, strict=True):
        into = (slice(max(di, 0), nx + min(di, 0)), slice(max(dj, 0), ny + min(dj, 0)))
        source = (slice(max(-di, 0), nx + min(-di, 0)), slice(max(-dj, 0), ny + min(-dj, 0)))
        moves.append((values[into], source, cells * resolution_m * factor[into]))
    before = np.empty_like(values)
    for _ in range(nx * ny):
        np.copyto(before, values)
        for target, source, cost in moves:
            np.minimum(target, before[source] + cost, out=target)
        if np.array_equal(before, values):
            break
    return values


@dataclass(frozen=True, eq=False)
class _Grid:
    """A regular grid of cell centres ``origin + (i, j) * resolution_m``, ``shape`` cells."""

    origin: np.ndarray
    resolution_m: float
    shape: tuple[int, int]

    @classmethod
    def spanning(cls, low: np.ndarray, high: np.ndarray, resolution_m: float) -> _Grid:
        cells = np.ceil((np.asarray(high) - low) / resolution_m).astype(int) + 1
        return cls(np.asarray(low, dtype=np.float64), resolution_m, (int(cells[0]), int(cells[1])))

    def centres(self) -> np.ndarray:
        ij = np.stack(np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij"), axis=-1)
        return self.origin + ij * self.resolution_m

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional cell coordinates of ``xy [..., 2]`` and whether they lie on the grid."""
        cell = (np.asarray(xy, dtype=np.float64) - self.origin) / self.resolution_m
        return cell, np.all((cell >= 0) & (cell <= np.array(self.shape) - 1), axis=-1)

    def sample(self, values: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """``values`` read bilinearly at ``xy [..., 2]``; points off the grid add their distance to it."""
        cell, _ = self.cells(xy)
        top = np.array(self.shape) - 1
        clipped = np.clip(cell, 0.0, top)
        base = np.minimum(np.floor(clipped).astype(np.int64), np.maximum(top - 1, 0))
        u, w = np.moveaxis(clipped - base, -1, 0)
        i, j = np.moveaxis(base, -1, 0)
        i1, j1 = np.minimum(i + 1, top[0]), np.minimum(j + 1, top[1])
        inside = (1 - u) * (1 - w) * values[i, j] + u * (1 - w) * values[i1, j]
        inside = inside + (1 - u) * w * values[i, j1] + u * w * values[i1, j1]
        return inside + np.hypot(*np.moveaxis((cell - clipped) * self.resolution_m, -1, 0))


class CostToGo:
    """Shortest-path distance to the goal around the static obstacles, on a grid, read off bilinearly.

    Cells where the robot's disk would overlap a wall or obstacle are not removed but made expensive to
    cross, so the field is finite everywhere and its descent leads out of them. :meth:`around` refines it
    near the robot with people as soft obstacles, so that a person in the way turns the descent aside.
    """

    def __init__(self, static_map: StaticMap, goal_xy: np.ndarray, radius_m: float, resolution_m: float) -> None:
        half = np.asarray(static_map.half_extents_m, dtype=np.float64)
        self.static_map, self.radius_m = static_map, radius_m
        self.goal_xy = np.asarray(goal_xy, dtype=np.float64)
        self.grid = _Grid.spanning(-half, half, resolution_m)
        self.values = self._solve(self.grid, np.zeros((0, 2)), np.zeros(0), 1.0, boundary=None)

    def _solve(
        self, grid: _Grid, people_xy: np.ndarray, people_radii_m: np.ndarray, people_factor: float, boundary: Any
    ) -> np.ndarray:
        """The field on ``grid``: from the goal, and from ``boundary`` values on the grid's rim if given."""
        centres = grid.centres()
        factor = np.where(self.static_map.distance(centres, self.radius_m) < 0.0, _BLOCKED_COST_FACTOR, 1.0)
        if len(people_radii_m):
            gap = np.hypot(*np.moveaxis(centres[:, :, None] - people_xy, -1, 0)) - people_radii_m
            factor = np.where((gap < 0.0).any(axis=-1), np.maximum(factor, people_factor), factor)
        to_goal = np.hypot(*np.moveaxis(centres - self.goal_xy, -1, 0))
        values = np.where(to_goal <= 1.5 * grid.resolution_m, to_goal, np.inf)
        if boundary is not None:
            rim = np.ones(grid.shape, dtype=bool)
            rim[1:-1, 1:-1] = False
            values = np.where(rim, np.minimum(values, boundary(centres)), values)
        return _relax(values, factor, grid.resolution_m)

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """``[...]`` cost to go from ``xy [..., 2]``."""
        return self.grid.sample(self.values, xy)

    def descent_heading(self, xy: np.ndarray) -> np.ndarray:
        """``[...]`` direction (rad) in which the cost to go falls fastest at ``xy [..., 2]``."""
        step = self.grid.resolution_m
        gx = self(xy + np.array([step, 0.0])) - self(xy - np.array([step, 0.0]))
        gy = self(xy + np.array([0.0, step])) - self(xy - np.array([0.0, step]))
        return np.arctan2(-gy, -gx)

    def around(
        self,
        centre_xy: np.ndarray,
        half_width_m: float,
        resolution_m: float,
        people_xy: np.ndarray,
        people_radii_m: np.ndarray,
        people_factor: float,
    ) -> LocalCostToGo:
        """This field re-solved in a square window with people (discs) costing ``people_factor`` to cross."""
        grid = _Grid.spanning(centre_xy - half_width_m, centre_xy + half_width_m, resolution_m)
        return LocalCostToGo(self, grid, self._solve(grid, people_xy, people_radii_m, people_factor, boundary=self))


class LocalCostToGo(CostToGo):
    """A :class:`CostToGo` re-solved in a window (paths leave it through its rim); the global field outside."""

    def __init__(self, parent: CostToGo, grid: _Grid, values: np.ndarray) -> None:
        self.static_map, self.radius_m, self.goal_xy = parent.static_map, parent.radius_m, parent.goal_xy
        self.parent, self.grid, self.values = parent, grid, values

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        _, inside = self.grid.cells(xy)
        return np.where(inside, self.grid.sample(self.values, xy), self.parent(xy))


# --- observations to histories, forecasts to the plan's time grid -----------------------------------------


def observation_history(
    observation: Mapping[str, np.ndarray], now_s: float, *, fill_joints: bool = True
) -> tuple[History, np.ndarray]:
    """The tracked people of an env observation as a world-frame :class:`History`, and their track ids.

    Timestamps are ``now_s - ages_s``; slots no frame has reached yet (age 0 before the newest slot) get
    earlier, invalid times. With ``fill_joints`` a frame is valid where the person was detected and joints
    missing from it are filled from their offset to the pelvis in the nearest frames (interpolated in
    time), the pelvis itself from its own track, else from the centroid of the visible joints. Without,
    ``valid`` is the sensor's own per-joint validity ``[N, T, J]`` and missing joints stay zero.
    """
    ids = np.asarray(observation["track_ids"])
    slots = np.flatnonzero(ids >= 0)
    keypoints = np.asarray(observation["keypoints"], dtype=np.float32)[slots]
    joint_valid = np.asarray(observation["joint_valid"], dtype=bool)[slots]
    ages_s = np.asarray(observation["ages_s"], dtype=np.float64)[slots]
    length = ages_s.shape[1]
    filled = (ages_s > 0.0) | (np.arange(length) == length - 1)
    first = np.argmax(filled, axis=1)
    before = (first[:, None] - np.arange(length)) * _UNSEEN_SPACING_S
    first_time = now_s - np.take_along_axis(ages_s, first[:, None], axis=1)
    times = np.where(filled, now_s - ages_s, first_time - before)
    frame_valid = np.asarray(observation["frame_valid"], dtype=bool)[slots] & filled
    joint_valid &= frame_valid[..., None]
    if not fill_joints:
        return History(np.where(joint_valid[..., None], keypoints, 0.0), times, joint_valid, NAV17), ids[slots]
    history = History(_filled_joints(keypoints, joint_valid, frame_valid, times), times, frame_valid, NAV17)
    return history, ids[slots]


def _filled_joints(keypoints: np.ndarray, joint_valid: np.ndarray, frame_valid: np.ndarray, times: np.ndarray):
    """``keypoints [N, H, J, 3]`` with every joint of a valid frame present (see :func:`observation_history`)."""
    n, h, j, _ = keypoints.shape
    root = NAV17.root
    count = joint_valid.sum(axis=2)
    centroid = (keypoints * joint_valid[..., None]).sum(axis=2) / np.maximum(count, 1)[..., None]
    root_seen = joint_valid[..., root]
    pelvis = np.where(
        root_seen.any(axis=1)[:, None, None],
        interpolate_gaps(keypoints[:, :, root], root_seen, times),
        interpolate_gaps(centroid.astype(np.float32), count > 0, times),
    )
    with_root = joint_valid & root_seen[..., None]
    offsets = (keypoints - keypoints[:, :, root : root + 1]).transpose(0, 2, 1, 3).reshape(n * j, h, 3)
    known = with_root.transpose(0, 2, 1).reshape(n * j, h)
    offsets = np.where(known[..., None], offsets, 0.0).astype(np.float32)
    spread = interpolate_gaps(offsets, known, np.repeat(times, j, axis=0)).reshape(n, j, h, 3).transpose(0, 2, 1, 3)
    estimate = pelvis[:, :, None, :] + spread
    out = np.where(joint_valid[..., None], keypoints, estimate)
    return np.where(frame_valid[..., None, None], out, 0.0).astype(np.float32)


def root_speed_mps(history: History, window_s: float) -> np.ndarray:
    """``[N]`` horizontal speed of each person's root: least-squares slope over their valid frames in the last
    ``window_s`` before their last valid one (inf with fewer than two such frames)."""
    root = history.skeleton.root
    seen = history.valid if history.valid.ndim == 2 else history.valid[..., root]
    times = history.timestamps
    last_s = np.where(seen, times, -np.inf).max(axis=1, keepdims=True)
    use = seen & (times >= last_s - window_s)
    count = use.sum(axis=1)
    t_mean = np.where(use, times, 0.0).sum(axis=1, keepdims=True) / np.maximum(count, 1)[:, None]
    dt = np.where(use, times - t_mean, 0.0)
    xy = history.keypoints[:, :, root, :2].astype(np.float64)
    xy_mean = (xy * use[..., None]).sum(axis=1, keepdims=True) / np.maximum(count, 1)[:, None, None]
    slope = ((xy - xy_mean) * dt[..., None]).sum(axis=1) / np.maximum((dt * dt).sum(axis=1), 1e-9)[:, None]
    return np.where(count >= 2, np.hypot(slope[:, 0], slope[:, 1]), np.inf)


class Forecaster(Protocol):
    """Forecasts the tracked people's bodies at the plan's times from an observation (and, for oracles, info)."""

    name: str

    def forecast(
        self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None, now_s: float, times_s: np.ndarray
    ) -> PeopleForecast: ...


class PredictorForecaster:
    """Any :class:`~uptor_sim.forecast.predictor.Predictor` fed from the observation's keypoint histories.

    ``joint_validity`` hands the predictor the sensor's per-joint validity (else missing joints are filled,
    see :func:`observation_history`); ``still_speed_mps > 0`` holds people whose root moved slower than that
    over ``still_window_s`` at their last valid pose. The forecast's ``radius90`` (if the predictor gives
    one) comes along on the plan's grid.
    """

    def __init__(
        self,
        predictor: Predictor,
        name: str,
        *,
        joint_validity: bool = False,
        still_speed_mps: float = 0.0,
        still_window_s: float = 0.6,
    ) -> None:
        self.predictor, self.name = predictor, name
        self.joint_validity, self.still_speed_mps, self.still_window_s = joint_validity, still_speed_mps, still_window_s
        protocol = getattr(predictor, "protocol", None)
        self.max_horizon_s = float(protocol.horizon_s) if protocol is not None else math.inf

    def configured(self, config: PlannerConfig) -> PredictorForecaster:
        """This forecaster (the same predictor) with the history and stillness options of ``config``."""
        return PredictorForecaster(
            self.predictor, self.name, joint_validity=config.joint_validity,
            still_speed_mps=config.still_speed_mps if config.hold_still else 0.0, still_window_s=config.still_window_s,
        )  # fmt: skip

    def forecast(
        self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None, now_s: float, times_s: np.ndarray
    ) -> PeopleForecast:
        history, track_ids = observation_history(observation, now_s, fill_joints=not self.joint_validity)
        if history.num_people == 0:
            return PeopleForecast.empty(times_s)
        horizon_s = min(float(times_s[-1] - history.now_s.min()), self.max_horizon_s)
        prediction = self.predictor.predict(history, horizon_s)
        defined = np.asarray(prediction.defined, dtype=bool)
        # anchor each forecast at the person's last valid frame, then resample onto the plan's grid
        valid = history.frame_valid
        last = history.timestamps.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1)
        people = np.arange(history.num_people)
        anchor_t = history.timestamps[people, last][:, None]
        anchor = history.keypoints[people, last][:, None]
        future_t = np.asarray(prediction.timestamps, dtype=np.float64)
        later = future_t > anchor_t  # forecast samples after the anchor (all of them, normally)
        future_t = np.where(later, future_t, anchor_t + 1e-6 * (1 + np.arange(future_t.shape[1])))
        times = np.concatenate([anchor_t, future_t], axis=1)
        poses = np.concatenate([anchor, np.asarray(prediction.keypoints, dtype=np.float32)], axis=1)
        keypoints = resample_poses(times, poses, times_s, extrapolate=True)
        still = root_speed_mps(history, self.still_window_s) < self.still_speed_mps
        keypoints = np.where(still[:, None, None, None], anchor, keypoints)
        spread = getattr(prediction, "radius90", None)
        radius = None
        if spread is not None:
            spread = np.asarray(spread, dtype=np.float32)
            radius = resample_poses(times, np.concatenate([np.zeros_like(spread[:, :1]), spread], axis=1), times_s,
                                    extrapolate=True)[defined]  # fmt: skip
        return PeopleForecast(
            track_ids[defined], times_s, keypoints[defined], np.ones(int(defined.sum()), bool), radius, still[defined]
        )


class OracleForecaster:
    """The true future of the people the observation holds, read from the env's ``info`` (a prediction bound).

    ``privileged`` gives the true future of every person the sensor has ever tracked instead, in or out of
    the observation: a bound on perception and prediction together. Either way the spread is zero.
    """

    def __init__(self, privileged: bool = False) -> None:
        self.privileged = privileged
        self.name = "oracle_privileged" if privileged else "oracle"

    def forecast(
        self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None, now_s: float, times_s: np.ndarray
    ) -> PeopleForecast:
        if info is None or "people_future" not in info:
            raise UptorSimError(f"the {self.name} forecaster needs the env's info (people_future) at every step")
        ids = np.asarray(info["people_track_ids"])
        known = (ids >= 0) & np.asarray(info["people_active"], dtype=bool)
        if not self.privileged:
            slots = np.asarray(observation["track_ids"])
            held = slots[(slots >= 0) & np.asarray(observation["frame_valid"], dtype=bool).any(axis=1)]
            known &= np.isin(ids, held)
        rows = np.flatnonzero(known)
        if rows.size == 0:
            return PeopleForecast.empty(times_s)
        sim_now_s = float(info["time_s"])
        future_s = now_s + np.asarray(info["future_times_s"], dtype=np.float64) - sim_now_s
        times = np.concatenate([[now_s], future_s])[None].repeat(rows.size, axis=0)
        poses = np.concatenate(
            [np.asarray(info["people_keypoints"])[rows, None], np.asarray(info["people_future"])[rows]], axis=1
        ).astype(np.float32)
        keypoints = resample_poses(times, poses, times_s, extrapolate=False)
        zero = np.zeros(keypoints.shape[:3], np.float32)
        return PeopleForecast(ids[rows], times_s, keypoints, np.ones(rows.size, bool), zero, np.zeros(rows.size, bool))


def make_forecaster(spec: str | Path | Predictor) -> Forecaster:
    """A forecaster from a name in :data:`PREDICTOR_NAMES` (or ``zero_velocity``), a checkpoint path, or a predictor."""
    from uptor_sim.forecast.predictor import ConstantVelocityPredictor, ZeroVelocityPredictor, load_predictor

    if not isinstance(spec, str | Path):
        if not callable(getattr(spec, "predict", None)):
            raise UptorSimError(
                f"predictor: expected a name, a checkpoint path or an object with predict(), found {spec!r}"
            )
        return PredictorForecaster(spec, type(spec).__name__)
    name = str(spec)
    if name in ("oracle", "oracle_privileged"):
        return OracleForecaster(privileged=name == "oracle_privileged")
    if name in ("none", "zero_velocity"):
        return PredictorForecaster(ZeroVelocityPredictor(), name)
    if name == "constant_velocity":
        return PredictorForecaster(ConstantVelocityPredictor(), name)
    if name != "uptor" and not Path(name).is_file():
        raise UptorSimError(
            f"predictor {name!r}: expected one of {', '.join(PREDICTOR_NAMES)}, zero_velocity or a checkpoint file"
        )
    return PredictorForecaster(load_predictor("default" if name == "uptor" else name, expected_skeleton="nav17"), name)


# --- the controller ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PlanStep:
    """What one control step decided and why: the command, its rollout, the forecast, and timings."""

    command: np.ndarray  # [2] target (v m/s, omega rad/s)
    action: np.ndarray  # [2] the normalised env action
    rollout_xy: np.ndarray  # [T, 2] the chosen rollout's positions at times_s[1:]
    forecast: PeopleForecast
    min_forecast_clearance_m: float
    feasible: bool  # some candidate kept the hard margin
    compute_s: float  # the whole step: forecast, rollouts, costs
    predict_s: float  # the forecast alone
    unseen_capped: bool = False  # the unseen-space speed cap ruled out a cheaper feasible candidate


class HumanAwareController:
    """Picks (v, omega) every control step by rolling out candidates against forecast human bodies.

    ``robot`` holds the speed and acceleration limits (a :class:`~uptor_sim.sim.scenario.RobotConfig`);
    the controller replays the env's command limiter on its own commands, so its rollouts start from the
    command the robot is really executing. ``sensor`` (its field of view, range and mount) feeds the
    visibility map; without it the unseen-space speed cap is off.
    """

    def __init__(
        self,
        robot: RobotConfig,
        forecaster: Forecaster,
        static_map: StaticMap,
        control_dt_s: float,
        config: PlannerConfig | None = None,
        sensor: SensorConfig | None = None,
    ) -> None:
        self.config = cfg = config or PlannerConfig()
        if isinstance(forecaster, PredictorForecaster):
            forecaster = forecaster.configured(cfg)
        self.robot, self.forecaster, self.static_map = robot, forecaster, static_map
        self._tracks = (
            TrackMemory(cfg.lost_memory_s, cfg.lost_growth_mps, cfg.lost_max_extra_m)
            if cfg.lost_tracks
            else TrackMemory(cfg.track_memory_s, 0.0, 0.0)
        )
        self.visibility = (
            VisibilityMap(static_map, sensor, cfg.visibility_resolution_m)
            if cfg.visibility and sensor is not None
            else None
        )
        self.dt_s = float(control_dt_s)
        self.steps = max(1, round(self.config.horizon_s / self.dt_s))
        self.candidates = self._candidates()
        self._offsets_s = np.arange(self.steps + 1) * self.dt_s
        self._weights = np.exp(-self._offsets_s[1:] / self.config.time_decay_s) * self.dt_s
        self._inflation_m = self.config.forecast_inflation_mps * self._offsets_s[1:]
        self._cost_to_go: CostToGo | None = None
        self.reset()

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, predictor: str | Path | Predictor | Forecaster, config: PlannerConfig | None = None
    ) -> HumanAwareController:
        """A controller for ``scenario`` (its robot limits, static map, control rate and sensor)."""
        forecaster = predictor if hasattr(predictor, "forecast") else make_forecaster(predictor)
        static_map = StaticMap.from_arena(scenario.arena)
        return cls(scenario.robot, forecaster, static_map, scenario.control_dt_s, config, scenario.sensor)

    def _candidates(self) -> np.ndarray:
        """``[C, 3]`` (target v, target omega, step after which omega's target returns to 0).

        Forward speeds 0..max and one reverse, times turn rates -max..max; every turning command comes as
        an arc held over the horizon and as a turn that straightens after each of ``straighten_after_s``.
        """
        r, cfg = self.robot, self.config
        speeds = np.linspace(0.0, r.max_speed_mps, cfg.num_speeds)
        if r.max_reverse_speed_mps > 0:
            speeds = np.concatenate([[-r.max_reverse_speed_mps], speeds])
        turns = np.linspace(-r.max_angular_speed_radps, r.max_angular_speed_radps, cfg.num_turn_rates)
        grid = np.stack(np.meshgrid(speeds, turns, indexing="ij"), axis=-1).reshape(-1, 2)
        families = [np.column_stack([grid, np.full(len(grid), self.steps)])]
        turning = grid[grid[:, 1] != 0.0]
        for after_s in cfg.straighten_after_s:
            switch = min(max(1, round(after_s / self.dt_s)), self.steps)
            families.append(np.column_stack([turning, np.full(len(turning), switch)]))
        return np.concatenate(families)

    def reset(self) -> None:
        """Forget the episode: the clock, the executed command, the people out of sight and what was seen."""
        self.clock_s = 0.0
        self.command = np.zeros(2)
        self._tracks.reset()
        if self.visibility is not None:
            self.visibility.reset()
        self.last: PlanStep | None = None

    # --- one step ---------------------------------------------------------------------------------------

    def act(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None) -> np.ndarray:
        """The normalised action for this observation (``info`` is read only by oracle forecasters)."""
        start = time.perf_counter()
        x, y, c, s = (float(v) for v in observation["robot"][:4])
        yaw = math.atan2(s, c)
        gx, gy = (float(v) for v in observation["goal"])
        goal = np.array([x + c * gx - s * gy, y + s * gx + c * gy])
        times_s = self.clock_s + self._offsets_s
        forecast, fixed = self._forecast(observation, info, np.array([x, y]), yaw, times_s)
        predict_s = time.perf_counter() - start
        ctg = self._field(goal, np.array([x, y]), forecast.keypoints)

        xy, heading, commands = self._rollouts(np.array([x, y]), yaw)
        people = self._people_clearance(xy, forecast.keypoints[:, 1:], forecast.radius_m[:, 1:])  # [C, T, P]
        if fixed:
            people = people - self._inflation_m[:, None]
        static = self.static_map.distance(xy, self.config.robot_radius_m)  # [C, T]
        cost = self._cost(np.array([x, y]), xy, heading, people, static, ctg)
        nearest = people.min(axis=2, initial=np.inf)
        cfg = self.config
        violation = np.maximum(cfg.hard_margin_m - nearest, 0.0).sum(axis=1)
        violation += np.maximum(cfg.static_hard_margin_m - static, 0.0).sum(axis=1)
        feasible = violation == 0.0
        overrun = np.where(feasible, self._unseen_overrun(np.array([x, y]), xy, commands), np.inf)
        chosen = feasible & (overrun <= overrun.min(initial=np.inf))  # stop before unseen space, or brake hardest
        score = np.where(chosen, cost, np.inf) if feasible.any() else violation + 1e-6 * (cost - cost.min())
        best = int(np.argmin(score))
        capped = bool(feasible.any() and np.argmin(np.where(feasible, cost, np.inf)) != best)

        target = self.candidates[best, :2]
        self.command = commands[best, 0]
        action = self._normalised(target)
        self.clock_s += self.dt_s
        self.last = PlanStep(
            target.copy(), action, xy[best], forecast, float(nearest[best].min(initial=np.inf)),
            bool(feasible.any()), time.perf_counter() - start, predict_s, capped,
        )  # fmt: skip
        return action

    def _forecast(
        self,
        observation: Mapping[str, np.ndarray],
        info: Mapping[str, Any] | None,
        robot_xy: np.ndarray,
        yaw: float,
        times_s: np.ndarray,
    ) -> tuple[PeopleForecast, bool]:
        """The forecast people plus those out of sight, every radius given; and whether the fixed inflation
        applies (the forecast has no spread of its own, or ``forecast_spread`` is off).

        The visibility map is updated here (the people seen now hide what is behind them), and the track
        memory forgets lost people whose place the sensor sees empty.
        """
        cfg = self.config
        forecast = self.forecaster.forecast(observation, info, self.clock_s, times_s)
        fixed = not cfg.forecast_spread or forecast.radius_m is None
        shape = forecast.keypoints.shape[:3]
        spread = np.zeros(shape, np.float32)
        if not fixed:
            spread = np.minimum(np.asarray(forecast.radius_m, np.float32) * cfg.spread_scale, cfg.spread_max_m)
        forecast = forecast.with_radius(spread)
        seen_empty = None
        if self.visibility is not None:
            people_xy = forecast.keypoints[forecast.fresh, 0, NAV17.root, :2]
            self.visibility.observe(robot_xy, yaw, self.clock_s, people_xy, cfg.robot_radius_m)
            if cfg.lost_tracks:

                def seen_empty(xy: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
                    return self.visibility.seen_empty(xy, radius_m, self.clock_s, people_xy)

        return self._tracks.update(forecast, self.clock_s, seen_empty), fixed

    def _unseen_overrun(self, robot_xy: np.ndarray, xy: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """``[C]`` how far (m) each candidate's next speed would carry the robot into unseen space near its
        rollout before it could stop (0 for those that stop in time).

        Along each rollout, the first step where the robot's body plus ``unseen_margin_m`` would overlap
        open space inside the sensor's field of view that was hidden (behind walls, obstacles or people)
        for the last ``visibility_memory_s`` bounds the distance it may need to stop: one control step at
        the next speed plus braking at the acceleration limit. Space outside the field of view (beside and
        behind the robot) does not count; speeds up to ``unseen_min_speed_mps`` always pass, so the robot
        creeps past what it cannot see rather than freezing.
        """
        count = len(xy)
        if self.visibility is None:
            return np.zeros(count)
        cfg, vis = self.config, self.visibility
        reach_m = cfg.robot_radius_m + cfg.unseen_margin_m
        near = vis.near_unseen(self.clock_s, cfg.visibility_memory_s, reach_m, within_view=True)
        unseen = np.concatenate([np.full((count, 1), bool(vis.lookup(near, robot_xy))), vis.lookup(near, xy)], axis=1)
        travelled = np.cumsum(np.abs(commands[..., 0]), axis=1) * self.dt_s  # [C, T] path length to each step
        travelled = np.concatenate([np.zeros((count, 1)), travelled], axis=1)
        first = np.argmax(unseen, axis=1)
        free_m = np.where(unseen.any(axis=1), travelled[np.arange(count), first], np.inf)
        speed = np.abs(commands[:, 0, 0])
        stop_m = speed * self.dt_s + speed**2 / (2.0 * self.robot.max_linear_accel_mps2)
        return np.where(speed <= cfg.unseen_min_speed_mps + 1e-9, 0.0, np.maximum(stop_m - free_m, 0.0))

    def _field(self, goal_xy: np.ndarray, robot_xy: np.ndarray, bodies: np.ndarray) -> CostToGo:
        """The cost-to-go field to ``goal_xy`` (rebuilt when the goal moves), re-solved around the robot with
        the forecast ``bodies [P, Q, J, 3]`` at ``window_forecast_s`` as soft obstacles."""
        cfg = self.config
        if self._cost_to_go is None or np.hypot(*(self._cost_to_go.goal_xy - goal_xy)) > 0.05:
            self._cost_to_go = CostToGo(self.static_map, goal_xy, cfg.robot_radius_m, cfg.grid_resolution_m)
        steps = np.clip(np.round(np.asarray(cfg.window_forecast_s) / self.dt_s).astype(int), 0, self.steps)
        planar = bodies[:, steps, :, :2].reshape(-1, bodies.shape[2], 2)  # [P * S, J, 2]
        centre = planar.mean(axis=1)
        extent = np.hypot(*np.moveaxis(planar - centre[:, None], -1, 0)).max(axis=1, initial=0.0)
        radii = extent + NAV17_RADII_M.max() + cfg.robot_radius_m + cfg.window_inflation_m
        near = np.all(np.abs(centre - robot_xy) < cfg.window_half_width_m + radii[:, None], axis=1)
        if not near.any():
            return self._cost_to_go
        return self._cost_to_go.around(
            robot_xy, cfg.window_half_width_m, cfg.window_resolution_m, centre[near], radii[near],
            cfg.window_person_factor,
        )  # fmt: skip

    def _rollouts(self, xy: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions ``[C, T, 2]``, headings ``[C, T]`` and executed commands ``[C, T, 2]`` of every candidate.

        Step k executes the env limiter's command: the target reached from the current command by at most
        ``accel * dt`` per step; the unicycle integrates each step at its mid-heading.
        """
        r, dt = self.robot, self.dt_s
        k = np.arange(1, self.steps + 1)[None, :]
        target_v, target_w, switch = self.candidates[:, :1], self.candidates[:, 1:2], self.candidates[:, 2:]
        dv, dw = r.max_linear_accel_mps2 * dt, r.max_angular_accel_radps2 * dt
        v = self.command[0] + np.clip(target_v - self.command[0], -dv * k, dv * k)
        turning = self.command[1] + np.clip(target_w - self.command[1], -dw * k, dw * k)
        at_switch = np.take_along_axis(turning, switch.astype(np.int64) - 1, axis=1)
        after = np.maximum(k - switch, 0)
        w = np.where(k <= switch, turning, at_switch + np.clip(-at_switch, -dw * after, dw * after))
        heading = yaw + np.cumsum(w, axis=1) * dt
        mid = heading - 0.5 * w * dt
        steps = np.stack([v * np.cos(mid), v * np.sin(mid)], axis=-1) * dt
        return xy + np.cumsum(steps, axis=1), heading, np.stack([v, w], axis=-1)

    def _people_clearance(self, xy: np.ndarray, bodies: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
        """``[C, T, P]`` clearance from each rollout step to each forecast body (``bodies [P, T, J, 3]``), its
        bones inflated by the larger ``radius_m [P, T, J]`` of their two joints.

        A bound from each body's enclosing circle stands in where it exceeds ``influence_m``; elsewhere the
        robot's capsule is measured against every bone capsule.
        """
        cfg = self.config
        count, steps = xy.shape[:2]
        if bodies.shape[0] == 0:
            return np.full((count, steps, 0), np.inf)
        planar = bodies[..., :2].transpose(1, 0, 2, 3)  # [T, P, J, 2]
        centre = planar.mean(axis=2)
        grown = np.maximum(radius_m[..., NAV17_EDGES[:, 0]], radius_m[..., NAV17_EDGES[:, 1]]).transpose(1, 0, 2)
        extent = np.hypot(*np.moveaxis(planar - centre[:, :, None], -1, 0)).max(axis=2) + NAV17_RADII_M.max()
        extent = extent + grown.max(axis=2)  # [T, P]
        offset = xy[:, :, None, :] - centre[None]
        bound = np.hypot(offset[..., 0], offset[..., 1]) - extent[None] - cfg.robot_radius_m  # [C, T, P]
        near = np.nonzero(bound < cfg.influence_m)
        if near[0].size == 0:
            return bound
        segments = bodies.transpose(1, 0, 2, 3)[near[1], near[2]][:, NAV17_EDGES]  # [S, B, 2, 3]
        axis = vertical_segment_distance(
            xy[near[0], near[1]][:, None, :], cfg.robot_height_range_m, segments[..., 0, :], segments[..., 1, :]
        )
        bound[near] = (axis - NAV17_RADII_M - grown[near[1], near[2]]).min(axis=1) - cfg.robot_radius_m
        return bound

    def _cost(
        self,
        robot_xy: np.ndarray,
        xy: np.ndarray,
        heading: np.ndarray,
        people: np.ndarray,
        static: np.ndarray,
        field: CostToGo,
    ) -> np.ndarray:
        """``[C]`` weighted sum of the cost terms (see :class:`PlannerConfig`).

        Progress is measured on the static field (its slope is one everywhere off obstacles); the heading
        term follows the descent of ``field``, which also routes around the people near the robot.
        """
        cfg, r = self.config, self.robot
        static_field = self._cost_to_go
        goal_distance = static_field(xy)  # [C, T]
        here_m = float(static_field(robot_xy))
        arrived = np.maximum.accumulate(goal_distance <= r.goal_tolerance_m, axis=1)
        goal_distance = np.where(arrived, 0.0, goal_distance)
        progress = (goal_distance[:, -1] - here_m) / (r.max_speed_mps * cfg.horizon_s)
        desired = field.descent_heading(xy[:, -1])
        heading_cost = np.where(arrived[:, -1], 0.0, 0.5 * (1.0 - np.cos(heading[:, -1] - desired)))
        w = self._weights[None, :, None]
        clearance = (w * np.exp(-np.maximum(people, 0.0) / cfg.clearance_scale_m)).sum(axis=(1, 2))
        space = np.maximum(cfg.personal_space_m - people, 0.0) / max(cfg.personal_space_m, 1e-6)
        personal = (w * space**2).sum(axis=(1, 2))
        walls = np.maximum(cfg.static_margin_m - static, 0.0) / max(cfg.static_margin_m, 1e-6)
        static_cost = (self._weights[None] * walls**2).sum(axis=1)
        limits = np.array([r.max_speed_mps, r.max_angular_speed_radps])
        smooth = (((self.candidates[:, :2] - self.command) / limits) ** 2).sum(axis=1)
        reverse = np.maximum(-self.candidates[:, 0], 0.0) / max(r.max_reverse_speed_mps, 1e-9)
        return (
            cfg.w_progress * progress
            + cfg.w_heading * heading_cost
            + cfg.w_clearance * clearance
            + cfg.w_personal_space * personal
            + cfg.w_static * static_cost
            + cfg.w_smooth * smooth
            + cfg.w_reverse * reverse
        )

    def _normalised(self, target: np.ndarray) -> np.ndarray:
        """The env action for a target command (``Box(-1, 1)``: speeds over their limits)."""
        r = self.robot
        v = target[0] / r.max_speed_mps if target[0] >= 0 else target[0] / max(r.max_reverse_speed_mps, 1e-9)
        return np.array([v, target[1] / r.max_angular_speed_radps], dtype=np.float32)

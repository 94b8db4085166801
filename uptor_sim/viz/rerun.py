"""Rerun recordings of episodes and of forecasts: the world, the robot, people's true and sensed bodies, predictions.

:class:`EpisodeRecorder` logs an episode to a ``rerun.RecordingStream``: the arena once (static), the
skeleton's annotation context once (bones drawn from the ``Skeleton``'s edges), then per control step the
robot, every person's true skeleton, what the sensor saw, each person's forecast and time series, on the
timelines ``sim_time`` (duration) and ``step`` (sequence). :class:`RerunRecorder` is the benchmark
episode's recorder (``bench.closed_loop.run_episode(..., recorder=...)``) built on it, and
:func:`record_episode` runs the benchmark's episode with it and a plot trace; :func:`record_forecast_windows`
records observed, true and predicted skeletons of test windows from ``uptor-sim evaluate``'s
``predictions.npz``. The entity layout is in ``docs/visualisation.md``.

Recording only reads what the simulation computed, never feeds back into it. Rerun is imported only where
a recording is made.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from uptor_sim.errors import DataFormatError, UptorSimError
from uptor_sim.forecast.predictor import Forecast
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M, ROBOT_HEIGHT_M
from uptor_sim.skeletons import Skeleton, get_skeleton, registered_skeletons
from uptor_sim.viz.plots import EpisodeTrace, TraceRecorder, arena_boxes

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from uptor_sim.bench.closed_loop import EpisodeResult
    from uptor_sim.control.planner import PlanStep
    from uptor_sim.sim.scenario import Arena, Scenario

__all__ = [
    "APPLICATION_ID",
    "EpisodeRecorder",
    "ObservedPeople",
    "RerunRecorder",
    "SensorView",
    "TrackedForecast",
    "episode_blueprint",
    "open_recording",
    "people_from_slots",
    "record_episode",
    "record_forecast_windows",
    "sensor_view",
    "skeleton_annotation",
]

APPLICATION_ID = "uptor_sim"
TRUE_CLASS, OBSERVED_CLASS = 0, 1  # annotation classes of skeleton points
TRUE_RGB = (40, 110, 220)
OBSERVED_RGB = (245, 130, 20)
FORECAST_RGB = (20, 160, 80)
ROBOT_RGB = (60, 60, 60)
GOAL_RGB = (214, 39, 40)
FLOOR_RGB = (236, 236, 230)
WALL_RGB = (184, 168, 148)
OBSTACLE_RGB = (115, 128, 148)
PREDICTOR_RGB = (FORECAST_RGB, (148, 103, 189), (214, 39, 40), (140, 86, 75), (23, 190, 207))
FADE_TO_RGB = np.array(FLOOR_RGB, dtype=np.float64)  # forecasts fade toward the floor's colour along the horizon
MAX_FADE = 0.8  # share of that blend at the end of the horizon (line colours in rerun ignore alpha)
JOINT_RADIUS_M = 0.03
SENSED_RADIUS_M = 0.025
LINE_RADIUS_M = 0.012
FLOOR_Z_M = 0.01  # paths and footprints float just above the floor so that it never hides them
CIRCLE_POINTS = 48


# --- recording streams and the blueprint --------------------------------------------------------------


def open_recording(
    path: str | Path | None = None,
    *,
    spawn: bool = False,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
) -> rr.RecordingStream:
    """A stream writing the ``.rrd`` file ``path`` and/or a spawned viewer; with neither, attach a sink yourself.

    The wall-clock ``log_time`` timeline is off, so a recording holds only the simulation's own timelines.
    ``spawn`` starts the ``rerun`` viewer (it must be installed, as rerun-sdk installs it).
    """
    import rerun as rr

    stream = rr.RecordingStream(application_id, recording_id=recording_id)
    stream.set_log_time_enabled(False)
    sinks: list[Any] = []
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(path)))
    if spawn:
        stream.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    if sinks:
        stream.set_sinks(*sinks)
    return stream


def episode_blueprint(arena_size_m: Sequence[float]) -> rrb.Blueprint:
    """The default layout: a 3D view and a top-down view of ``world`` beside the time series of ``metrics``."""
    import rerun.blueprint as rrb

    extent_m = float(max(arena_size_m))
    perspective = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(-0.55 * extent_m, -0.85 * extent_m, 0.6 * extent_m),
        look_target=(0.0, 0.0, 0.5),
        eye_up=(0.0, 0.0, 1.0),
    )
    top_down = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=(0.0, 0.0, 1.25 * extent_m),
        look_target=(0.0, 0.0, 0.0),
        eye_up=(0.0, 1.0, 0.0),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="3D", eye_controls=perspective),
                rrb.Spatial3DView(origin="world", name="top-down", eye_controls=top_down),
            ),
            rrb.TimeSeriesView(origin="metrics", name="clearance, speed, forecast error"),
            column_shares=(2.0, 1.0),
        ),
        collapse_panels=False,
    )


def skeleton_annotation(skeleton: Skeleton, classes: Sequence[tuple[int, str, tuple[int, int, int]]]) -> Any:
    """An ``rr.AnnotationContext`` with one class per ``(id, label, rgb)``, each with the skeleton's joints and bones.

    Points logged with a class id and ``keypoint_ids`` (joint indices) are joined by the skeleton's edges.
    """
    import rerun as rr

    keypoints = [rr.AnnotationInfo(id=j, label=name) for j, name in enumerate(skeleton.names)]
    connections = [(int(a), int(b)) for a, b in skeleton.edges]
    return rr.AnnotationContext(
        [
            rr.ClassDescription(
                info=rr.AnnotationInfo(id=class_id, label=label, color=rgb),
                keypoint_annotations=keypoints,
                keypoint_connections=connections,
            )
            for class_id, label, rgb in classes
        ]
    )


# --- what the sensor saw, per person ------------------------------------------------------------------


class ObservedPeople(Protocol):
    """One sensor frame per person: ``keypoints [P, J, 3]``, ``joint_valid [P, J]``, ``frame_valid [P]``.

    Both :class:`SensorView` and the simulator's ``SensorFrame`` have this shape.
    """

    keypoints: np.ndarray
    joint_valid: np.ndarray
    frame_valid: np.ndarray


class TrackedForecast(Protocol):
    """Forecast bodies ``keypoints [N, T, J, 3]`` of the tracks ``track_ids [N]`` (as the controller's forecasts)."""

    keypoints: np.ndarray
    track_ids: np.ndarray


class SensorView(NamedTuple):
    """The latest sensor frame, rearranged per person (zeros and False for people the sensor did not report)."""

    keypoints: np.ndarray  # [P, J, 3] float32, world frame, m
    joint_valid: np.ndarray  # [P, J] bool
    frame_valid: np.ndarray  # [P] bool


def people_from_slots(
    values: np.ndarray, slot_track_ids: np.ndarray, people_track_ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rows of per-slot ``values [K, ...]`` rearranged per person ``[P, ...]``, and which people hold a slot ``[P]``.

    Slots and people are matched by track id (the env's ``obs["track_ids"]`` and ``info["people_track_ids"]``);
    a person without a slot, or not yet tracked (id -1), gets zeros.
    """
    values = np.asarray(values)
    slots = np.asarray(slot_track_ids).reshape(-1)
    people = np.asarray(people_track_ids).reshape(-1)
    if values.shape[:1] != slots.shape:
        raise UptorSimError(f"people_from_slots: {values.shape[0]} rows of values but {slots.size} slot track ids")
    match = (people[:, None] == slots[None, :]) & (people[:, None] >= 0)
    present = match.any(axis=1)
    out = np.zeros((people.size, *values.shape[1:]), dtype=values.dtype)
    if slots.size:
        out[present] = values[match.argmax(axis=1)[present]]
    return out, present


def sensor_view(observation: Mapping[str, np.ndarray], people_track_ids: np.ndarray) -> SensorView:
    """The newest frame of a ``HumanNav-v0`` observation's history, per person (``info["people_track_ids"]``)."""
    slots = observation["track_ids"]
    keypoints, present = people_from_slots(observation["keypoints"][:, -1], slots, people_track_ids)
    joint_valid, _ = people_from_slots(observation["joint_valid"][:, -1].astype(bool), slots, people_track_ids)
    frame_valid, _ = people_from_slots(observation["frame_valid"][:, -1].astype(bool), slots, people_track_ids)
    return SensorView(keypoints, joint_valid & frame_valid[:, None], frame_valid & present)


# --- the episode recorder ------------------------------------------------------------------------------


def _circle_xy(radius_m: float) -> np.ndarray:
    """``[CIRCLE_POINTS + 1, 2]`` closed polygon approximating a circle about the origin."""
    angle = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS + 1)
    return radius_m * np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _on_floor(xy: np.ndarray) -> np.ndarray:
    """``[..., 3]`` points at ``xy [..., 2]`` just above the floor."""
    return np.concatenate([xy, np.full((*xy.shape[:-1], 1), FLOOR_Z_M)], axis=-1).astype(np.float32)


def _faded(rgb: Sequence[int], count: int) -> np.ndarray:
    """``[count, 3]`` uint8 colours going from ``rgb`` toward the floor's colour along a horizon."""
    share = np.linspace(0.0, MAX_FADE, count)[:, None] if count > 1 else np.zeros((count, 1))
    return np.round((1.0 - share) * np.asarray(rgb, dtype=np.float64) + share * FADE_TO_RGB).astype(np.uint8)


def _horizon_frames(length: int, every: int) -> np.ndarray:
    """Every ``every``-th frame of a horizon of ``length`` frames, always including the last."""
    return np.arange(length - 1, -1, -every)[::-1]


class EpisodeRecorder:
    """Logs one episode to a rerun stream: the world once, then every control step (``docs/visualisation.md``).

    ``arena`` is a scenario's :class:`~uptor_sim.sim.scenario.Arena` (size, walls, boxes, cylinders); people's
    keypoints are on ``skeleton``. Forecast poses are drawn every ``forecast_pose_every`` horizon frames
    (the root trajectory at every frame), fading along the horizon. Use as a context manager or call
    :meth:`close` to finish the file.
    """

    def __init__(
        self,
        stream: rr.RecordingStream,
        arena: Arena,
        *,
        skeleton: str | Skeleton = "nav17",
        robot_radius_m: float = FOOTPRINT_RADIUS_M,
        robot_height_m: float = ROBOT_HEIGHT_M,
        goal_xy: Sequence[float] | None = None,
        goal_tolerance_m: float | None = None,
        forecast_pose_every: int = 5,
    ) -> None:
        if forecast_pose_every < 1:
            raise UptorSimError(f"forecast_pose_every: expected a positive frame step, found {forecast_pose_every}")
        self.stream = stream
        self.skeleton = get_skeleton(skeleton)
        self._edges = np.asarray(self.skeleton.edges, dtype=np.int64).reshape(-1, 2)
        self._keypoint_ids = np.arange(self.skeleton.num_joints, dtype=np.uint16)
        self._pose_every = int(forecast_pose_every)
        self._path_xy: list[np.ndarray] = []
        stream.send_blueprint(episode_blueprint(arena.size_m))
        self._log_world(arena, robot_radius_m, robot_height_m, goal_xy, goal_tolerance_m)

    @classmethod
    def for_scenario(cls, stream: rr.RecordingStream, scenario: Scenario, **options: Any) -> EpisodeRecorder:
        """A recorder for ``scenario``'s arena and goal (``options`` as for the constructor)."""
        goal = scenario.robot.goal
        return cls(
            stream,
            scenario.arena,
            goal_xy=(goal.x, goal.y),
            goal_tolerance_m=scenario.robot.goal_tolerance_m,
            **options,
        )

    def __enter__(self) -> EpisodeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Flush everything and finish the file (its footer is written on disconnect)."""
        self.stream.flush()
        self.stream.disconnect()

    # --- static world ------------------------------------------------------------------------------------

    def _log_world(
        self,
        arena: Arena,
        robot_radius_m: float,
        robot_height_m: float,
        goal_xy: Sequence[float] | None,
        goal_tolerance_m: float | None,
    ) -> None:
        import rerun as rr

        log = self.stream.log
        classes = ((TRUE_CLASS, "true", TRUE_RGB), (OBSERVED_CLASS, "observed", OBSERVED_RGB))
        log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, skeleton_annotation(self.skeleton, classes), static=True)
        half = np.array([arena.size_m[0] / 2, arena.size_m[1] / 2, 0.005])
        log(
            "world/floor",
            rr.Boxes3D(centers=[(0.0, 0.0, -0.005)], half_sizes=[half], colors=[FLOOR_RGB], fill_mode="solid"),
            static=True,
        )
        boxes = arena_boxes(arena)
        quaternions = np.zeros((len(boxes.yaw_rad), 4))  # xyzw, a yaw about z
        quaternions[:, 2], quaternions[:, 3] = np.sin(boxes.yaw_rad / 2), np.cos(boxes.yaw_rad / 2)
        for name, chosen, rgb in (
            ("walls", boxes.is_wall, WALL_RGB),
            ("obstacles/boxes", ~boxes.is_wall, OBSTACLE_RGB),
        ):
            if chosen.any():
                box = rr.Boxes3D(
                    centers=boxes.centres_m[chosen],
                    half_sizes=boxes.half_sizes_m[chosen],
                    quaternions=quaternions[chosen],
                    colors=[rgb],
                    fill_mode="solid",
                )
                log(f"world/{name}", box, static=True)
        if arena.cylinders:
            table = np.array([(c.x, c.y, c.radius_m, c.height_m) for c in arena.cylinders])
            centres = np.stack([table[:, 0], table[:, 1], table[:, 3] / 2], axis=-1)
            cylinders = rr.Cylinders3D(
                lengths=table[:, 3], radii=table[:, 2], centers=centres, colors=[OBSTACLE_RGB], fill_mode="solid"
            )
            log("world/obstacles/cylinders", cylinders, static=True)
        if goal_xy is not None:
            goal = np.asarray(goal_xy, dtype=np.float64)
            log("world/goal", rr.Points3D([_on_floor(goal)], radii=0.08, colors=[GOAL_RGB]), static=True)
            if goal_tolerance_m is not None:
                ring = rr.LineStrips3D([_on_floor(goal + _circle_xy(goal_tolerance_m))], colors=[GOAL_RGB], radii=0.01)
                log("world/goal/tolerance", ring, static=True)
        body = rr.Cylinders3D(
            lengths=[robot_height_m],
            radii=[robot_radius_m],
            centers=[(0.0, 0.0, robot_height_m / 2)],
            colors=[ROBOT_RGB],
            fill_mode="majorwireframe",
        )
        log("world/robot/body", body, static=True)
        footprint = rr.LineStrips3D([_on_floor(_circle_xy(robot_radius_m))], colors=[ROBOT_RGB], radii=0.015)
        log("world/robot/footprint", footprint, static=True)
        heading = rr.Arrows3D(
            origins=[(0.0, 0.0, robot_height_m)], vectors=[(robot_radius_m + 0.25, 0.0, 0.0)], colors=[GOAL_RGB]
        )
        log("world/robot/heading", heading, static=True)

    # --- per step ---------------------------------------------------------------------------------------

    def _people_array(self, name: str, value: np.ndarray, axes: str = "P") -> np.ndarray:
        """``value`` as float32 ``[*axes, J, 3]`` (one named leading axis per letter), else an error naming it."""
        array = np.asarray(value, dtype=np.float32)
        if array.ndim != len(axes) + 2 or array.shape[-2:] != (self.skeleton.num_joints, 3):
            expected = ", ".join([*axes, f"{self.skeleton.num_joints} ({self.skeleton.name})", "3"])
            raise UptorSimError(f"{name}: expected shape [{expected}], found {list(array.shape)}")
        return array

    def log_step(
        self,
        step: int,
        sim_time_s: float,
        robot_pose: Sequence[float] | np.ndarray,
        true_keypoints: np.ndarray,
        *,
        active: np.ndarray | None = None,
        observed: ObservedPeople | None = None,
        forecast: np.ndarray | None = None,
        forecast_valid: np.ndarray | None = None,
        scalars: Mapping[str, float] | None = None,
    ) -> None:
        """Log one control step at ``step`` / ``sim_time_s``; every per-person array is indexed by person.

        ``robot_pose`` (x m, y m, yaw rad); ``true_keypoints [P, J, 3]`` (people not ``active [P]`` are cleared);
        ``observed``: the sensor's latest frame per person (a person it did not report, as in a dropped frame,
        has the ``observed`` entity cleared; only valid joints are logged, so occluded ones are absent);
        ``forecast [P, T, J, 3]`` with ``forecast_valid [P]`` (invalid ones are cleared); ``scalars``: time
        series under ``metrics/`` (non-finite values, such as the clearance with nobody around, are not logged).
        """
        import rerun as rr

        truth = self._people_array("true_keypoints", true_keypoints)
        people = len(truth)
        shown = np.ones(people, bool) if active is None else np.asarray(active, dtype=bool).reshape(people)
        stream, log = self.stream, self.stream.log
        stream.set_time("step", sequence=int(step))
        stream.set_time("sim_time", duration=float(sim_time_s))

        x_m, y_m, yaw_rad = (float(v) for v in np.asarray(robot_pose, dtype=np.float64).reshape(3))
        log(
            "world/robot",
            rr.Transform3D(
                translation=(x_m, y_m, 0.0), rotation_axis_angle=rr.RotationAxisAngle(axis=(0, 0, 1), radians=yaw_rad)
            ),
        )
        self._path_xy.append(np.array([x_m, y_m]))
        log("world/robot_path", rr.LineStrips3D([_on_floor(np.stack(self._path_xy))], colors=[ROBOT_RGB], radii=0.02))

        for p in range(people):
            entity = f"world/people/{p}/true"
            if shown[p]:
                points = rr.Points3D(
                    truth[p], class_ids=TRUE_CLASS, keypoint_ids=self._keypoint_ids, radii=JOINT_RADIUS_M
                )
                log(entity, points)
            else:
                log(entity, rr.Clear(recursive=False))
        if observed is not None:
            self._log_observed(observed, people)
        if forecast is not None:
            self._log_forecast(forecast, forecast_valid, people)
        for name, value in (scalars or {}).items():
            if np.isfinite(value):
                log(f"metrics/{name}", rr.Scalars(float(value)))

    def _log_observed(self, observed: ObservedPeople, people: int) -> None:
        import rerun as rr

        keypoints = self._people_array("observed.keypoints", observed.keypoints)
        joint_valid = np.asarray(observed.joint_valid, dtype=bool)
        frame_valid = np.asarray(observed.frame_valid, dtype=bool)
        if keypoints.shape[0] != people or joint_valid.shape != keypoints.shape[:2] or frame_valid.shape != (people,):
            raise UptorSimError(
                f"observed: expected keypoints [{people}, J, 3], joint_valid [{people}, J], frame_valid [{people}] "
                f"(one row per person), found {list(keypoints.shape)}, {list(joint_valid.shape)}, "
                f"{list(frame_valid.shape)}"
            )
        seen = joint_valid & frame_valid[:, None]
        for p in range(people):
            entity = f"world/people/{p}/observed"
            if seen[p].any():
                points = rr.Points3D(
                    keypoints[p, seen[p]],
                    class_ids=OBSERVED_CLASS,
                    keypoint_ids=self._keypoint_ids[seen[p]],
                    radii=SENSED_RADIUS_M,
                )
                self.stream.log(entity, points)
            else:
                self.stream.log(entity, rr.Clear(recursive=False))

    def _log_forecast(self, forecast: np.ndarray, forecast_valid: np.ndarray | None, people: int) -> None:
        import rerun as rr

        future = self._people_array("forecast", forecast, axes="PT")
        valid = np.ones(len(future), bool) if forecast_valid is None else np.asarray(forecast_valid, dtype=bool)
        if len(future) != people or valid.shape != (people,):
            raise UptorSimError(
                f"forecast: expected one row per person ({people}), found forecast {list(future.shape)} and "
                f"forecast_valid {list(valid.shape)}"
            )
        horizon = future.shape[1]
        frames = _horizon_frames(horizon, self._pose_every)
        bones = future[:, frames][:, :, self._edges].reshape(people, -1, 2, 3)  # [P, S * E, 2, 3]
        bone_colors = np.repeat(_faded(FORECAST_RGB, len(frames)), len(self._edges), axis=0)
        root = _on_floor(future[:, :, self.skeleton.root, :2])  # [P, T, 3]
        steps = np.stack([root[:, :-1], root[:, 1:]], axis=2)  # [P, T - 1, 2, 3]
        step_colors = _faded(FORECAST_RGB, horizon - 1)
        for p in range(people):
            entity = f"world/people/{p}/forecast"
            if not valid[p]:
                self.stream.log(entity, rr.Clear(recursive=True))
                continue
            self.stream.log(f"{entity}/poses", rr.LineStrips3D(bones[p], colors=bone_colors, radii=LINE_RADIUS_M))
            self.stream.log(f"{entity}/root", rr.LineStrips3D(steps[p], colors=step_colors, radii=LINE_RADIUS_M))

    def log_env_step(
        self,
        step: int,
        observation: Mapping[str, np.ndarray],
        info: Mapping[str, Any],
        *,
        forecast: Forecast | TrackedForecast | np.ndarray | None = None,
        forecast_track_ids: np.ndarray | None = None,
        scalars: Mapping[str, float] | None = None,
    ) -> None:
        """Log one ``HumanNav-v0`` step from its observation and info, plus an optional forecast and scalars.

        ``forecast`` is a ``[N, T, J, 3]`` array or a predictor's :class:`Forecast` (undefined rows are not
        drawn) whose rows are people in the info's order or, with ``forecast_track_ids [N]``, the tracks with
        those ids; or a :class:`TrackedForecast` such as the controller's ``PeopleForecast``, which names its
        tracks itself. People without a forecast row have their forecast cleared. The time series
        ``clearance_m`` (``info["min_clearance_m"]``) and ``speed_mps`` (measured linear velocity) are always
        logged, beside ``scalars`` (e.g. an online forecast error).
        """
        people = int(info["num_people"])
        track_ids = np.asarray(info["people_track_ids"])[:people]
        keypoints, valid = (None, None) if forecast is None else _forecast_rows(forecast, forecast_track_ids, track_ids)
        velocity = np.asarray(info["robot_velocity"], dtype=np.float64)
        self.log_step(
            step,
            float(info["time_s"]),
            info["robot_pose"],
            np.asarray(info["people_keypoints"])[:people],
            active=np.asarray(info["people_active"])[:people],
            observed=sensor_view(observation, track_ids),
            forecast=keypoints,
            forecast_valid=valid,
            scalars={"clearance_m": float(info["min_clearance_m"]), "speed_mps": float(velocity[0]), **(scalars or {})},
        )


def _forecast_rows(
    forecast: Forecast | TrackedForecast | np.ndarray, forecast_track_ids: np.ndarray | None, track_ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A forecast's keypoints ``[P, T, J, 3]`` and validity ``[P]`` per person (see ``log_env_step``)."""
    if isinstance(forecast, Forecast):
        keypoints, valid, ids = forecast.keypoints, np.asarray(forecast.defined, dtype=bool), forecast_track_ids
    elif isinstance(forecast, np.ndarray):
        keypoints, valid, ids = forecast, np.ones(len(forecast), bool), forecast_track_ids
    else:
        keypoints, valid, ids = forecast.keypoints, np.ones(len(forecast.keypoints), bool), forecast.track_ids
    if ids is None:
        return np.asarray(keypoints), valid
    per_person, present = people_from_slots(keypoints, ids, track_ids)
    return per_person, people_from_slots(valid, ids, track_ids)[0] & present


class RerunRecorder:
    """A :class:`~uptor_sim.bench.closed_loop.Recorder` that records an episode of ``run_episode`` with rerun.

    It writes ``path`` (``.rrd``) and/or streams to a spawned viewer: the episode's world when it begins,
    then every control step with the controller's forecast and compute time (``controller_ms``), and the
    state after the last step without a decision. ``options`` go to :class:`EpisodeRecorder`.
    """

    def __init__(self, path: str | Path | None, *, spawn: bool = False, **options: Any) -> None:
        if path is None and not spawn:
            raise UptorSimError("RerunRecorder: give a path to write, spawn=True, or both")
        self.path = None if path is None else Path(path)
        self._spawn, self._options = spawn, options
        self._recorder: EpisodeRecorder | None = None

    def begin(self, scenario: Scenario) -> None:
        stream = open_recording(self.path, spawn=self._spawn)
        self._recorder = EpisodeRecorder.for_scenario(stream, scenario, **self._options)

    def record(self, step: int, observation: Mapping[str, Any], info: Mapping[str, Any], plan: PlanStep | None) -> None:
        if self._recorder is None:
            raise UptorSimError("RerunRecorder: record() before begin()")
        if plan is None:
            self._recorder.log_env_step(step, observation, info)
        else:
            scalars = {"controller_ms": plan.compute_s * 1e3}
            self._recorder.log_env_step(step, observation, info, forecast=plan.forecast, scalars=scalars)

    def end(self, result: EpisodeResult | None) -> None:
        """Finish the file (also when the episode raised)."""
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None


# --- one recorded episode --------------------------------------------------------------------------------


def record_episode(
    path: str | Path | None,
    scenario: str | Path | Scenario,
    predictor: str | Path | Any = "constant_velocity",
    seed: int = 0,
    drop_rate: float | None = None,
    *,
    spawn: bool = False,
    recorder_options: Mapping[str, Any] | None = None,
    **episode: Any,
) -> tuple[EpisodeResult, EpisodeTrace]:
    """Run the benchmark's episode (:func:`~uptor_sim.bench.closed_loop.run_episode`), recording it to ``path``.

    The same loop as the benchmark, with a :class:`RerunRecorder` (when ``path`` or ``spawn`` is given) and a
    :class:`~uptor_sim.viz.plots.TraceRecorder` attached, so the recording, the plot and the metrics are of
    one and the same episode. ``episode`` holds run_episode's keyword arguments (``sensor``, ``jitter``,
    ``time_limit_s``, ``config``, ``planner``, ...). Returns the episode's result and its trace.
    """
    from uptor_sim.bench.closed_loop import Recorders, run_episode

    trace = TraceRecorder()
    recorder = trace
    if path is not None or spawn:
        recorder = Recorders(RerunRecorder(path, spawn=spawn, **(recorder_options or {})), trace)
    result = run_episode(scenario, predictor, seed, drop_rate, recorder=recorder, **episode)
    return result, trace.trace()


# --- forecast windows ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Windows:
    """Test windows of ``uptor-sim evaluate``: observed, true and predicted joints, times and labels."""

    observed: np.ndarray  # [W, T_in, J, 3]
    observed_valid: np.ndarray  # [W, T_in]
    future: np.ndarray  # [W, T_out, J, 3]
    predicted: dict[str, np.ndarray]  # name -> [W, T_out, J, 3]
    times_s: np.ndarray | None  # [W, T_in + T_out] from the first observed frame, when the file has them
    labels: tuple[str, ...]  # [W]
    skeleton: Skeleton


def _skeleton_of(joint_names: np.ndarray | None, source: str) -> Skeleton:
    """The registered skeleton whose joint names are ``joint_names``."""
    names = () if joint_names is None else tuple(str(n) for n in joint_names)
    for name in registered_skeletons():
        if get_skeleton(name).names == names:
            return get_skeleton(name)
    raise DataFormatError(f"{source}: key 'joint_names' matches no registered skeleton; pass skeleton=")


def _read_windows(predictions: str | Path | Mapping[str, np.ndarray], skeleton: str | Skeleton | None) -> _Windows:
    """Load and check the arrays of a ``predictions.npz`` (or a mapping with its keys)."""
    if isinstance(predictions, Mapping):
        arrays, source = {k: np.asarray(v) for k, v in predictions.items()}, "predictions"
    else:
        source = str(predictions)
        try:
            with np.load(predictions, allow_pickle=False) as archive:
                arrays = {k: archive[k] for k in archive.files}
        except (OSError, ValueError) as exc:
            raise DataFormatError(f"{source}: cannot read as a predictions .npz archive: {exc}") from exc
    for key in ("observed", "observed_valid", "future"):
        if key not in arrays:
            raise DataFormatError(f"{source}: missing key {key!r}; found {sorted(arrays)}")
    observed, valid, future = arrays["observed"], arrays["observed_valid"], arrays["future"]
    if observed.ndim != 4 or future.ndim != 4 or valid.shape != observed.shape[:2]:
        raise DataFormatError(
            f"{source}: expected observed [W, T_in, J, 3], observed_valid [W, T_in], future [W, T_out, J, 3], "
            f"found {list(observed.shape)}, {list(valid.shape)}, {list(future.shape)}"
        )
    predicted = {
        k.removeprefix("pred_"): v.astype(np.float32) for k, v in sorted(arrays.items()) if k.startswith("pred_")
    }
    if future.shape[0] != observed.shape[0] or future.shape[2:] != observed.shape[2:]:
        raise DataFormatError(
            f"{source}: key 'future': expected shape [{observed.shape[0]}, T_out, {observed.shape[2]}, 3] like "
            f"'observed', found {list(future.shape)}"
        )
    for name, joints in predicted.items():
        if joints.shape != future.shape:
            raise DataFormatError(
                f"{source}: key 'pred_{name}': expected shape {list(future.shape)}, found {list(joints.shape)}"
            )
    chosen = get_skeleton(skeleton) if skeleton is not None else _skeleton_of(arrays.get("joint_names"), source)
    if chosen.num_joints != observed.shape[2]:
        raise DataFormatError(
            f"{source}: {observed.shape[2]} joints, but skeleton {chosen.name!r} has {chosen.num_joints}"
        )
    times = None
    if "observed_times" in arrays and "future_times" in arrays:
        times = np.concatenate([arrays["observed_times"], arrays["future_times"]], axis=1).astype(np.float64)
        times -= times[:, :1]
    count = observed.shape[0]
    clips = arrays.get("window_clip", np.full(count, "?"))
    starts = arrays.get("window_start_s", np.full(count, np.nan))
    labels = tuple(f"{clip} from {start:.2f} s" for clip, start in zip(clips, starts, strict=True))
    return _Windows(
        observed.astype(np.float32), valid.astype(bool), future.astype(np.float32), predicted, times, labels, chosen
    )


def record_forecast_windows(
    path: str | Path | None,
    predictions: str | Path | Mapping[str, np.ndarray],
    window_indices: Sequence[int],
    *,
    skeleton: str | Skeleton | None = None,
    spawn: bool = False,
    spacing_m: float = 2.5,
) -> Path | None:
    """Record the observed, true and predicted skeletons of chosen test windows to ``path`` (``.rrd``) and/or a viewer.

    ``predictions`` is ``uptor-sim evaluate``'s ``predictions.npz`` (or a mapping of its arrays):
    ``observed [W, T_in, J, 3]``, ``observed_valid [W, T_in]``, ``future [W, T_out, J, 3]``, one
    ``pred_<name> [W, T_out, J, 3]`` per predictor, and optionally ``joint_names`` (to find the skeleton when
    ``skeleton`` is not given), ``observed_times``/``future_times``, ``window_clip``, ``window_start_s``.
    Window ``w`` is logged under ``forecasts/<w>/`` (``observed``, ``true``, ``predicted/<name>``, each
    prediction and the truth with a ``root_path``); the k-th chosen window is moved so that its last valid
    observed root stands at ``(0, k * spacing_m)``.
    Timeline ``frame`` counts the observed then the future frames, one step per frame; ``window_time`` is
    seconds from the window's first observed frame. Dropped observed frames log a clear (no keypoints).
    """
    import rerun as rr

    if path is None and not spawn:
        raise UptorSimError("record_forecast_windows: give a path, spawn=True, or both")
    data = _read_windows(predictions, skeleton)
    count = data.observed.shape[0]
    chosen = np.asarray(window_indices, dtype=np.int64).reshape(-1)
    if chosen.size == 0 or chosen.min() < 0 or chosen.max() >= count:
        raise UptorSimError(f"window_indices: expected indices in [0, {count}), found {chosen.tolist()}")
    t_in, t_out = data.observed.shape[1], data.future.shape[1]
    frames = np.arange(t_in + t_out)
    # one annotation class per role: 0 observed, 1 true, then the predictors
    labels = ["observed", "true", *data.predicted]
    entities = ["observed", "true", *(f"predicted/{name}" for name in data.predicted)]
    colors = [OBSERVED_RGB, TRUE_RGB, *(PREDICTOR_RGB[k % len(PREDICTOR_RGB)] for k in range(len(data.predicted)))]
    root = data.skeleton.root

    stream = open_recording(path, spawn=spawn)
    stream.send_blueprint(_forecast_blueprint())
    context = skeleton_annotation(data.skeleton, list(zip(range(len(labels)), labels, colors, strict=True)))
    stream.log("forecasts", rr.ViewCoordinates.RIGHT_HAND_Z_UP, context, static=True)
    for k, w in enumerate(chosen):
        valid = data.observed_valid[w]
        anchor = data.observed[w, np.flatnonzero(valid)[-1] if valid.any() else -1, root, :2]
        shift = np.array([-anchor[0], k * spacing_m - anchor[1], 0.0], dtype=np.float32)
        joints_of = [data.observed[w], data.future[w], *(p[w] for p in data.predicted.values())]
        for class_id, (entity, joints, rgb) in enumerate(zip(entities, joints_of, colors, strict=True)):
            moved, is_observed = joints + shift, class_id == 0
            at = frames[:t_in] if is_observed else frames[t_in:]
            times = None if data.times_s is None else data.times_s[w, at]
            _send_skeletons(
                stream, f"forecasts/{w}/{entity}", moved, valid if is_observed else None, at, times, class_id
            )
            if not is_observed:  # root paths; the true one carries the window's label
                label = [f"window {w}: {data.labels[w]}"] if class_id == 1 else None
                strip = rr.LineStrips3D(
                    [_on_floor(moved[:, root, :2])], colors=[rgb], radii=LINE_RADIUS_M, labels=label
                )
                stream.log(f"forecasts/{w}/{entity}/root_path", strip, static=True)
    stream.flush()
    stream.disconnect()
    return None if path is None else Path(path)


def _forecast_blueprint() -> rrb.Blueprint:
    """A 3D view of every recorded window."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Spatial3DView(origin="forecasts", name="forecast windows"), collapse_panels=False)


def _send_skeletons(
    stream: rr.RecordingStream,
    entity: str,
    joints: np.ndarray,
    valid: np.ndarray | None,
    frames: np.ndarray,
    times_s: np.ndarray | None,
    class_id: int,
) -> None:
    """Send one skeleton per frame (``joints [T, J, 3]``) as columns; frames not ``valid [T]`` send a clear."""
    import rerun as rr

    count, num_joints = joints.shape[:2]
    valid = np.ones(count, bool) if valid is None else valid

    def index(mask: np.ndarray) -> list[Any]:
        columns = [rr.TimeColumn("frame", sequence=frames[mask])]
        if times_s is not None:
            columns.append(rr.TimeColumn("window_time", duration=times_s[mask]))
        return columns

    shown = int(valid.sum())
    if shown:
        points = rr.Points3D.columns(
            positions=joints[valid].reshape(-1, 3),
            class_ids=np.full(shown * num_joints, class_id, dtype=np.uint16),
            keypoint_ids=np.tile(np.arange(num_joints, dtype=np.uint16), shown),
            radii=np.full(shown * num_joints, SENSED_RADIUS_M, dtype=np.float32),
        ).partition(np.full(shown, num_joints))
        stream.send_columns(entity, indexes=index(valid), columns=points)
    if shown < count:
        stream.send_columns(
            entity, indexes=index(~valid), columns=rr.Clear.columns(is_recursive=[False] * (count - shown))
        )

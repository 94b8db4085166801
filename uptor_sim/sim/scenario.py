"""Scenario files: the arena, the robot's task and limits, the replayed people and the sensor, validated on load.

A scenario is a YAML file (``scenarios/*.yaml``) or a mapping with the fields of :class:`Scenario`;
``docs/simulation.md`` documents the schema and its frames. :func:`load_scenario` validates it and
raises :class:`~uptor_sim.errors.ScenarioError` naming the file and the field path of every problem.
:func:`random_scenario` draws interaction scenarios (crossing, head-on, overtaking, groups) from the
locomotion catalog's train or test split, so that planners can be trained and tested on different people.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from uptor_sim.errors import ScenarioError
from uptor_sim.motion.clip import MotionClip
from uptor_sim.sim.humans import (
    CLIP_CACHE_SIZE,
    ReplayedPerson,
    cached_catalog,
    cached_data_root,
    load_clip_ref,
    placed_person,
)
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M
from uptor_sim.sim.sensor import SensorConfig

__all__ = [
    "Arena",
    "Box",
    "Cylinder",
    "Goal",
    "PersonConfig",
    "Placement",
    "Pose2D",
    "RobotConfig",
    "Scenario",
    "dump_scenario",
    "load_scenario",
    "random_scenario",
]

DEFAULT_SENSOR_PRESET = "kinect-metrabs"
CLIP_SUFFIXES = (".bvh", ".amc", ".npy", ".npz")
_CLIP_ID = re.compile(r"^[a-z][a-z0-9_]*:[^\s/\\]+$")
OnEnd = Literal["hold", "loop", "vanish"]
SkeletonChoice = Literal["nav17", "native"]


class _Model(BaseModel):
    """Strict, immutable base: unknown keys and non-finite numbers (NaN, inf) are errors, never passed on."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# --- arena ----------------------------------------------------------------------------------------


class Box(_Model):
    """A static box standing on the floor: centre ``(x, y)`` in metres, yaw, full extents ``size_m``."""

    x: float
    y: float
    yaw_rad: float = 0.0
    size_m: tuple[float, float, float] = Field(description="full extents along its own x, y and z")

    @field_validator("size_m")
    @classmethod
    def _positive(cls, size: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(size) <= 0:
            raise ValueError(f"every extent must be positive, found {list(size)}")
        return size


class Cylinder(_Model):
    """A static upright cylinder standing on the floor: axis at ``(x, y)`` in metres."""

    x: float
    y: float
    radius_m: float = Field(gt=0)
    height_m: float = Field(1.0, gt=0)


class Arena(_Model):
    """A rectangular floor centred on the origin, optionally walled, with static obstacles."""

    size_m: tuple[float, float] = Field((12.0, 12.0), description="extent along world x and y")
    walls: bool = True
    wall_height_m: float = Field(1.2, gt=0)
    wall_thickness_m: float = Field(0.1, gt=0)
    boxes: tuple[Box, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()

    @field_validator("size_m")
    @classmethod
    def _positive(cls, size: tuple[float, float]) -> tuple[float, float]:
        if min(size) <= 0:
            raise ValueError(f"both extents must be positive, found {list(size)}")
        return size

    def contains(self, x: float, y: float, margin_m: float = 0.0) -> bool:
        """Whether ``(x, y)`` lies inside the floor, at least ``margin_m`` from its edges."""
        half_x, half_y = self.size_m[0] / 2 - margin_m, self.size_m[1] / 2 - margin_m
        return abs(x) <= half_x and abs(y) <= half_y

    def obstacle_within(self, x: float, y: float, margin_m: float) -> str | None:
        """The field path of the first obstacle closer than ``margin_m`` to ``(x, y)`` (or containing it), if any."""
        for k, box in enumerate(self.boxes):
            cos, sin = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
            dx, dy = x - box.x, y - box.y
            local = np.abs([cos * dx + sin * dy, -sin * dx + cos * dy]) - np.asarray(box.size_m[:2]) / 2
            if math.hypot(*np.maximum(local, 0.0)) + min(float(local.max()), 0.0) < margin_m:
                return f"arena.boxes[{k}]"
        for k, cylinder in enumerate(self.cylinders):
            if math.hypot(x - cylinder.x, y - cylinder.y) - cylinder.radius_m < margin_m:
                return f"arena.cylinders[{k}]"
        return None


# --- robot ----------------------------------------------------------------------------------------


class Pose2D(_Model):
    """A planar pose: position in metres, yaw in radians (0 faces world +x, counter-clockwise positive)."""

    x: float
    y: float
    yaw_rad: float = 0.0


class Goal(_Model):
    """A goal position in metres."""

    x: float
    y: float


class RobotConfig(_Model):
    """The robot's task (start pose, goal) and its speed and acceleration limits."""

    start: Pose2D
    goal: Goal
    goal_tolerance_m: float = Field(0.3, gt=0)
    max_speed_mps: float = Field(1.0, gt=0, le=3.0)
    max_reverse_speed_mps: float = Field(0.3, ge=0, le=3.0)
    max_angular_speed_radps: float = Field(1.5, gt=0, le=10.0)
    max_linear_accel_mps2: float = Field(1.0, gt=0)
    max_angular_accel_radps2: float = Field(3.0, gt=0)


# --- people ---------------------------------------------------------------------------------------


class Placement(_Model):
    """Where a person's root path begins, in metres, and their initial direction of travel in radians."""

    x: float
    y: float
    heading_rad: float = 0.0


class PersonConfig(_Model):
    """One replayed person: which clip, on which skeleton, where, when, how fast, and what happens at its end."""

    clip: str = Field(description="a catalog id such as 'cmu:07_01', or a motion file path (relative: data root)")
    skeleton: SkeletonChoice = "nav17"
    placement: Placement
    time_offset_s: float = Field(0.0, description="sim time at which clip time 0 plays; negative enters mid-clip")
    speed_scale: float = Field(1.0, gt=0, le=3.0, description="playback speed factor")
    on_end: OnEnd = "hold"

    @field_validator("clip")
    @classmethod
    def _clip_reference(cls, clip: str) -> str:
        if clip.lower().endswith(CLIP_SUFFIXES) or _CLIP_ID.match(clip):
            return clip
        raise ValueError(
            f"expected a catalog id such as 'cmu:07_01' or a path ending in {', '.join(CLIP_SUFFIXES)}, found {clip!r}"
        )


# --- scenario -------------------------------------------------------------------------------------


def _merged(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``overrides``, merging nested mappings key by key."""
    merged = dict(base)
    for key, value in overrides.items():
        nested = isinstance(value, Mapping) and isinstance(merged.get(key), Mapping)
        merged[key] = _merged(merged[key], value) if nested else value
    return merged


class Scenario(_Model):
    """A complete, validated scenario; see ``docs/simulation.md`` for the YAML schema."""

    name: str = "unnamed"
    description: str = ""
    arena: Arena = Field(default_factory=Arena)
    robot: RobotConfig
    people: tuple[PersonConfig, ...] = ()
    sensor: SensorConfig = Field(default_factory=lambda: SensorConfig.preset(DEFAULT_SENSOR_PRESET))
    control_rate_hz: float = Field(10.0, gt=0, le=1000)
    physics_timestep_s: float = Field(0.01, gt=0, le=0.02)
    time_limit_s: float = Field(30.0, gt=0)
    seed: int = Field(0, ge=0)

    @field_validator("sensor", mode="before")
    @classmethod
    def _sensor_from_preset(cls, value: Any) -> Any:
        """Accept a preset name or ``{preset: name, <overrides>}`` beside a full field mapping."""
        if isinstance(value, str):
            return SensorConfig.preset(value)
        if isinstance(value, Mapping) and "preset" in value:
            overrides = {k: v for k, v in value.items() if k != "preset"}
            return _merged(SensorConfig.preset(value["preset"]).model_dump(), overrides)
        return value

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        steps = 1.0 / (self.control_rate_hz * self.physics_timestep_s)
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ValueError(
                f"control period 1/{self.control_rate_hz} s is not a whole number of physics steps of "
                f"{self.physics_timestep_s} s (found {steps:.4g})"
            )
        if self.arena.walls:
            for field, point in (("start", self.robot.start), ("goal", self.robot.goal)):
                if not self.arena.contains(point.x, point.y, FOOTPRINT_RADIUS_M):
                    raise ValueError(
                        f"robot.{field} ({point.x}, {point.y}) must lie inside the walls of the "
                        f"{self.arena.size_m[0]} x {self.arena.size_m[1]} m arena with {FOOTPRINT_RADIUS_M} m to spare"
                    )
        # The robot's footprint must start clear of every obstacle, and fit at the goal within its tolerance.
        goal_margin_m = max(0.0, FOOTPRINT_RADIUS_M - self.robot.goal_tolerance_m)
        for field, point, margin_m in (
            ("start", self.robot.start, FOOTPRINT_RADIUS_M),
            ("goal", self.robot.goal, goal_margin_m),
        ):
            obstacle = self.arena.obstacle_within(point.x, point.y, margin_m)
            if obstacle is not None:
                raise ValueError(
                    f"robot.{field} ({point.x}, {point.y}) is inside or within {margin_m:.2f} m of {obstacle}: "
                    "the robot's footprint does not fit there"
                )
        return self

    @property
    def physics_steps_per_control(self) -> int:
        """How many physics steps make one control step."""
        return round(1.0 / (self.control_rate_hz * self.physics_timestep_s))

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_rate_hz


# --- loading --------------------------------------------------------------------------------------


def _field_path(loc: tuple[int | str, ...]) -> str:
    """``('people', 1, 'placement', 'x')`` -> ``people[1].placement.x``."""
    path = ""
    for part in loc:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return path or "<root>"


def _describe(error: Mapping[str, Any]) -> str:
    """One pydantic error as ``path: problem, found value``."""
    message = str(error["msg"]).removeprefix("Value error, ")
    message = message[:1].lower() + message[1:]
    found = "" if error["type"] in ("missing", "value_error") else f", found {error['input']!r}"
    return f"{_field_path(tuple(error['loc']))}: {message}{found[:120]}"


def _validate(spec: Any, where: str) -> Scenario:
    if not isinstance(spec, Mapping):
        raise ScenarioError(f"{where}: expected a mapping of scenario fields, found {type(spec).__name__}")
    try:
        return Scenario.model_validate(spec)
    except ValidationError as exc:
        raise ScenarioError(f"{where}: " + "; ".join(_describe(e) for e in exc.errors())) from None


def load_scenario(source: str | Path | Mapping[str, Any] | Scenario) -> Scenario:
    """A validated :class:`Scenario` from a YAML file, a mapping, or a scenario (returned unchanged).

    A scenario file without a ``name`` is named after its file stem.
    """
    if isinstance(source, Scenario):
        return source
    if isinstance(source, Mapping):
        return _validate(source, f"scenario {source.get('name', '<unnamed>')!r}")
    path = Path(source)
    try:
        spec = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: expected a UTF-8 YAML text file, found binary data at byte {exc.start}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}: " if mark is not None else ""
        raise ScenarioError(f"{path}: {line}invalid YAML ({getattr(exc, 'problem', None) or exc})") from None
    if isinstance(spec, dict) and "name" not in spec:
        spec = {"name": path.stem, **spec}
    return _validate(spec, str(path))


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML text that :func:`load_scenario` reads back to an equal scenario."""
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)


# --- random scenarios -------------------------------------------------------------------------------

Kind = Literal["crossing", "head_on", "overtaking", "group", "mixed"]
_KINDS = ("crossing", "head_on", "overtaking", "group", "mixed")
_PEOPLE_RANGE = {"crossing": (1, 3), "head_on": (1, 2), "overtaking": (1, 1), "group": (2, 4), "mixed": (3, 5)}
_ACTIVITIES = {
    "crossing": frozenset({"walk", "jog", "run", "turn"}),
    "head_on": frozenset({"walk", "jog", "turn"}),
    "overtaking": frozenset({"walk"}),
    "group": frozenset({"walk"}),
}
_MIN_TRAVEL_M = 1.5
_GROUP_SPACING_M = 0.75
_ARENA_MARGIN_M = 1.5
_NOMINAL_SPEED_FRACTION = 0.6  # the robot's assumed cruise speed when timing encounters


def _locomotion_clips(split: str, activities: frozenset[str]) -> tuple[str, ...]:
    """The ids of the locomotion clips of ``split`` doing one of ``activities``, in catalog order."""
    ids = _locomotion_clips_at(str(cached_data_root()), split, activities)
    if not ids:
        raise ScenarioError(
            f"random_scenario: the {split!r} catalog split has no clips of activity {sorted(activities)}"
        )
    return ids


@functools.lru_cache(maxsize=32)
def _locomotion_clips_at(root: str, split: str, activities: frozenset[str]) -> tuple[str, ...]:
    """:func:`_locomotion_clips` under one data root, listed once (every encounter of every reset asks)."""
    entries = cached_catalog(root)
    return tuple(e.clip_id for e in entries if e.locomotion and e.split == split and e.activity in activities)


def _draw_clip(rng: np.random.Generator, clip_ids: Sequence[str]) -> str:
    """A clip id whose root travels at least ``_MIN_TRAVEL_M``, drawn uniformly (redrawn when too short)."""
    for _ in range(50):
        clip_id = clip_ids[int(rng.integers(len(clip_ids)))]
        if load_clip_ref(clip_id).distance_travelled_m() >= _MIN_TRAVEL_M:
            return clip_id
    raise ScenarioError(f"random_scenario: no clip among {len(clip_ids)} travels {_MIN_TRAVEL_M} m or more")


_ORIGIN = Placement(x=0.0, y=0.0, heading_rad=0.0)


@functools.lru_cache(maxsize=CLIP_CACHE_SIZE)
def _at_origin(clip: MotionClip) -> ReplayedPerson:
    """The clip's person placed at the origin heading along +x, at its own speed: the root path that
    :func:`_through` moves and turns, kept per clip (random scenarios draw the same clips again and again)."""
    return ReplayedPerson(clip, _ORIGIN)


def _rotate(x: float, y: float, yaw_rad: float) -> tuple[float, float]:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * x - s * y, s * x + c * y


def _through(
    clip_id: str,
    point: tuple[float, float],
    heading_rad: float,
    meet_s: float,
    rng: np.random.Generator,
    speed_scale: float = 1.0,
) -> dict[str, Any]:
    """A person whose root passes ``point`` at sim time ``meet_s``, travelling along ``heading_rad`` at its start."""
    clip = load_clip_ref(clip_id)
    # an overtaker's speed is drawn anew each time: its person would only crowd the cache out
    local = _at_origin(clip) if speed_scale == 1.0 else ReplayedPerson(clip, _ORIGIN, speed_scale=speed_scale)
    clip_s = min(float(rng.uniform(0.3, 0.7)) * local.duration_s, meet_s * speed_scale)
    along = local.joints_at(clip_s / speed_scale)[local.skeleton.root]
    dx, dy = _rotate(float(along[0]), float(along[1]), heading_rad)
    return {
        "clip": clip_id,
        "placement": {"x": point[0] - dx, "y": point[1] - dy, "heading_rad": heading_rad},
        "time_offset_s": meet_s - clip_s / speed_scale,
        "speed_scale": speed_scale,
        "on_end": "hold",
    }


def _encounter(
    kind: str, rng: np.random.Generator, split: str, length_m: float, speed_mps: float, count: int
) -> list[dict[str, Any]]:
    """People for one encounter of ``kind`` with a robot driving from (0, 0) along +x for ``length_m``."""
    clips = _locomotion_clips(split, _ACTIVITIES[kind])
    if kind == "overtaking":
        ahead_m = float(rng.uniform(1.5, 2.5))
        heading = float(rng.normal(0.0, 0.05))
        person = _through(_draw_clip(rng, clips), (ahead_m, 0.0), heading, 0.0, rng, float(rng.uniform(0.5, 0.7)))
        return [person]
    along_m = float(rng.uniform(0.35, 0.65)) * length_m
    meet_s = along_m / speed_mps * float(rng.uniform(0.8, 1.2))
    if kind == "head_on":
        heading = math.pi + float(rng.normal(0.0, 0.1))
        lateral_m = float(rng.uniform(-0.3, 0.3))
    else:  # crossing and group: across the robot's line, from its left or its right
        heading = float(rng.choice([-1.0, 1.0])) * math.pi / 2 + float(rng.normal(0.0, 0.25))
        lateral_m = 0.0
    people = []
    for slot in range(count):
        # side by side across the direction of travel, centred on the meeting point
        offset_m = (slot - (count - 1) / 2) * _GROUP_SPACING_M
        ox, oy = _rotate(0.0, offset_m, heading)
        jitter_s = float(rng.normal(0.0, 0.15)) if count > 1 else 0.0
        point = (along_m + ox, lateral_m + oy)
        people.append(_through(_draw_clip(rng, clips), point, heading, max(0.0, meet_s + jitter_s), rng))
    return people


def random_scenario(
    rng: np.random.Generator,
    kind: Kind = "mixed",
    split: Literal["train", "test"] = "train",
    num_people: int | None = None,
) -> Scenario:
    """A scenario whose people cross, meet, walk ahead of or pass the robot on its way to the goal.

    Clips come from the locomotion catalog's ``split`` (train and test hold different people). The
    robot drives 6 to 9 m; every person is placed so that their root path meets the robot's start-goal
    line near the time the robot gets there; the layout is rotated by a random yaw and the walled arena
    sized to hold every path. ``num_people`` defaults to a range typical of ``kind``.
    """
    if kind not in _KINDS:
        raise ScenarioError(f"random_scenario: unknown kind {kind!r}; expected one of {', '.join(_KINDS)}")
    if split not in ("train", "test"):
        raise ScenarioError(f"random_scenario: unknown split {split!r}; expected train or test")
    low, high = _PEOPLE_RANGE[kind]
    count = int(rng.integers(low, high + 1)) if num_people is None else int(num_people)
    if count < 0:
        raise ScenarioError(f"random_scenario: num_people must be >= 0, found {count}")
    max_speed_mps = float(RobotConfig.model_fields["max_speed_mps"].default)
    length_m = float(rng.uniform(6.0, 9.0))
    speed_mps = _NOMINAL_SPEED_FRACTION * max_speed_mps
    if kind == "group":
        people = _encounter("group", rng, split, length_m, speed_mps, count) if count else []
    else:
        kinds = [
            str(rng.choice(["crossing", "head_on", "overtaking"])) if kind == "mixed" else kind for _ in range(count)
        ]
        people = [p for k in kinds for p in _encounter(k, rng, split, length_m, speed_mps, 1)]
    return _laid_out(rng, kind, people, length_m, max_speed_mps)


def _laid_out(
    rng: np.random.Generator, kind: str, people: list[dict[str, Any]], length_m: float, max_speed_mps: float
) -> Scenario:
    """Centre the robot's line on the origin, rotate everything by a random yaw, and size the arena to fit."""
    yaw = float(rng.uniform(-math.pi, math.pi))
    shift = -length_m / 2

    def moved(x: float, y: float) -> tuple[float, float]:
        return _rotate(x + shift, y, yaw)

    for person in people:
        place = person["placement"]
        place["x"], place["y"] = moved(place["x"], place["y"])
        place["heading_rad"] = math.remainder(place["heading_rad"] + yaw, math.tau)
    start, goal = moved(0.0, 0.0), moved(length_m, 0.0)
    time_limit_s = round(2.5 * length_m / max_speed_mps + 5.0, 1)
    extent = [abs(c) for c in (*start, *goal)]
    for person in people:
        replay = placed_person(  # the person People.from_scenario will place again, built once
            load_clip_ref(person["clip"]),
            Placement(**person["placement"]),
            time_offset_s=person["time_offset_s"],
            speed_scale=person["speed_scale"],
        )
        extent.append(float(np.abs(replay.root_path_xy()).max()))
    half = math.ceil(max(extent) + _ARENA_MARGIN_M)
    spec = {
        "name": f"random-{kind}",
        "description": f"random {kind} scenario with {len(people)} people",
        "arena": {"size_m": (2.0 * half, 2.0 * half), "walls": True},
        "robot": {"start": {"x": start[0], "y": start[1], "yaw_rad": yaw}, "goal": {"x": goal[0], "y": goal[1]}},
        "people": people,
        "time_limit_s": time_limit_s,
        "seed": int(rng.integers(2**31)),
    }
    return _validate(spec, "random_scenario")

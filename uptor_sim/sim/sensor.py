"""A robot-mounted 3D keypoint sensor: what a pose estimator on the robot reports about the people around it.

The sensor turns true joint positions into detections the way a camera plus a 3D human pose estimator
would: at its own rate with timestamp jitter, only inside its field of view and range, not through walls,
obstacles or other people (ray casts in the MuJoCo scene), with Gaussian noise that grows with distance,
whole-frame drops that come in bursts (a two-state Markov chain), per-joint dropouts, latency and
persistent track ids. Keypoints are reported in the world frame (z up, metres).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from uptor_sim.errors import ScenarioError

__all__ = [
    "SENSOR_PRESETS",
    "KeypointSensor",
    "RayOccluder",
    "SensorConfig",
    "SensorFrame",
    "SensorHistory",
    "SensorMount",
    "sensor_pose",
]


class SensorMount(BaseModel):
    """Where the sensor sits on the robot, in the robot's base frame (x forward, y left, z up)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    height_m: float = Field(1.0, ge=0.0, description="height of the optical centre above the floor")
    forward_m: float = Field(0.1, description="offset along the robot's heading from its centre")
    lateral_m: float = Field(0.0, description="offset to the robot's left from its centre")
    yaw_deg: float = Field(0.0, ge=-180.0, le=180.0, description="viewing direction relative to the heading")


class SensorConfig(BaseModel):
    """Every setting of the keypoint sensor; ``SensorConfig.preset(name)`` gives the named presets."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    rate_hz: float = Field(15.0, gt=0.0, le=1000.0, description="nominal capture rate, independent of control")
    timestamp_jitter_s: float = Field(
        0.0, ge=0.0, description="std of the Gaussian offset of each capture time from its nominal tick"
    )
    latency_s: float = Field(0.0, ge=0.0, description="delay from capture until the frame is available")
    fov_deg: float = Field(360.0, gt=0.0, le=360.0, description="horizontal field of view, centred on the mount")
    vertical_fov_deg: float = Field(
        180.0, gt=0.0, le=180.0, description="vertical field of view, centred on the horizontal plane"
    )
    range_m: float = Field(1000.0, gt=0.0, description="largest distance from the sensor at which joints are seen")
    mount: SensorMount = Field(default_factory=SensorMount, description="pose of the sensor on the robot")
    occlusion: bool = Field(False, description="hide joints behind walls, obstacles and other people (ray casts)")
    noise_sigma_m: float = Field(0.0, ge=0.0, description="std of per-joint Gaussian noise (each axis) at 0 m")
    noise_sigma_per_m: float = Field(0.0, ge=0.0, description="growth of that std per metre of range")
    drop_rate: float = Field(0.0, ge=0.0, lt=1.0, description="stationary probability that a whole frame is lost")
    mean_burst_frames: float | None = Field(
        None,
        ge=1.0,
        description="mean length of a run of lost frames; None for independent drops (1 / (1 - drop_rate))",
    )
    joint_dropout: float = Field(0.0, ge=0.0, lt=1.0, description="probability that a visible joint is missing")
    min_visible_joints: int = Field(1, ge=1, description="fewest visible joints for a person to be detected")
    skeleton: Literal["nav17", "native"] = Field("nav17", description="output skeleton: nav17 or the clip's own")

    @model_validator(mode="after")
    def _burst_is_feasible(self) -> SensorConfig:
        """A Markov chain with this drop rate and mean burst length exists only if p(keep -> drop) <= 1."""
        if self.mean_burst_frames is not None and self.drop_rate > 0.0:
            limit = self.mean_burst_frames / (1.0 + self.mean_burst_frames)
            if self.drop_rate > limit:
                raise ValueError(
                    f"drop_rate {self.drop_rate} is unreachable with mean_burst_frames {self.mean_burst_frames} "
                    f"(at most {limit:.3f}: raise mean_burst_frames or lower drop_rate)"
                )
        return self

    @property
    def drop_transition_probabilities(self) -> tuple[float, float]:
        """``(p(keep -> drop), p(drop -> keep))`` of the two-state chain for ``drop_rate`` and the burst length."""
        if self.drop_rate == 0.0:
            return 0.0, 1.0
        burst = 1.0 / (1.0 - self.drop_rate) if self.mean_burst_frames is None else self.mean_burst_frames
        leave_drop = 1.0 / burst
        return self.drop_rate * leave_drop / (1.0 - self.drop_rate), leave_drop

    @classmethod
    def preset(cls, name: str) -> SensorConfig:
        """The named preset: ``perfect``, ``full-view``, ``kinect-metrabs``, ``ring-360`` or ``degraded``."""
        try:
            return cls(**_PRESETS[name])
        except KeyError:
            raise ScenarioError(f"sensor preset: unknown name {name!r}; expected one of {sorted(_PRESETS)}") from None

    @classmethod
    def from_spec(cls, spec: str | dict[str, Any] | SensorConfig, where: str = "sensor") -> SensorConfig:
        """A config from a preset name, ``{preset: name, **overrides}``, a plain field mapping or a config."""
        if isinstance(spec, SensorConfig):
            return spec
        if isinstance(spec, str):
            return cls.preset(spec)
        if not isinstance(spec, dict):
            raise ScenarioError(f"{where}: expected a preset name or a mapping, found {type(spec).__name__}")
        fields = dict(spec)
        preset = fields.pop("preset", None)
        base = cls.preset(preset).model_dump() if preset is not None else {}
        if isinstance(fields.get("mount"), dict):
            fields["mount"] = {**base.get("mount", {}), **fields["mount"]}
        try:
            return cls(**{**base, **fields})
        except ValidationError as exc:
            problems = "; ".join(
                f"{where}.{'.'.join(str(p) for p in err['loc']) or '<root>'}: {err['msg']}" for err in exc.errors()
            )
            raise ScenarioError(problems) from None


# A monocular RGB camera with a MeTRAbs-style 3D pose estimator on a mobile base: ~15 Hz inference with
# scheduling jitter, ~120 ms pipeline latency, a 100 x 65 deg lens, depth error that grows with range,
# occasional missed detections that cluster in short bursts (motion blur, tracker loss) and missing joints.
_KINECT_METRABS: dict[str, Any] = {
    "rate_hz": 15.0,
    "timestamp_jitter_s": 0.004,
    "latency_s": 0.12,
    "fov_deg": 100.0,
    "vertical_fov_deg": 65.0,
    "range_m": 8.0,
    "mount": {"height_m": 1.0, "forward_m": 0.1},
    "occlusion": True,
    "noise_sigma_m": 0.03,
    "noise_sigma_per_m": 0.01,
    "drop_rate": 0.05,
    "mean_burst_frames": 3.0,
    "joint_dropout": 0.05,
    "min_visible_joints": 4,
}

_PRESETS: dict[str, dict[str, Any]] = {
    # Ground truth at the control protocol's 10 Hz: every joint of every person, no delay, no loss.
    "perfect": {"rate_hz": 10.0},
    "kinect-metrabs": _KINECT_METRABS,
    # kinect-metrabs with perception's reach removed: everyone is in view all around, at any distance and
    # through anything, while the pipeline's noise, latency, timestamp jitter, frame drops and missing joints
    # stay. It isolates prediction from what a forward-facing, occluded sensor cannot see.
    "full-view": {
        **_KINECT_METRABS,
        "fov_deg": 360.0,
        "vertical_fov_deg": 180.0,
        "range_m": 1000.0,
        "occlusion": False,
    },
    # A ring of four wide-angle RGB cameras (about 100 x 65 deg each, overlapping) around a mast above the
    # robot's centre, with one MeTRAbs-style pose estimator over all four images and the detections fused
    # into one frame: 360 deg around, still occluded by walls, obstacles and people (the cameras are a
    # few centimetres from the mast, so one viewpoint stands for them), 6 m of useful range with smaller
    # pixels per person than one camera, 10 Hz and ~180 ms for four images and the fusion, a little more
    # depth noise, the same bursty missed detections and slightly more missing joints at the seams.
    "ring-360": {
        **_KINECT_METRABS,
        "rate_hz": 10.0,
        "timestamp_jitter_s": 0.006,
        "latency_s": 0.18,
        "fov_deg": 360.0,
        "range_m": 6.0,
        "mount": {"height_m": 1.1, "forward_m": 0.0},
        "noise_sigma_m": 0.035,
        "noise_sigma_per_m": 0.015,
        "joint_dropout": 0.08,
    },
    # A struggling pipeline: slow, late, narrow, noisy, and losing a quarter of its frames in long bursts.
    "degraded": {
        "rate_hz": 8.0,
        "timestamp_jitter_s": 0.015,
        "latency_s": 0.25,
        "fov_deg": 70.0,
        "vertical_fov_deg": 50.0,
        "range_m": 5.0,
        "mount": {"height_m": 1.0, "forward_m": 0.1},
        "occlusion": True,
        "noise_sigma_m": 0.06,
        "noise_sigma_per_m": 0.03,
        "drop_rate": 0.25,
        "mean_burst_frames": 6.0,
        "joint_dropout": 0.15,
        "min_visible_joints": 6,
    },
}


SENSOR_PRESETS = tuple(_PRESETS)  # every preset name, for ``SensorConfig.preset`` and the benchmark's --sensors


@dataclass(frozen=True)
class SensorFrame:
    """One capture of the sensor: world-frame keypoints of every person at the capture time ``time_s``."""

    time_s: float
    keypoints: np.ndarray  # [P, J, 3] float32, metres, world frame; zero where not valid
    joint_valid: np.ndarray  # [P, J] bool
    frame_valid: np.ndarray  # [P] bool: the person was detected in this frame
    track_ids: np.ndarray  # [P] int64: persistent id of each person's track, -1 until first detected


def sensor_pose(mount: SensorMount, robot_xy_m: np.ndarray, robot_yaw_rad: float) -> tuple[np.ndarray, float]:
    """World position ``[3]`` and viewing yaw (rad) of a sensor on a robot at ``robot_xy_m`` heading ``yaw``."""
    yaw = float(robot_yaw_rad)
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = float(robot_xy_m[0]), float(robot_xy_m[1])
    origin = np.array(
        [x + c * mount.forward_m - s * mount.lateral_m, y + s * mount.forward_m + c * mount.lateral_m, mount.height_m]
    )
    return origin, yaw + math.radians(mount.yaw_deg)


class RayOccluder:
    """Occlusion by MuJoCo ray casts: a joint is hidden if a ray to it first hits a geom not of its own person.

    Rays see the geom groups in ``occluder_groups`` (walls and obstacles, humans); while one person's rays are
    cast, that person's own geoms are moved to ``hidden_group`` so that they neither block nor are blocked by
    themselves, then restored. Geom groups affect only ray casts and visualisation, never the physics.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        person_geom_ids: Sequence[np.ndarray],
        occluder_groups: Sequence[int] = (1, 3),
        hidden_group: int = 5,
    ) -> None:
        if hidden_group in occluder_groups:
            raise ValueError(f"hidden_group {hidden_group} must not be one of the occluder groups {occluder_groups}")
        self._model, self._data = model, data
        self._geom_group = model.geom_group
        self._person_geoms = [np.asarray(ids, dtype=np.int64) for ids in person_geom_ids]
        self._person_groups = [self._geom_group[ids].copy() for ids in self._person_geoms]
        self._groups = np.zeros(6, dtype=np.uint8)
        self._groups[list(occluder_groups)] = 1
        self._hidden_group = hidden_group

    def occluded(self, origin_m: np.ndarray, targets_m: np.ndarray, candidates: np.ndarray) -> np.ndarray:
        """``[P, J]`` bool: which candidate joints (``targets_m [P, J, 3]``) are hidden from ``origin_m``."""
        offsets = np.asarray(targets_m, dtype=np.float64) - origin_m
        return self.occluded_offsets(origin_m, offsets, np.sqrt(np.einsum("pjk,pjk->pj", offsets, offsets)), candidates)

    def occluded_offsets(
        self, origin_m: np.ndarray, offsets_m: np.ndarray, distances_m: np.ndarray, candidates: np.ndarray
    ) -> np.ndarray:
        """:meth:`occluded` from the targets' offsets ``[P, J, 3]`` and distances ``[P, J]`` from ``origin_m``
        (the sensor has them already)."""
        hidden = np.zeros(candidates.shape, dtype=bool)
        people = np.flatnonzero(np.logical_or.reduce(candidates, axis=1))
        if people.size == 0:
            return hidden
        joints = candidates.shape[1]
        distances = distances_m[people]
        directions = offsets_m[people] / np.maximum(distances, 1e-9)[..., None]
        cutoffs = np.maximum.reduce(distances, axis=1).tolist()
        origin = np.ascontiguousarray(origin_m, dtype=np.float64)
        geom_id = np.empty((people.size, joints), dtype=np.int32)
        hit_m = np.empty((people.size, joints), dtype=np.float64)
        group = self._geom_group
        for row, person in enumerate(people.tolist()):
            own = self._person_geoms[person]
            group[own] = self._hidden_group
            try:
                mujoco.mj_multiRay(
                    self._model, self._data, origin, directions[row].ravel(), self._groups, True, -1, geom_id[row],
                    hit_m[row], None, joints, cutoffs[row],
                )  # fmt: skip
            finally:
                group[own] = self._person_groups[person]
        hidden[people] = (geom_id >= 0) & (hit_m < distances)
        return hidden & candidates


class KeypointSensor:
    """Turns true keypoints into sensor frames: field of view, range, occlusion, noise, drops, latency, tracks.

    The owner drives it on the sim clock: whenever the sim reaches :attr:`next_capture_s`, it calls
    :meth:`capture` with the true keypoints at that time and the sensor's pose; :meth:`pop_arrived` then hands
    out each frame once its latency has passed. Every random draw comes from the generator given at
    construction, the same number of draws per capture whatever happens, so a seed fixes the whole stream.
    """

    def __init__(self, config: SensorConfig, rng: np.random.Generator, occluder: RayOccluder | None = None) -> None:
        if config.occlusion and occluder is None:
            raise ValueError("sensor: occlusion is on but no RayOccluder (MuJoCo scene) was given to cast rays in")
        self.config = config
        self._rng = rng
        self._occluder = occluder
        self._p_keep_to_drop, self._p_drop_to_keep = config.drop_transition_probabilities
        # a joint is in view when its bearing and elevation are within half the fields of view, tested as
        # cos(bearing) >= cos(half fov) and |tan(elevation)| <= tan(half vertical fov) (no arctangents)
        self._cos_half_fov = math.cos(math.radians(config.fov_deg) / 2.0)
        self._tan_half_vfov = math.tan(math.radians(min(config.vertical_fov_deg, 179.999)) / 2.0)
        self.reset()

    def reset(self, start_s: float = 0.0) -> None:
        """Start a new stream at ``start_s``: first capture then, chain in its stationary state, no tracks."""
        self._start_s = float(start_s)
        self._tick = 0
        self._next_capture_s = self._start_s
        self._dropping = bool(self._rng.random() < self.config.drop_rate)
        self._track_ids: np.ndarray | None = None
        self._next_track_id = 0
        self._pending: deque[SensorFrame] = deque()

    @property
    def next_capture_s(self) -> float:
        """Sim time of the next capture (its nominal tick plus jitter)."""
        return self._next_capture_s

    def capture(
        self,
        keypoints_m: np.ndarray,
        active: np.ndarray,
        origin_m: np.ndarray,
        yaw_rad: float,
        joint_mask: np.ndarray | None = None,
    ) -> SensorFrame:
        """Take the frame due at :attr:`next_capture_s` from true world keypoints ``[P, J, 3]`` and ``active [P]``.

        ``joint_mask [P, J]`` marks the joints that exist (people padded to a larger skeleton have fewer).
        """
        cfg, rng = self.config, self._rng
        truth = np.asarray(keypoints_m, dtype=np.float64)
        people, joints = truth.shape[:2]
        if self._track_ids is None:
            self._track_ids = np.full(people, -1, dtype=np.int64)
        elif self._track_ids.shape[0] != people:
            raise ValueError(f"sensor: {people} people given, the stream started with {self._track_ids.shape[0]}")
        dropout_draw = rng.random((people, joints))
        noise_draw = rng.standard_normal((people, joints, 3))
        chain_draw = rng.random()
        self._dropping = bool(chain_draw < (1.0 - self._p_drop_to_keep if self._dropping else self._p_keep_to_drop))

        offset_m = truth - origin_m
        distance_m = np.sqrt(np.einsum("pjk,pjk->pj", offset_m, offset_m))
        visible = self._in_view(offset_m, distance_m, np.asarray(active, dtype=bool), yaw_rad)
        if joint_mask is not None:
            visible &= joint_mask
        if cfg.occlusion and visible.any():
            visible &= ~self._occluder.occluded_offsets(origin_m, offset_m, distance_m, visible)
        visible &= dropout_draw >= cfg.joint_dropout
        detected = (visible.sum(axis=1) >= cfg.min_visible_joints) & (not self._dropping)
        joint_valid = visible & detected[:, None]

        sigma_m = cfg.noise_sigma_m + cfg.noise_sigma_per_m * distance_m[..., None]
        noise_draw *= sigma_m
        noise_draw += truth
        measured = np.where(joint_valid[..., None], noise_draw, 0.0).astype(np.float32)

        new_tracks = detected & (self._track_ids < 0)
        if new_tracks.any():
            count_new = int(new_tracks.sum())
            self._track_ids[new_tracks] = self._next_track_id + np.arange(count_new)
            self._next_track_id += count_new

        frame = SensorFrame(self._next_capture_s, measured, joint_valid, detected, self._track_ids.copy())
        self._pending.append(frame)
        self._advance_schedule()
        return frame

    def pop_arrived(self, now_s: float) -> list[SensorFrame]:
        """The captured frames whose latency has passed by ``now_s``, oldest first (each handed out once)."""
        arrived = []
        due_s = now_s - self.config.latency_s + _TIME_EPS_S
        while self._pending and self._pending[0].time_s <= due_s:
            arrived.append(self._pending.popleft())
        return arrived

    def _in_view(self, offset_m: np.ndarray, distance_m: np.ndarray, active: np.ndarray, yaw_rad: float) -> np.ndarray:
        """``[P, J]`` bool: joints of active people inside the field of view and range (offsets from the sensor)."""
        dx, dy, dz = offset_m[..., 0], offset_m[..., 1], offset_m[..., 2]
        horizontal_m = np.hypot(dx, dy)
        visible = distance_m <= self.config.range_m
        visible &= dx * math.cos(yaw_rad) + dy * math.sin(yaw_rad) >= self._cos_half_fov * horizontal_m
        visible &= np.abs(dz) <= self._tan_half_vfov * horizontal_m
        visible &= active[:, None]
        return visible

    def _advance_schedule(self) -> None:
        """Move to the next tick: nominal time plus Gaussian jitter, kept within a third of a period."""
        self._tick += 1
        period_s = 1.0 / self.config.rate_hz
        jitter_s = min(
            max(self.config.timestamp_jitter_s * float(self._rng.standard_normal()), -period_s / 3), period_s / 3
        )
        self._next_capture_s = max(self._start_s + self._tick * period_s + jitter_s, self._next_capture_s)


_TIME_EPS_S = 1e-9


class SensorHistory:
    """The last ``length`` frames that arrived, kept in a preallocated ring buffer and read out oldest first.

    ``track_ids [P]`` are those of the latest frame (ids persist, so it holds every track seen so far).
    Slots no frame has reached yet are not ``filled``; their times continue the nominal schedule backwards
    from the stream's start (``start_s - k * period_s``), so the times stay strictly increasing.
    """

    def __init__(self, length: int, num_people: int, num_joints: int, period_s: float, start_s: float = 0.0) -> None:
        if length < 1:
            raise ValueError(f"history length must be at least 1, got {length}")
        self.length = length
        self._keypoints = np.zeros((length, num_people, num_joints, 3), dtype=np.float32)
        self._joint_valid = np.zeros((length, num_people, num_joints), dtype=bool)
        self._frame_valid = np.zeros((length, num_people), dtype=bool)
        self.track_ids = np.full(num_people, -1, dtype=np.int64)
        self._time_s = np.zeros(length, dtype=np.float64)
        self._filled = np.zeros(length, dtype=bool)
        self._period_s = float(period_s)
        self._orders = (np.arange(length) + np.arange(length)[:, None]) % length  # row h: oldest first from head h
        self.clear(start_s)

    def clear(self, start_s: float = 0.0) -> None:
        """Forget every frame; the stream (re)starts at ``start_s``."""
        self._keypoints[:] = 0.0
        self._joint_valid[:] = False
        self._frame_valid[:] = False
        self.track_ids[:] = -1
        self._filled[:] = False
        self._time_s[:] = start_s - self._period_s * np.arange(self.length, 0, -1)
        self._head = 0

    def push(self, frame: SensorFrame) -> None:
        """Append one arrived frame, overwriting the oldest."""
        slot = self._head
        self._keypoints[slot] = frame.keypoints
        self._joint_valid[slot] = frame.joint_valid
        self._frame_valid[slot] = frame.frame_valid
        self.track_ids[:] = frame.track_ids
        self._time_s[slot] = frame.time_s
        self._filled[slot] = True
        self._head = (slot + 1) % self.length

    def window(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Oldest first: keypoints [H,P,J,3], joint_valid [H,P,J], frame_valid [H,P], time_s [H], filled [H]."""
        order = self._orders[self._head]
        return (
            self._keypoints[order],
            self._joint_valid[order],
            self._frame_valid[order],
            self._time_s[order],
            self._filled[order],
        )

"""`MotionClip`: joint positions over time, the one representation every loader returns.

Conventions: world frame right-handed, z up, metres; ``timestamps`` in seconds
(explicit, so clips with missing or irregular frames stay exact); ``valid`` is
a boolean mask per frame ``[T]`` or per joint ``[T, J]``. Every operation is
vectorised over frames and joints and returns a new clip.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from uptor_sim.errors import DataFormatError
from uptor_sim.skeletons import Skeleton, get_skeleton, joint_map

__all__ = ["ClipMeta", "MotionClip", "yaw_matrix"]


@dataclass(frozen=True)
class ClipMeta:
    """Where a clip came from: the dataset, subject, trial, description and file."""

    source: str = "unknown"
    subject: str = ""
    trial: str = ""
    description: str = ""
    path: str = ""

    @property
    def clip_id(self) -> str:
        """A short identifier such as ``cmu:07_01`` or ``bandai:dataset-1_walk_normal_001``."""
        return f"{self.source}:{self.trial}" if self.trial else f"{self.source}:{self.path}"


def yaw_matrix(yaw_rad: float | np.ndarray) -> np.ndarray:
    """Rotation matrices about +z, shape ``[..., 3, 3]``, for angles in radians."""
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    zeros, ones = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack([np.stack([c, -s, zeros], -1), np.stack([s, c, zeros], -1), np.stack([zeros, zeros, ones], -1)], -2)


@dataclass(frozen=True, eq=False)
class MotionClip:
    """Positions ``joints [T, J, 3]`` (float32, metres, z up) at ``timestamps [T]`` (float64, seconds)."""

    joints: np.ndarray
    timestamps: np.ndarray
    skeleton: Skeleton
    valid: np.ndarray = field(default=None)  # type: ignore[assignment]
    meta: ClipMeta = field(default_factory=ClipMeta)

    def __post_init__(self) -> None:
        where = f"MotionClip({self.meta.path or self.meta.clip_id})"
        joints = np.asarray(self.joints, dtype=np.float32)
        timestamps = np.asarray(self.timestamps, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[2] != 3:
            raise DataFormatError(f"{where}: field 'joints': expected shape [T, J, 3], found {joints.shape}")
        if joints.shape[1] != self.skeleton.num_joints:
            raise DataFormatError(
                f"{where}: field 'joints': skeleton {self.skeleton.name!r} has {self.skeleton.num_joints} "
                f"joints, found {joints.shape[1]}"
            )
        if timestamps.shape != (joints.shape[0],):
            raise DataFormatError(
                f"{where}: field 'timestamps': expected shape ({joints.shape[0]},), found {timestamps.shape}"
            )
        if not np.all(np.isfinite(joints)) or not np.all(np.isfinite(timestamps)):
            raise DataFormatError(f"{where}: non-finite values in 'joints' or 'timestamps'")
        if timestamps.size > 1 and np.any(np.diff(timestamps) <= 0):
            frame = int(np.argmax(np.diff(timestamps) <= 0)) + 1
            raise DataFormatError(f"{where}: field 'timestamps': not strictly increasing at frame {frame}")
        valid = np.ones(joints.shape[0], dtype=bool) if self.valid is None else np.asarray(self.valid)
        if valid.dtype != bool or valid.shape not in ((joints.shape[0],), joints.shape[:2]):
            raise DataFormatError(
                f"{where}: field 'valid': expected bool of shape [T] or [T, J] = {joints.shape[:2]}, "
                f"found {valid.dtype} {valid.shape}"
            )
        object.__setattr__(self, "joints", joints)
        object.__setattr__(self, "timestamps", timestamps)
        object.__setattr__(self, "valid", valid)

    # --- basic properties ----------------------------------------------------------------------

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.joints.shape[1])

    @property
    def duration_s(self) -> float:
        return float(self.timestamps[-1] - self.timestamps[0]) if self.num_frames else 0.0

    @property
    def rate_hz(self) -> float:
        """Nominal frame rate: the inverse of the median frame interval."""
        if self.num_frames < 2:
            return 0.0
        return float(1.0 / np.median(np.diff(self.timestamps)))

    @property
    def frame_valid(self) -> np.ndarray:
        """``[T]`` bool: a frame is valid when all of its joints are."""
        return self.valid if self.valid.ndim == 1 else self.valid.all(axis=1)

    def replace(self, **changes: object) -> MotionClip:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- derived quantities --------------------------------------------------------------------

    def root_trajectory(self) -> np.ndarray:
        """``[T, 3]`` root joint positions."""
        return self.joints[:, self.skeleton.root]

    def velocity(self) -> np.ndarray:
        """``[T, 2]`` horizontal root velocity in m/s, by central differences over the timestamps."""
        if self.num_frames < 2:
            return np.zeros((self.num_frames, 2))
        return np.gradient(self.root_trajectory()[:, :2].astype(np.float64), self.timestamps, axis=0)

    def speed(self) -> np.ndarray:
        """``[T]`` horizontal root speed in m/s."""
        return np.linalg.norm(self.velocity(), axis=1)

    def heading(self) -> np.ndarray:
        """``[T]`` direction of travel in radians (atan2 of the horizontal root velocity)."""
        vel = self.velocity()
        return np.arctan2(vel[:, 1], vel[:, 0])

    def facing(self) -> np.ndarray:
        """``[T]`` body facing direction in radians, from the hips (perpendicular to right-to-left hip)."""
        nav = joint_map(self.skeleton, "nav17")
        nav17 = get_skeleton("nav17")
        left = self.joints[:, nav[nav17.index("l_hip")], :2] + self.joints[:, nav[nav17.index("l_shoulder")], :2]
        right = self.joints[:, nav[nav17.index("r_hip")], :2] + self.joints[:, nav[nav17.index("r_shoulder")], :2]
        across = (left - right).astype(np.float64)
        return np.arctan2(-across[:, 0], across[:, 1])

    def distance_travelled_m(self) -> float:
        """Length of the horizontal root path in metres."""
        steps = np.diff(self.root_trajectory()[:, :2].astype(np.float64), axis=0)
        return float(np.linalg.norm(steps, axis=1).sum())

    def bone_lengths(self) -> np.ndarray:
        """``[T, E]`` length of every bone (skeleton edge) in every frame."""
        edges = np.asarray(self.skeleton.edges, dtype=np.int64).reshape(-1, 2)
        return np.linalg.norm(self.joints[:, edges[:, 1]] - self.joints[:, edges[:, 0]], axis=-1)

    # --- operations ------------------------------------------------------------------------------

    def slice_time(self, start_s: float, end_s: float) -> MotionClip:
        """The frames with ``start_s <= t <= end_s``."""
        keep = (self.timestamps >= start_s) & (self.timestamps <= end_s)
        return self.replace(joints=self.joints[keep], timestamps=self.timestamps[keep], valid=self.valid[keep])

    def sample(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation at ``times_s`` (clamped to the clip's span); returns ``(joints, valid)``.

        A sample is valid only where both bracketing frames are valid, so gaps are never papered over;
        a time that falls on a frame (to 1e-9 s) returns that frame exactly.
        """
        times = np.clip(np.asarray(times_s, dtype=np.float64), self.timestamps[0], self.timestamps[-1])
        if self.num_frames == 1:
            idx = np.zeros(times.shape, dtype=np.int64)
            return self.joints[idx], self.valid[idx]
        hi = np.clip(np.searchsorted(self.timestamps, times, side="right"), 1, self.num_frames - 1)
        lo = hi - 1
        span = self.timestamps[hi] - self.timestamps[lo]
        weight = (times - self.timestamps[lo]) / span
        weight = np.where(np.abs(times - self.timestamps[lo]) < 1e-9, 0.0, weight)
        weight = np.where(np.abs(times - self.timestamps[hi]) < 1e-9, 1.0, weight)
        w = weight.astype(np.float32)[..., None, None]
        joints = self.joints[lo] * (1.0 - w) + self.joints[hi] * w
        joints = np.where(w == 1.0, self.joints[hi], joints)
        wv = weight if self.valid.ndim == 1 else weight[..., None]
        valid = np.where(
            wv == 0.0, self.valid[lo], np.where(wv == 1.0, self.valid[hi], self.valid[lo] & self.valid[hi])
        )
        return joints.astype(np.float32), valid

    def resample(self, rate_hz: float, start_s: float | None = None) -> MotionClip:
        """The clip at a fixed rate from its timestamps (linear interpolation; honours invalid frames)."""
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        t0 = self.timestamps[0] if start_s is None else float(start_s)
        count = int(np.floor((self.timestamps[-1] - t0) * rate_hz + 1e-6)) + 1
        times = t0 + np.arange(count) / rate_hz
        joints, valid = self.sample(times)
        return self.replace(joints=joints, timestamps=times, valid=valid)

    def transformed(
        self, translation_m: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0
    ) -> MotionClip:
        """Rotate about the world z axis through the origin by ``yaw_rad``, then translate."""
        rot = yaw_matrix(yaw_rad).astype(np.float32)
        joints = self.joints @ rot.T + np.asarray(translation_m, dtype=np.float32)
        return self.replace(joints=joints)

    def mirrored(self) -> MotionClip:
        """Left/right mirror: reflect y and swap every left joint with its right twin."""
        perm = self.skeleton.mirror_permutation
        joints = self.joints[:, perm] * np.asarray([1.0, -1.0, 1.0], dtype=np.float32)
        valid = self.valid if self.valid.ndim == 1 else self.valid[:, perm]
        return self.replace(joints=joints, valid=valid)

    def to_skeleton(self, target: str | Skeleton) -> MotionClip:
        """The clip re-expressed on another skeleton by named joints (e.g. ``"nav17"``)."""
        target_skeleton = get_skeleton(target)
        index = joint_map(self.skeleton, target_skeleton)
        valid = self.valid if self.valid.ndim == 1 else self.valid[:, index]
        return self.replace(joints=self.joints[:, index], skeleton=target_skeleton, valid=valid)

    def __repr__(self) -> str:
        return (
            f"MotionClip({self.meta.clip_id!r}, skeleton={self.skeleton.name!r}, frames={self.num_frames}, "
            f"rate_hz={self.rate_hz:.2f}, duration_s={self.duration_s:.2f})"
        )

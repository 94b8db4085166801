"""Forecasting windows for a protocol: clips -> protocol skeleton -> protocol rate -> (observed, future) pairs.

Every clip is resampled once, at every sub-frame phase its native rate allows
(12 for 120 Hz CMU at 10 Hz, 3 for 30 Hz Bandai: the native frames between two
protocol frames), and kept in memory as :class:`PhasedClip`. Windows are slices
of those arrays; training draws a random phase per window, so 120 Hz sources
give 12 distinct, exact resamplings.

Training augmentation (:class:`Augmentation`): rotation about z, translation,
left/right mirroring, phase. Missing frames (:class:`FrameDrops`): each window
is left intact or loses up to half its observed frames, independently or in
bursts from a 2-state Markov chain; the last observed frame may drop too (the
model starts from the last valid one). Timestamps stay the frames' real times.

No clip of the test split ever enters training: :func:`check_train_clips` raises
when one would.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from torch.utils.data import Dataset

from uptor_sim.errors import UptorSimError
from uptor_sim.forecast.protocols import Protocol, get_protocol
from uptor_sim.motion.clip import MotionClip, yaw_matrix
from uptor_sim.perception import SensorParams, capture_slots, joint_dropout, markov_drops, range_noise
from uptor_sim.skeletons import Skeleton, get_skeleton

if TYPE_CHECKING:
    import torch

    from uptor_sim.forecast.predictor import ModelInputs
    from uptor_sim.motion.sources import CatalogEntry

__all__ = [
    "ACTIVITY_GROUPS",
    "Augmentation",
    "ForecastDataset",
    "FrameDrops",
    "PhasedClip",
    "SensorCorruption",
    "TrainBatch",
    "Windows",
    "activity_group",
    "ankle_joints",
    "check_train_clips",
    "drop_exact",
    "load_phased",
    "phase_clip",
    "protocol_clips",
    "split_validation",
    "standing",
    "still_starts",
    "window_labels",
]

# Clip activity tags (motion.sources) grouped into the rows of the per-activity tables.
ACTIVITY_GROUPS: dict[str, str] = {
    "walk": "walk", "walk-back": "walk", "walk-side": "walk", "navigate": "walk", "stride": "walk",
    "march": "walk", "stroll": "walk", "sneak": "walk", "limp": "walk", "wander": "walk",
    "run": "run", "jog": "run", "dash": "run",
    "turn": "turn", "veer": "turn",
}  # fmt: skip
TURN_DEG = 45.0  # a window whose direction of travel changes by more than this is a "turn"
MAX_PHASES = 12


def activity_group(activity: str) -> str:
    """``walk``, ``run``, ``turn`` or ``other`` for a clip activity tag."""
    return ACTIVITY_GROUPS.get(activity, "other")


# --- clips at the protocol rate ----------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PhasedClip:
    """One clip at the protocol rate at ``P`` sub-frame phases: ``joints [P, T, J, 3]``, ``times [P, T]``."""

    clip_id: str
    source: str
    activity: str
    split: str
    joints: np.ndarray
    times: np.ndarray
    valid: np.ndarray  # [P, T] bool

    @property
    def num_phases(self) -> int:
        return int(self.joints.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[1])

    def window_starts(self, length: int, stride: int) -> np.ndarray:
        """Start frames of the windows of ``length`` frames, every ``stride``, valid at every phase."""
        if self.num_frames < length:
            return np.zeros(0, dtype=np.int64)
        starts = np.arange(0, self.num_frames - length + 1, stride)
        bad = np.concatenate([[0], np.cumsum(~self.valid.all(axis=0))])
        return starts[bad[starts + length] == bad[starts]]


def phase_clip(
    clip: MotionClip,
    protocol: Protocol,
    *,
    skeleton: Skeleton | str | None = None,
    split: str = "",
    activity: str = "",
    phases: bool = True,
) -> PhasedClip:
    """Re-express ``clip`` on the protocol's skeleton and resample it at the protocol rate, at every phase."""
    target = get_skeleton(skeleton or protocol.skeleton)
    if clip.skeleton.name != target.name:
        clip = clip.to_skeleton(target)
    count = round(clip.rate_hz / protocol.rate_hz) if phases and clip.num_frames > 1 else 1
    count = min(max(count, 1), MAX_PHASES)
    offsets_s = np.arange(count) / (count * protocol.rate_hz)
    frames = int(np.floor((clip.duration_s - offsets_s[-1]) * protocol.rate_hz + 1e-6)) + 1
    times = clip.timestamps[0] + offsets_s[:, None] + np.arange(frames) / protocol.rate_hz
    joints, valid = clip.sample(times)
    frame_valid = valid if valid.ndim == 2 else valid.all(axis=-1)
    return PhasedClip(
        clip.meta.clip_id, clip.meta.source, activity, split, joints.astype(np.float32), times, frame_valid
    )


@functools.lru_cache(maxsize=4096)
def _cached_phased(path: str, protocol_name: str, skeleton: str, split: str, activity: str) -> PhasedClip:
    from uptor_sim.motion.io import load_clip

    protocol = get_protocol(protocol_name)
    return phase_clip(load_clip(path), protocol, skeleton=skeleton, split=split, activity=activity)


def load_phased(
    items: Iterable[CatalogEntry | str | Path],
    protocol: Protocol | str,
    *,
    skeleton: str | None = None,
    progress: bool = False,
) -> list[PhasedClip]:
    """Load catalog entries (with their split and activity) or plain files (split and activity unknown), cached."""
    from tqdm import tqdm

    protocol = get_protocol(protocol)
    skeleton_name = skeleton or protocol.skeleton
    items = list(items)
    out = []
    for item in tqdm(items, desc="clips", unit="clip", disable=not progress):
        if isinstance(item, (str, Path)):
            out.append(_cached_phased(str(Path(item).resolve()), protocol.name, skeleton_name, "", ""))
        else:
            out.append(_cached_phased(str(item.path), protocol.name, skeleton_name, item.split, item.activity))
    return out


def protocol_clips(
    protocol: Protocol | str,
    split: str,
    *,
    sources: Sequence[str] | None = None,
    scheme: str = "subjects",
    locomotion: bool = True,
    progress: bool = False,
) -> list[PhasedClip]:
    """The catalog's locomotion clips (with ``locomotion=False``: the other clips) of ``split`` under the split
    ``scheme`` for the protocol's (or the given) sources; each clip's ``split`` is its split under that scheme."""
    from uptor_sim.motion.sources import catalog

    protocol = get_protocol(protocol)
    wanted = tuple(sources or protocol.sources)
    unknown = sorted(set(wanted) - {"cmu", "bandai"})
    if unknown:
        raise UptorSimError(f"protocol {protocol.name!r}: no catalog for data source(s) {unknown}; pass files")
    entries = [
        e
        for s in wanted
        for e in catalog(s, locomotion_only=protocol.locomotion_only and locomotion, split=split, scheme=scheme)
        if e.locomotion == locomotion or not protocol.locomotion_only
    ]
    return load_phased(entries, protocol, progress=progress)


TRAIN_SCHEMES = ("subjects", "trials")
"""Training clips are ``train`` under both: new people (subjects) and new trials (trials) stay testable."""


def check_train_clips(clips: Iterable[PhasedClip], schemes: Sequence[str] = TRAIN_SCHEMES) -> None:
    """Raise unless every clip is labelled ``train`` and the split rule puts it in ``train`` under every scheme."""
    from uptor_sim.motion.sources import split_of

    for clip in clips:
        known = clip.source in ("cmu", "bandai")
        rules = {scheme: split_of(clip.clip_id, scheme) if known else clip.split for scheme in schemes}
        if clip.split != "train" or set(rules.values()) != {"train"}:
            raise UptorSimError(
                f"clip {clip.clip_id!r} (split {clip.split!r}, split rule {rules}) may not reach training"
            )


def split_validation(
    clips: Sequence[PhasedClip], fraction: float = 0.1, seed: int = 0
) -> tuple[list[PhasedClip], list[PhasedClip]]:
    """Hold out ``fraction`` of the clips of each source (at least one) for validation, by a seeded draw."""
    rng = np.random.default_rng(seed)
    train, val = [], []
    for source in sorted({c.source for c in clips}):
        group = [c for c in clips if c.source == source]
        held = set(rng.permutation(len(group))[: max(1, round(fraction * len(group)))].tolist())
        for i, clip in enumerate(group):
            (val if i in held else train).append(clip)
    return train, val


# --- windows ---------------------------------------------------------------------------------------


def window_labels(joints: np.ndarray, clip_activity: Sequence[str], *, duration_s: float, root: int = 0) -> np.ndarray:
    """Per-window activity: ``turn`` when the travel direction turns by more than ``TURN_DEG`` within the
    window, else the clip's group; clips without a tag are ``run``/``walk``/``stand`` by mean speed."""
    path = joints[:, :, root, :2].astype(np.float64)  # [W, L, 2]
    half = path.shape[1] // 2
    first, second = path[:, half] - path[:, 0], path[:, -1] - path[:, half]
    moving = (np.linalg.norm(first, axis=1) > 0.3) & (np.linalg.norm(second, axis=1) > 0.3)
    cos = (first * second).sum(1) / np.maximum(np.linalg.norm(first, axis=1) * np.linalg.norm(second, axis=1), 1e-9)
    turning = moving & (cos < np.cos(np.radians(TURN_DEG)))
    speed_m_s = np.linalg.norm(path[:, -1] - path[:, 0], axis=1) / duration_s
    groups = np.array([activity_group(a) for a in clip_activity], dtype=object)
    by_speed = np.where(speed_m_s > 2.2, "run", np.where(speed_m_s > 0.3, "walk", "stand"))
    groups = np.where(groups == "other", by_speed, groups)
    return np.where(turning, "turn", groups).astype(str)


@dataclass(frozen=True, eq=False)
class Windows:
    """Evaluation windows in the world frame (all observed frames present; drops are applied later)."""

    observed: np.ndarray  # [W, T_in, J, 3] float32
    observed_times: np.ndarray  # [W, T_in] float64, seconds
    future: np.ndarray  # [W, T_out, J, 3] float32
    future_times: np.ndarray  # [W, T_out] float64
    clip_ids: np.ndarray  # [W] str
    start_s: np.ndarray  # [W] float64, clip time of the first observed frame
    activity: np.ndarray  # [W] str: walk, run, turn (or stand)
    protocol: Protocol
    skeleton: Skeleton

    def __len__(self) -> int:
        return int(self.observed.shape[0])

    @classmethod
    def from_clips(cls, clips: Sequence[PhasedClip], protocol: Protocol | str, *, stride: int = 1) -> Windows:
        """Every window of phase 0 of every clip, ``stride`` protocol frames apart."""
        protocol = get_protocol(protocol)
        skeleton = get_skeleton(protocol.skeleton)
        length, n_in = protocol.window_frames, protocol.observed
        parts = [(c, c.window_starts(length, stride)) for c in clips]
        parts = [(c, s) for c, s in parts if s.size]
        if not parts:
            raise UptorSimError(
                f"protocol {protocol.name!r}: no clip is long enough for one window of {length} frames "
                f"({length / protocol.rate_hz:.1f} s)"
            )
        span = np.arange(length)
        joints = np.concatenate([c.joints[0][s[:, None] + span] for c, s in parts])
        times = np.concatenate([c.times[0][s[:, None] + span] for c, s in parts])
        ids = np.concatenate([np.full(s.size, c.clip_id, dtype=object) for c, s in parts]).astype(str)
        activity = np.concatenate([np.full(s.size, c.activity, dtype=object) for c, s in parts])
        return cls(
            observed=joints[:, :n_in],
            observed_times=times[:, :n_in],
            future=joints[:, n_in:],
            future_times=times[:, n_in:],
            clip_ids=ids,
            start_s=times[:, 0] - np.concatenate([np.full(s.size, c.times[0, 0]) for c, s in parts]),
            activity=window_labels(
                joints, list(activity), duration_s=(length - 1) / protocol.rate_hz, root=skeleton.root
            ),
            protocol=protocol,
            skeleton=skeleton,
        )

    def select(self, mask: np.ndarray) -> Windows:
        """The windows where ``mask [W]`` is True."""
        keep = np.asarray(mask, dtype=bool)
        fields = ("observed", "observed_times", "future", "future_times", "clip_ids", "start_s", "activity")
        return dataclasses.replace(self, **{f: getattr(self, f)[keep] for f in fields})

    def standing(self) -> np.ndarray:
        """``[W]`` bool: windows in which the person stands throughout (observed and future, :func:`standing`)."""
        joints = np.concatenate([self.observed, self.future], axis=1)
        return standing(joints, self.protocol.rate_hz, root=self.skeleton.root, ankles=ankle_joints(self.skeleton))

    def transformed(self, translation_m: np.ndarray, yaw_rad: np.ndarray) -> Windows:
        """Each window rotated about the world z axis by ``yaw_rad [W]`` then translated by ``translation_m [W, 3]``."""
        rot = yaw_matrix(yaw_rad).astype(np.float32)[:, None, None]  # [W, 1, 1, 3, 3]
        shift = np.asarray(translation_m, dtype=np.float32)[:, None, None]

        def move(points: np.ndarray) -> np.ndarray:
            return (rot @ points[..., None])[..., 0] + shift

        return dataclasses.replace(self, observed=move(self.observed), future=move(self.future))


# --- augmentation and drops ------------------------------------------------------------------------


@dataclass(frozen=True)
class Augmentation:
    """Random changes of training windows a motion researcher would expect, each drawn per window.

    Rigid: rotation about z (heading), translation, left/right mirroring, sub-frame phase. Motion:
    a speed factor (log-uniform in ``speed_range``: the clip replayed faster or slower), time warping
    (the log speed changes linearly by up to ``warp`` across the window: accelerating or slowing
    people), a share ``stop_p`` of windows that decelerate to a standstill and stay still (pauses),
    and body size (root-relative joints and pelvis height scaled by a factor in ``scale_range``).
    """

    rotate: bool = True
    translate_m: float = 5.0  # uniform in a square of this half-width
    mirror_p: float = 0.5
    phase: bool = True
    speed_range: tuple[float, float] = (0.8, 1.25)
    warp: float = 0.3
    stop_p: float = 0.05
    scale_range: tuple[float, float] = (0.9, 1.1)


@dataclass(frozen=True)
class SensorCorruption:
    """Training windows seen through a sensor: a share ``share`` of windows takes one of ``presets`` (uniformly),
    with every noise, jitter and loss parameter scaled by a factor drawn in ``param_scale`` and the person at a
    distance uniform in ``[0.5 m, min(range_m, max_distance_m)]``; ``occlusion_p`` of them also lose one body part
    (one side, or everything below the pelvis) for a run of frames, as occluders and the field's edge do."""

    presets: tuple[SensorParams, ...]
    share: float = 0.5
    param_scale: tuple[float, float] = (0.5, 1.5)
    max_distance_m: float = 8.0
    occlusion_p: float = 0.3
    mean_occlusion_frames: float = 4.0

    def __post_init__(self) -> None:
        if not self.presets:
            raise UptorSimError("SensorCorruption: 'presets' must name at least one sensor")
        if not 0.0 <= self.share <= 1.0:
            raise UptorSimError(f"SensorCorruption: 'share' must be in [0, 1], got {self.share}")


@dataclass(frozen=True)
class FrameDrops:
    """Random missing frames in the observed part of training windows.

    A fraction ``clean_p`` of windows is left intact; the rest lose a fraction drawn uniformly in
    ``[0, max_fraction]`` of their frames, independently (share ``1 - burst_p``) or in bursts of mean
    length ``mean_burst_frames`` from a 2-state (present/missing) Markov chain; never more than
    ``floor(max_fraction * T)`` frames, so a window always keeps at least one valid frame.
    """

    max_fraction: float = 0.5
    clean_p: float = 0.25
    burst_p: float = 0.5
    mean_burst_frames: float = 2.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_fraction <= 0.5:
            raise UptorSimError(f"FrameDrops: 'max_fraction' must be in [0, 0.5], got {self.max_fraction}")
        if self.mean_burst_frames < 1.0:
            raise UptorSimError(f"FrameDrops: 'mean_burst_frames' must be at least 1, got {self.mean_burst_frames}")

    def sample(self, rng: np.random.Generator, windows: int, frames: int) -> np.ndarray:
        """``[windows, frames]`` bool, True where the frame is kept."""
        rate = rng.uniform(0.0, self.max_fraction, size=(windows, 1))
        independent = rng.random((windows, frames)) < rate
        bursts = markov_drops(rng, rate[:, 0], np.full(windows, self.mean_burst_frames), frames)
        dropped = np.where(rng.random((windows, 1)) < self.burst_p, bursts, independent)
        dropped &= rng.random((windows, 1)) >= self.clean_p
        cap = int(np.floor(self.max_fraction * frames))
        order = np.argsort(np.argsort(np.where(dropped, rng.random(dropped.shape), np.inf), axis=1), axis=1)
        return ~(dropped & (order < cap))


def drop_exact(rng: np.random.Generator, windows: int, frames: int, rate: float) -> np.ndarray:
    """``[windows, frames]`` keep-mask dropping exactly ``round(rate * frames)`` uniformly chosen frames per window
    (at most ``frames - 1``), the evaluation's missing-frame condition."""
    count = min(round(rate * frames), frames - 1)
    order = np.argsort(np.argsort(rng.random((windows, frames)), axis=1), axis=1)
    return order >= count


def standing(windows: np.ndarray, rate_hz: float, *, root: int, ankles: tuple[int, int]) -> np.ndarray:
    """``[W]`` bool for ``windows [W, L, J, 3]``: the person stands: the root travels under 0.3 m/s (its path
    under 0.4 m/s), rises or sinks less than 0.1 m, stays at least 0.75 m above the ankles, feet level within 0.1 m."""
    path = windows[:, :, root]
    duration_s = (windows.shape[1] - 1) / rate_hz
    speed = np.linalg.norm(path[:, -1, :2] - path[:, 0, :2], axis=1) / duration_s
    travelled = np.linalg.norm(np.diff(path[:, :, :2], axis=1), axis=2).sum(axis=1) / duration_s
    rise = np.ptp(path[:, :, 2], axis=1)
    feet = windows[:, :, list(ankles), 2]
    above = (path[:, :, 2] - feet.mean(axis=2)).min(axis=1)
    level = np.abs(feet[..., 0] - feet[..., 1]).max(axis=1)
    return (speed < 0.3) & (travelled < 0.4) & (rise < 0.1) & (above > 0.75) & (level < 0.1)


def still_starts(clip: PhasedClip, length: int, rate_hz: float, *, root: int, ankles: tuple[int, int]) -> np.ndarray:
    """Starts of the windows of ``length`` frames of a clip (phase 0) in which the person stands (:func:`standing`)."""
    starts = clip.window_starts(length, 1)
    if not starts.size:
        return starts
    return starts[standing(clip.joints[0][starts[:, None] + np.arange(length)], rate_hz, root=root, ankles=ankles)]


# --- the torch dataset -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrainBatch:
    """A collated batch: model inputs and the canonical-frame target."""

    inputs: ModelInputs
    target: torch.Tensor  # [B, T_out, J, 3] canonical
    target_valid: torch.Tensor  # [B, T_out] bool


class ForecastDataset(Dataset):
    """Training or validation windows of a protocol as a map-style torch dataset of whole batches.

    ``dataset[indices]`` returns one augmented batch (vectorised over it); use it with
    ``DataLoader(dataset, sampler=BatchSampler(...), batch_size=None, collate_fn=dataset.collate)``.
    Randomness comes from a ``numpy.random.Generator`` seeded by ``(seed, epoch)`` (:meth:`set_epoch`).
    ``still_clips`` contribute only their standing windows (:func:`still_starts`); the standing windows of
    every clip are repeated, or subsampled, so that they make up ``still_share`` of the index (people who
    stand are rare in locomotion data, common in front of a robot).
    """

    def __init__(
        self,
        clips: Sequence[PhasedClip],
        protocol: Protocol | str,
        *,
        stride: int = 1,
        augmentation: Augmentation | None = None,
        drops: FrameDrops | None = None,
        sensor: SensorCorruption | None = None,
        still_clips: Sequence[PhasedClip] = (),
        still_share: float = 0.0,
        seed: int = 0,
        motion_transform: bool = True,
    ) -> None:
        self.protocol = get_protocol(protocol)
        self.skeleton = get_skeleton(self.protocol.skeleton)
        self.clips = [*clips, *still_clips]
        self.augmentation, self.drops, self.sensor = augmentation, drops, sensor
        self.seed, self.motion_transform = seed, motion_transform
        length = self.protocol.window_frames
        ankles = ankle_joints(self.skeleton)
        rate = self.protocol.rate_hz
        moving = _rows([c.window_starts(length, stride) for c in clips])
        still = _rows([still_starts(c, length, rate, root=self.skeleton.root, ankles=ankles) for c in self.clips])
        self.still_windows = len(still)
        key = lambda rows: rows[:, 0] * (1 << 32) + rows[:, 1]  # noqa: E731
        walking = moving[~np.isin(key(moving), key(still))]
        index = np.concatenate([walking, still])
        if 0.0 < still_share < 1.0 and len(still):
            wanted = max(1, round(still_share * len(walking) / (1.0 - still_share)))  # standing windows for the share
            if wanted >= len(still):
                picked = np.tile(still, (round(wanted / len(still)), 1))
            else:
                picked = still[np.sort(np.random.default_rng(seed).permutation(len(still))[:wanted])]
            index = np.concatenate([walking, picked])
        self.index = index
        if not len(self.index):
            raise UptorSimError(f"protocol {self.protocol.name!r}: no windows of {length} frames in the given clips")
        self._phases = np.array([c.num_phases for c in self.clips])
        self._stack_clips()
        self._room = self._valid_room(length)
        self._groups = _occlusion_sides(self.skeleton)
        self.set_epoch(0)

    def _stack_clips(self) -> None:
        """Every (clip, phase) sequence in one flat frame array, so that a batch is a single gather."""
        sizes = np.repeat([c.num_frames for c in self.clips], self._phases)  # one per (clip, phase)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        first = np.concatenate([[0], np.cumsum(self._phases)[:-1]])
        phase = np.minimum(np.arange(self._phases.max())[None, :], self._phases[:, None] - 1)
        self._offsets = starts[first[:, None] + phase]  # [C, P_max]
        self._joints = np.concatenate([c.joints.reshape(-1, *c.joints.shape[2:]) for c in self.clips])
        self._times = np.concatenate([c.times.reshape(-1) for c in self.clips])

    def _valid_room(self, length: int) -> np.ndarray:
        """``[N]`` frames from each window's start to the end of its run of frames valid at every phase."""
        room = np.empty(len(self.index), dtype=np.int64)
        for i, clip in enumerate(self.clips):
            rows = np.flatnonzero(self.index[:, 0] == i)
            bad = np.flatnonzero(~clip.valid.all(axis=0))
            ends = np.append(bad, clip.num_frames)
            room[rows] = ends[np.searchsorted(ends, self.index[rows, 1])] - self.index[rows, 1]
        return np.maximum(room, length)

    def set_epoch(self, epoch: int) -> None:
        """Reseed the augmentation stream for ``epoch`` (same seed and epoch, same batches)."""
        self.rng = np.random.default_rng([self.seed, epoch])

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, indices: Sequence[int]) -> dict[str, np.ndarray]:
        """One batch of world-frame windows (augmented, seen through a sensor or with drops) for ``indices``.

        ``observed_valid`` is ``[B, T_in, J]``: per joint, as a sensor reports it.
        """
        rng, aug = self.rng, self.augmentation
        rows = np.asarray(indices, dtype=np.int64)
        clip, start = self.index[rows].T
        n, n_in = clip.size, self.protocol.observed
        length, dt_s = self.protocol.window_frames, self.protocol.dt_s
        phases = self._phases[clip]
        phase = rng.integers(0, phases) if aug is not None and aug.phase else np.zeros(n, np.int64)
        frames_at = self._warp(rng, aug, n, self._room[rows]) if aug is not None else np.arange(length)[None] + 0.0
        sensed = rng.random(n) < (self.sensor.share if self.sensor is not None else 0.0)
        offset_s = np.zeros((n, n_in))
        captured = np.ones((n, n_in), dtype=bool)
        params = None
        if sensed.any():
            params = self._sensor_params(rng, n)
            offset_s, captured = capture_slots(rng, params["rate_hz"], params["timestamp_jitter_s"], dt_s, n_in)
            offset_s, captured = np.where(sensed[:, None], offset_s, 0.0), captured | ~sensed[:, None]
        position = frames_at + np.pad(offset_s / dt_s, ((0, 0), (0, length - n_in)))
        sub = np.clip(start[:, None] * phases[:, None] + phase[:, None] + position * phases[:, None], 0.0, None)
        sub = np.minimum(sub, ((start + self._room[rows]) * phases - 1)[:, None])
        low = np.floor(sub).astype(np.int64)
        high = np.minimum(low + 1, ((start + self._room[rows]) * phases - 1)[:, None])
        weight = (sub - low).astype(np.float32)[..., None, None]
        joints = (1.0 - weight) * self._gather(clip, low) + weight * self._gather(clip, high)  # [B, L, J, 3]
        t0 = self._times[self._offsets[clip, phase] + start]
        times = t0[:, None] + np.arange(length) * dt_s + np.pad(offset_s, ((0, 0), (0, length - n_in)))
        if aug is not None:
            joints = self._augment(rng, aug, joints)
        observed = joints[:, :n_in]
        valid = np.broadcast_to(captured[..., None], observed.shape[:3]).copy()
        if params is not None:
            observed, valid = self._sense(rng, observed, valid, params, sensed)
        if self.drops is not None:
            valid &= (self.drops.sample(rng, n, n_in) | sensed[:, None])[..., None]
        return {
            "observed": (observed * valid[..., None]).astype(np.float32),
            "observed_valid": valid,
            "observed_times": times[:, :n_in],
            "future": joints[:, n_in:].astype(np.float32),
            "future_times": times[:, n_in:],
        }

    def _gather(self, clip: np.ndarray, sub: np.ndarray) -> np.ndarray:
        """Joints ``[B, L, J, 3]`` at sub-frame indices ``sub [B, L]`` (frame * phases + phase) of each clip."""
        phases = self._phases[clip][:, None]
        return self._joints[self._offsets[clip[:, None], sub % phases] + sub // phases]

    def _warp(self, rng: np.random.Generator, aug: Augmentation, n: int, room: np.ndarray) -> np.ndarray:
        """``[B, L]`` clip positions (in protocol frames from the start) of each window frame: speed, warp, stops."""
        length = self.protocol.window_frames
        k = np.arange(length)
        low, high = np.log(aug.speed_range[0]), np.log(aug.speed_range[1])
        log_speed = rng.uniform(low, high, (n, 1)) + rng.uniform(-aug.warp, aug.warp, (n, 1)) * (k / (length - 1) - 0.5)
        speed = np.exp(log_speed)
        stops = rng.random(n) < aug.stop_p
        stop_at = rng.uniform(0.3, 0.9, (n, 1)) * length
        ramp = rng.uniform(2.0, 8.0, (n, 1))  # frames to slow down to a standstill
        speed = np.where(stops[:, None], speed * np.clip((stop_at - k) / ramp, 0.0, 1.0), speed)
        position = np.concatenate([np.zeros((n, 1)), np.cumsum(speed[:, :-1], axis=1)], axis=1)
        fit = np.minimum(1.0, (room[:, None] - 1.0) / np.maximum(position[:, -1:], 1e-6))
        return position * fit

    def _sensor_params(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        """Per-window sensor numbers: a preset drawn uniformly, its noise and loss parameters scaled at random."""
        presets = self.sensor.presets
        pick = rng.integers(0, len(presets), n)
        table = {f: np.array([float(getattr(p, f) or 0.0) for p in presets])[pick] for f in _SENSOR_FIELDS}
        low, high = self.sensor.param_scale
        for name in _SCALED_FIELDS:
            table[name] = table[name] * rng.uniform(low, high, n)
        table["drop_rate"] = np.clip(table["drop_rate"], 0.0, 0.6)
        table["joint_dropout"] = np.clip(table["joint_dropout"], 0.0, 0.5)
        table["mean_burst_frames"] = np.maximum(table["mean_burst_frames"], 1.0)
        table["distance_m"] = rng.uniform(
            0.5, np.maximum(np.minimum(table["range_m"], self.sensor.max_distance_m), 1.0)
        )
        return table

    def _sense(
        self,
        rng: np.random.Generator,
        observed: np.ndarray,
        valid: np.ndarray,
        params: dict[str, np.ndarray],
        sensed: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noise, per-joint dropout, occluded body parts, too-few-joints losses and bursty frame drops."""
        n, frames, joints = observed.shape[:3]
        noise = range_noise(
            rng, observed.shape, params["distance_m"], params["noise_sigma_m"], params["noise_sigma_per_m"]
        )
        missing = joint_dropout(rng, params["joint_dropout"], (n, frames, joints))
        occluded = rng.random(n) < self.sensor.occlusion_p
        part = self._part_masks(observed)[np.arange(n), rng.integers(0, 3, n)]  # [B, J]
        first = rng.integers(0, frames, n)
        run = rng.geometric(1.0 / self.sensor.mean_occlusion_frames, n)
        frame = np.arange(frames)[None]
        hidden = (occluded[:, None] & (frame >= first[:, None]) & (frame < (first + run)[:, None]))[..., None] & part[
            :, None
        ]
        seen = valid & ~missing & ~hidden
        seen &= (seen.sum(axis=2) >= params["min_visible_joints"][:, None])[..., None]
        seen &= ~markov_drops(rng, params["drop_rate"], params["mean_burst_frames"], frames)[..., None]
        keep_last = seen.any(axis=2).any(axis=1)  # a window with nothing seen keeps its newest frame
        seen[~keep_last, -1] = valid[~keep_last, -1]
        out_valid = np.where(sensed[:, None, None], seen, valid)
        out = np.where(sensed[:, None, None, None], observed + noise, observed)
        return out, out_valid

    def _part_masks(self, observed: np.ndarray) -> np.ndarray:
        """``[B, 3, J]`` body parts that an occluder hides: one side, the other side, everything below the pelvis."""
        below = observed[:, -1, :, 2] < observed[:, -1, self.skeleton.root : self.skeleton.root + 1, 2]
        sides = np.broadcast_to(self._groups, (observed.shape[0], *self._groups.shape))
        return np.concatenate([sides, below[:, None]], axis=1)

    def _augment(self, rng: np.random.Generator, aug: Augmentation, joints: np.ndarray) -> np.ndarray:
        n = joints.shape[0]
        root = self.skeleton.root
        mirror = rng.random(n) < aug.mirror_p
        flipped = joints[:, :, self.skeleton.mirror_permutation] * np.asarray([1.0, -1.0, 1.0], np.float32)
        joints = np.where(mirror[:, None, None, None], flipped, joints)
        scale = rng.uniform(*aug.scale_range, n).astype(np.float32)[:, None, None, None]
        pelvis = joints[:, :, root : root + 1] * np.asarray([1.0, 1.0, 0.0], np.float32)  # the root above the floor
        joints = pelvis + (joints - pelvis) * scale
        yaw = rng.uniform(-np.pi, np.pi, n) if aug.rotate else np.zeros(n)
        shift = np.zeros((n, 3), np.float32)
        shift[:, :2] = rng.uniform(-aug.translate_m, aug.translate_m, (n, 2))
        rot = yaw_matrix(yaw).astype(np.float32)[:, None, None]
        return ((rot @ joints[..., None])[..., 0] + shift[:, None, None]).astype(np.float32)

    def collate(self, batch: dict[str, np.ndarray], device: str | torch.device = "cpu") -> TrainBatch:
        """Canonical-frame tensors for the model and its target (the same path the predictor takes)."""
        import torch

        from uptor_sim.forecast.predictor import model_inputs
        from uptor_sim.forecast.transform import to_canonical

        inputs = model_inputs(
            batch["observed"],
            batch["observed_valid"],
            batch["observed_times"],
            batch["future_times"],
            skeleton=self.skeleton,
            motion_transform=self.motion_transform,
            device=device,
        )
        future = torch.as_tensor(batch["future"], dtype=torch.float32, device=device)
        target = to_canonical(future, inputs.frame)
        return TrainBatch(inputs, target, torch.ones(target.shape[:2], dtype=torch.bool, device=device))


def _rows(starts: Sequence[np.ndarray]) -> np.ndarray:
    """``[N, 2]`` (clip index, start frame) rows of per-clip window starts."""
    return np.concatenate(
        [np.stack([np.full(s.size, i), s], 1) for i, s in enumerate(starts)] + [np.zeros((0, 2), np.int64)]
    ).astype(np.int64)


_SENSOR_FIELDS = (
    "rate_hz", "timestamp_jitter_s", "range_m", "noise_sigma_m", "noise_sigma_per_m", "drop_rate",
    "mean_burst_frames", "joint_dropout", "min_visible_joints",
)  # fmt: skip
_SCALED_FIELDS = ("timestamp_jitter_s", "noise_sigma_m", "noise_sigma_per_m", "drop_rate", "joint_dropout")


def ankle_joints(skeleton: Skeleton) -> tuple[int, int]:
    """The two ankle (or foot) joints of a skeleton, for the standing test."""
    names = [n.lower() for n in skeleton.names]
    found = [i for i, n in enumerate(names) if "ankle" in n] or [i for i, n in enumerate(names) if "foot" in n]
    if len(found) < 2:
        raise UptorSimError(f"skeleton {skeleton.name!r}: no left and right ankle joints to tell standing people")
    return found[0], found[1]


def _occlusion_sides(skeleton: Skeleton) -> np.ndarray:
    """``[2, J]`` bool: the left and the right joints (mirror pairs, told apart by an ``l``/``r`` name prefix)."""
    perm = np.asarray(skeleton.mirror_permutation)
    paired = perm != np.arange(perm.size)
    first = np.array([n[:1].lower() for n in skeleton.names])
    return np.stack([paired & (first == "l"), paired & (first == "r")])

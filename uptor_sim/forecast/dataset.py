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
    "TrainBatch",
    "Windows",
    "activity_group",
    "check_train_clips",
    "drop_exact",
    "load_phased",
    "phase_clip",
    "protocol_clips",
    "split_validation",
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
    progress: bool = False,
) -> list[PhasedClip]:
    """The catalog's locomotion clips of ``split`` under the split ``scheme`` for the protocol's (or the given)
    sources; each clip's ``split`` is its split under that scheme."""
    from uptor_sim.motion.sources import catalog

    protocol = get_protocol(protocol)
    wanted = tuple(sources or protocol.sources)
    unknown = sorted(set(wanted) - {"cmu", "bandai"})
    if unknown:
        raise UptorSimError(f"protocol {protocol.name!r}: no catalog for data source(s) {unknown}; pass files")
    entries = [
        e for s in wanted for e in catalog(s, locomotion_only=protocol.locomotion_only, split=split, scheme=scheme)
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
    """Random rigid motion and mirroring of training windows, and a random sub-frame phase."""

    rotate: bool = True
    translate_m: float = 5.0  # uniform in a square of this half-width
    mirror_p: float = 0.5
    phase: bool = True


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
        dropped = np.where(rng.random((windows, 1)) < self.burst_p, self._bursts(rng, rate, frames), independent)
        dropped &= rng.random((windows, 1)) >= self.clean_p
        cap = int(np.floor(self.max_fraction * frames))
        order = np.argsort(np.argsort(np.where(dropped, rng.random(dropped.shape), np.inf), axis=1), axis=1)
        return ~(dropped & (order < cap))

    def _bursts(self, rng: np.random.Generator, rate: np.ndarray, frames: int) -> np.ndarray:
        """Missing-frame masks of a 2-state Markov chain with stationary missing fraction ``rate [W, 1]``.

        Sampled through its holding times: alternating runs of geometric length (missing runs of mean
        ``mean_burst_frames``, present runs of mean ``mean_burst_frames * (1 - rate) / rate``).
        """
        windows = rate.shape[0]
        leave_missing = 1.0 / self.mean_burst_frames
        enter_missing = np.clip(rate * leave_missing / np.maximum(1.0 - rate, 1e-9), 1e-6, 1.0)  # [W, 1]
        start_missing = rng.random((windows, 1)) < rate
        run = np.arange(frames)[None, :]  # run k of a window
        run_missing = (run % 2 == 0) == start_missing  # runs alternate, starting in the drawn state
        lengths = np.where(
            run_missing,
            rng.geometric(leave_missing, size=(windows, frames)),
            rng.geometric(np.broadcast_to(enter_missing, (windows, frames))),
        )
        ends = np.cumsum(lengths, axis=1)  # frame index where each run stops
        run_of_frame = (ends[:, None, :] <= np.arange(frames)[None, :, None]).sum(axis=2)  # [W, T]
        return np.take_along_axis(run_missing, run_of_frame, axis=1)


def drop_exact(rng: np.random.Generator, windows: int, frames: int, rate: float) -> np.ndarray:
    """``[windows, frames]`` keep-mask dropping exactly ``round(rate * frames)`` uniformly chosen frames per window
    (at most ``frames - 1``), the evaluation's missing-frame condition."""
    count = min(round(rate * frames), frames - 1)
    order = np.argsort(np.argsort(rng.random((windows, frames)), axis=1), axis=1)
    return order >= count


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
    """

    def __init__(
        self,
        clips: Sequence[PhasedClip],
        protocol: Protocol | str,
        *,
        stride: int = 1,
        augmentation: Augmentation | None = None,
        drops: FrameDrops | None = None,
        seed: int = 0,
        motion_transform: bool = True,
    ) -> None:
        self.protocol = get_protocol(protocol)
        self.skeleton = get_skeleton(self.protocol.skeleton)
        self.clips = list(clips)
        self.augmentation, self.drops = augmentation, drops
        self.seed, self.motion_transform = seed, motion_transform
        length = self.protocol.window_frames
        starts = [c.window_starts(length, stride) for c in self.clips]
        self.index = np.concatenate(
            [np.stack([np.full(s.size, i), s], 1) for i, s in enumerate(starts)] + [np.zeros((0, 2), np.int64)]
        ).astype(np.int64)
        if not len(self.index):
            raise UptorSimError(f"protocol {self.protocol.name!r}: no windows of {length} frames in the given clips")
        self._phases = np.array([c.num_phases for c in self.clips])
        self._stack_clips()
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

    def set_epoch(self, epoch: int) -> None:
        """Reseed the augmentation stream for ``epoch`` (same seed and epoch, same batches)."""
        self.rng = np.random.default_rng([self.seed, epoch])

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, indices: Sequence[int]) -> dict[str, np.ndarray]:
        """One batch of world-frame windows (augmented, with drops) for the windows ``indices``."""
        rng, aug = self.rng, self.augmentation
        clip, start = self.index[np.asarray(indices, dtype=np.int64)].T
        n = clip.size
        phase = rng.integers(0, self._phases[clip]) if aug is not None and aug.phase else np.zeros(n, np.int64)
        frames = (self._offsets[clip, phase] + start)[:, None] + np.arange(self.protocol.window_frames)
        joints = self._joints[frames]  # [B, L, J, 3]
        times = self._times[frames]
        if aug is not None:
            joints = self._augment(rng, aug, joints)
        n_in = self.protocol.observed
        keep = self.drops.sample(rng, n, n_in) if self.drops is not None else np.ones((n, n_in), dtype=bool)
        return {
            "observed": joints[:, :n_in] * keep[..., None, None],
            "observed_valid": keep,
            "observed_times": times[:, :n_in],
            "future": joints[:, n_in:],
            "future_times": times[:, n_in:],
        }

    def _augment(self, rng: np.random.Generator, aug: Augmentation, joints: np.ndarray) -> np.ndarray:
        n = joints.shape[0]
        mirror = rng.random(n) < aug.mirror_p
        flipped = joints[:, :, self.skeleton.mirror_permutation] * np.asarray([1.0, -1.0, 1.0], np.float32)
        joints = np.where(mirror[:, None, None, None], flipped, joints)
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

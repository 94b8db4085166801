"""Replayed people: recorded clips placed in the world by a rigid transform and sampled at simulation time.

A :class:`ReplayedPerson` holds one clip (mapped to ``nav17`` or kept on its native skeleton),
resampled once to a uniform rate and placed so that its root path starts at the scenario's
``(x, y)`` heading along ``heading_rad``, with its lowest body capsule touching the floor.
:class:`People` stacks every person's track into padded arrays so that one call samples all of
them with integer index arithmetic (no per-person Python in the hot path) and turns joint
positions into one capsule pose per bone for the scene's mocap bodies.

Clip time ``u`` of a person at sim time ``t`` is ``(t - time_offset_s) * speed_scale``. Before
``u = 0`` and after the clip's end the person holds the first or last frame (``hold``), is absent
(``vanish``), or walks (``loop``): a walking clip is cut to its cruising stretch, and before it the
person repeats its first stride cycle, after it its last one (each ending on the frame whose pose
best matches the cycle's start), every repetition re-placed where the previous one ended and the
pose difference left at the seam blended out over ``SEAM_BLEND_S`` with bone lengths kept. A
looping walker has always been walking, walks in along the clip's first heading, turns where the
clip turns, and walks on along its last heading: nobody freezes or jumps back.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal, NamedTuple, Protocol

import numpy as np

from uptor_sim.errors import ScenarioError, UptorSimError
from uptor_sim.geometry import bone_radii
from uptor_sim.motion.clip import MotionClip
from uptor_sim.motion.io import load_clip
from uptor_sim.motion.sources import DATA_ENV, CatalogEntry, catalog, data_root
from uptor_sim.skeletons import Skeleton

if TYPE_CHECKING:
    from uptor_sim.sim.scenario import Scenario

__all__ = [
    "CLIP_CACHE_SIZE",
    "HEADING_WINDOW_S",
    "PERSON_CACHE_SIZE",
    "People",
    "ReplayedPerson",
    "cached_catalog",
    "cached_data_root",
    "load_clip_ref",
    "placed_person",
    "resolve_clip",
]

OnEnd = Literal["hold", "loop", "vanish"]
HEADING_WINDOW_S = 0.5  # the stretch of root motion whose displacement defines a heading ...
HEADING_MAX_WINDOW_S = 2.0  # ... stretched up to this long ...
HEADING_DISTANCE_M = 0.5  # ... until the root has moved this far
MIN_HEADING_DISPLACEMENT_M = 0.1  # below this the person barely moves: fall back to body facing
MIN_BONE_LENGTH_M = 1e-3  # shorter bones (coincident joints) become spheres
SEAM_BLEND_S = 0.4  # a loop's seam: the pose difference left at the cut fades out over this long
LOOP_SEARCH_S = 1.2  # the loop's end is the best pose match to its start among the last this-many seconds
LOOP_MIN_S = 1.0  # a loop is at least this long
LOCOMOTION_SPEED_MPS = 0.3  # clips whose median root speed is below this are not walks: the loop keeps their start
CRUISE_FRACTION = 0.7  # a walk's steady stretch is where its smoothed root speed is at least this share of the median
SPEED_SMOOTHING_S = 0.5  # window of the moving average of the root speed


class PlacementLike(Protocol):
    """Anything with a start position in metres and a heading in radians (e.g. a scenario's ``Placement``)."""

    x: float
    y: float
    heading_rad: float


# --- clip references ------------------------------------------------------------------------------

CLIP_CACHE_SIZE = 2048  # clips (and their placement-free preparations) kept: above a catalog's ~1,000, still bounded
PERSON_CACHE_SIZE = 64  # placed people kept: every person of the latest random scenarios, drawn and then replayed


@functools.lru_cache(maxsize=8)
def _data_root_for(configured: str, cache_home: str, home: str) -> Path:
    """:func:`data_root` for one value of each setting it reads (the arguments are the cache key)."""
    return data_root()


def cached_data_root() -> Path:
    """The data root, resolved once per value of ``$UPTOR_SIM_DATA``, ``$XDG_CACHE_HOME`` and ``$HOME``.

    Resolving the root touches the filesystem; reading the settings does not, so a process that changes
    them (as tests do) still gets the root they name.
    """
    environ = os.environ
    return _data_root_for(environ.get(DATA_ENV, ""), environ.get("XDG_CACHE_HOME", ""), environ.get("HOME", ""))


@functools.lru_cache(maxsize=4)
def _catalog_at(root: str) -> tuple[CatalogEntry, ...]:
    return tuple(catalog(root=root))


@functools.lru_cache(maxsize=4)
def _clip_paths_at(root: str) -> dict[str, Path]:
    """Clip id to file of every catalog entry under ``root`` (the first entry of an id, as a scan would find)."""
    paths: dict[str, Path] = {}
    for entry in _catalog_at(root):
        paths.setdefault(entry.clip_id, entry.path)
    return paths


def cached_catalog(root: str | Path | None = None) -> tuple[CatalogEntry, ...]:
    """Every catalog entry under ``root`` (default: the current data root), read once per root and process."""
    return _catalog_at(str(cached_data_root() if root is None else root))


def resolve_clip(ref: str) -> Path:
    """The file of a clip reference: a catalog id (``cmu:07_01``) or a path (relative to the data root)."""
    root = cached_data_root()
    path = Path(ref).expanduser()
    if path.suffix:
        resolved = path if path.is_absolute() else root / path
        if not resolved.is_file():
            raise ScenarioError(f"clip {ref!r}: no such file {resolved}")
        return resolved
    found = _clip_paths_at(str(root)).get(ref)
    if found is None:
        raise ScenarioError(f"clip {ref!r}: not a catalog id under {root} (see `uptor-sim data list`)")
    return found


@functools.lru_cache(maxsize=CLIP_CACHE_SIZE)
def _load(path: str) -> MotionClip:
    return load_clip(path)


def load_clip_ref(ref: str) -> MotionClip:
    """The clip a scenario refers to, loaded once per process (clips are immutable)."""
    return _load(str(resolve_clip(ref)))


def _travel_heading(track: np.ndarray, root: int, facing: np.ndarray, frame: int, rate_hz: float, sign: int) -> float:
    """Direction of the root's travel from ``frame`` onwards (``sign`` +1) or up to it (-1), in radians.

    The displacement is taken over ``HEADING_WINDOW_S``, stretched up to ``HEADING_MAX_WINDOW_S`` until
    the root has moved ``HEADING_DISTANCE_M`` (so that a start from rest is not read off its first sway);
    when it moves less than ``MIN_HEADING_DISPLACEMENT_M`` even then, the circular mean of the body
    facing (``facing [T]``) over those frames is used instead.
    """
    last = track.shape[0] - 1
    low, high = round(HEADING_WINDOW_S * rate_hz), round(HEADING_MAX_WINDOW_S * rate_hz)
    others = np.clip(frame + sign * np.arange(low, high + 1), 0, last)
    steps = (track[others, root, :2].astype(np.float64) - track[frame, root, :2]) * sign
    distances = np.hypot(steps[:, 0], steps[:, 1])
    far = distances >= HEADING_DISTANCE_M
    pick = int(np.argmax(far)) if far.any() else len(others) - 1
    if distances[pick] >= MIN_HEADING_DISPLACEMENT_M:
        return math.atan2(steps[pick, 1], steps[pick, 0])
    a, b = sorted((frame, int(others[pick])))
    return math.atan2(np.sin(facing[a : b + 1]).mean(), np.cos(facing[a : b + 1]).mean())


def _yaw_about(points: np.ndarray, yaw_rad: float, pivot_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """Rotate ``[..., 3]`` points by ``yaw_rad`` about the vertical through ``pivot_xy``, moving the pivot to target."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    x, y = points[..., 0] - pivot_xy[0], points[..., 1] - pivot_xy[1]
    out = points.copy()
    out[..., 0] = c * x - s * y + target_xy[0]
    out[..., 1] = s * x + c * y + target_xy[1]
    return out


def _facing(clip: MotionClip) -> np.ndarray:
    """``[T]`` body facing of a clip; zero for a skeleton without hips and shoulders to read it from."""
    try:
        return clip.facing()
    except (UptorSimError, KeyError):
        return np.zeros(clip.num_frames)


def _root_speed(joints: np.ndarray, root: int, rate_hz: float) -> np.ndarray:
    """``[T]`` horizontal root speed (m/s), a centred moving average over ``SPEED_SMOOTHING_S``."""
    steps = np.hypot(*np.diff(joints[:, root, :2].astype(np.float64), axis=0).T) * rate_hz
    speed = np.concatenate([steps[:1], steps]) if len(steps) else np.zeros(len(joints))
    width = max(1, round(SPEED_SMOOTHING_S * rate_hz))
    return np.convolve(
        np.pad(speed, (width // 2, width - 1 - width // 2), mode="edge"), np.ones(width) / width, "valid"
    )


def _local_poses(joints: np.ndarray, root: int, facing: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``[F, J, 3]`` poses of ``frames`` relative to the root's ground point and turned to face +x."""
    local = joints[frames].astype(np.float64) - joints[frames, root][:, None] * np.array([1.0, 1.0, 0.0])
    c, s = np.cos(-facing[frames])[:, None], np.sin(-facing[frames])[:, None]
    local[..., 0], local[..., 1] = c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1]
    return local


def _cruising_stretch(joints: np.ndarray, root: int, rate_hz: float) -> tuple[int, int]:
    """``(first, last)`` frames of a walk's cruising stretch (smoothed root speed at least ``CRUISE_FRACTION``
    of its median); the whole clip when it is no walk (median speed under ``LOCOMOTION_SPEED_MPS``)."""
    speed = _root_speed(joints, root, rate_hz)
    median = float(np.median(speed))
    cruising = speed >= CRUISE_FRACTION * median
    if median < LOCOMOTION_SPEED_MPS or not cruising.any():
        return 0, len(joints) - 1
    return int(np.argmax(cruising)), int(len(joints) - 1 - np.argmax(cruising[::-1]))


def _cycle_end(joints: np.ndarray, root: int, facing: np.ndarray, rate_hz: float, cut: int, sign: int) -> int:
    """The frame ``LOOP_MIN_S`` to ``LOOP_MIN_S + LOOP_SEARCH_S`` after (``sign`` +1) or before (-1) ``cut``
    whose pose best matches the pose at ``cut``: the other end of a stride cycle to repeat."""
    last = len(joints) - 1
    offsets = np.arange(round(LOOP_MIN_S * rate_hz), round((LOOP_MIN_S + LOOP_SEARCH_S) * rate_hz) + 1)
    candidates = np.unique(np.clip(cut + sign * offsets, 0, last))
    candidates = candidates[candidates != cut]
    if candidates.size == 0:
        return last if sign > 0 else 0
    poses = _local_poses(joints, root, facing, np.concatenate([[cut], candidates]))
    mismatch = np.linalg.norm(poses[1:] - poses[0], axis=-1).mean(axis=-1)
    return int(candidates[np.argmin(mismatch)])


class _Cycle(NamedTuple):
    """A stride cycle a looping person repeats: frames ``start..end`` of the placed track and its step.

    Each repetition is moved by ``step_m [3]`` (the cycle's start root to its end root, in x and y) from the
    previous one, so the walker keeps their heading; ``seam_m [J, 3]`` is the pose difference left where one
    repetition meets the next (added to the later one with a fading weight).
    """

    start: int
    end: int
    step_m: np.ndarray
    seam_m: np.ndarray

    @classmethod
    def of(cls, track: np.ndarray, root: int, start: int, end: int, looping: bool) -> _Cycle:
        """The cycle ``start..end`` of ``track [T, J, 3]`` (no step and no seam unless ``looping``)."""
        step = (track[end, root] - track[start, root]) * np.array([1.0, 1.0, 0.0]) if looping else np.zeros(3)
        seam = track[end] - (track[start] + step) if looping else np.zeros(track.shape[1:])
        return cls(start, end, _frozen(step.astype(np.float32)), _frozen(seam.astype(np.float32)))


# --- one person -------------------------------------------------------------------------------------


class _Prepared(NamedTuple):
    """What a person takes from a clip before it is placed: the (nav17) skeleton's resampled joints, their
    facing (cut to the cruising stretch for a looping person), the rate and the half bone lengths."""

    skeleton: Skeleton
    looping: bool  # looping asked for, and more than one frame to loop
    rate_hz: float
    joints: np.ndarray
    facing: np.ndarray
    half_lengths_m: np.ndarray


@functools.lru_cache(maxsize=CLIP_CACHE_SIZE)
def _prepared(clip: MotionClip, skeleton: str, loop: bool) -> _Prepared:
    """The placement-free part of a :class:`ReplayedPerson`, computed once per clip object (clips are immutable
    and hash by identity): random scenarios place the same clips again and again, at every reset."""
    source = clip.to_skeleton("nav17") if skeleton == "nav17" else clip
    if source.num_frames > 1:
        source = source.resample(source.rate_hz)
    rate_hz = source.rate_hz if source.num_frames > 1 else 1.0
    looping = loop and source.num_frames > 1
    lengths = np.median(source.bone_lengths(), axis=0)
    joints, facing = source.joints, _facing(source)
    if looping:
        first, final = _cruising_stretch(joints, source.skeleton.root, rate_hz)
        joints, facing = joints[first : final + 1], facing[first : final + 1]
    half_lengths = np.where(lengths < MIN_BONE_LENGTH_M, 0.0, lengths / 2)
    return _Prepared(source.skeleton, looping, rate_hz, _frozen(joints), _frozen(facing), _frozen(half_lengths))


class ReplayedPerson:
    """One recorded person placed in the world; ``joints_at(t_s)`` gives their joints at sim time ``t_s``.

    A person is immutable (its arrays are read-only), so one can be shared: :func:`placed_person` hands out
    the same person for the same clip and arguments.

    The placement anchors the root at the clip time where the person's motion begins in the sim,
    ``max(0, -time_offset_s * speed_scale)``: the root is at ``(placement.x, placement.y)`` there, and
    its direction of travel from there (the displacement over the next 0.5 s, stretched up to 2 s
    until it covers 0.5 m; the body facing when the person barely moves) is ``placement.heading_rad``.
    A constant shift in z puts the lowest capsule surface over the whole clip on the floor.
    """

    def __init__(
        self,
        clip: MotionClip,
        placement: PlacementLike,
        on_end: OnEnd = "hold",
        time_offset_s: float = 0.0,
        skeleton: Literal["nav17", "native"] = "nav17",
        speed_scale: float = 1.0,
    ) -> None:
        if on_end not in ("hold", "loop", "vanish"):
            raise ScenarioError(f"on_end: expected hold, loop or vanish, found {on_end!r}")
        if skeleton not in ("nav17", "native"):
            raise ScenarioError(f"skeleton: expected nav17 or native, found {skeleton!r}")
        if not speed_scale > 0:
            raise ScenarioError(f"speed_scale: expected a positive factor, found {speed_scale}")
        prepared = _prepared(clip, skeleton, on_end == "loop")
        looping = prepared.looping
        self.clip_id = clip.meta.clip_id
        self.skeleton = prepared.skeleton
        self.on_end: OnEnd = on_end
        self.time_offset_s = float(time_offset_s)
        self.speed_scale = float(speed_scale)
        self.rate_hz = prepared.rate_hz
        self.bones = _frozen(np.asarray(self.skeleton.edges, dtype=np.int64).reshape(-1, 2))
        self.radii_m = _radii(self.skeleton)
        self.half_lengths_m = prepared.half_lengths_m
        root = self.skeleton.root
        joints, facing = prepared.joints, prepared.facing
        last = len(joints) - 1
        self.duration_s = last / self.rate_hz
        anchor = round(min(max(0.0, -self.time_offset_s * self.speed_scale) * self.rate_hz, last))
        yaw = placement.heading_rad - _travel_heading(joints, root, facing, anchor, self.rate_hz, 1)
        pivot = joints[anchor, root, :2].astype(np.float64)
        track = _yaw_about(joints.astype(np.float64), yaw, pivot, np.asarray([placement.x, placement.y]))
        if len(self.bones):
            low = np.minimum(track[:, self.bones[:, 0], 2], track[:, self.bones[:, 1], 2]) - self.radii_m
            track[..., 2] -= low.min()
        self.track = _frozen(track.astype(np.float32))
        # the stride cycles repeated before the clip (frames 0..walk_in_end) and after it (walk_on_start..last)
        facing = facing + yaw
        cycles = (
            (0, _cycle_end(track, root, facing, self.rate_hz, 0, 1)),
            (_cycle_end(track, root, facing, self.rate_hz, last, -1), last),
        ) if looping else ((0, last), (0, last))  # fmt: skip
        self.cycles = tuple(_Cycle.of(track, root, a, b, looping) for a, b in cycles)

    @functools.cached_property
    def _alone(self) -> _Tracks:
        """This person's track alone, for :meth:`joints_at` and :meth:`active_at`: built on first use, since
        most people are only ever sampled together with the others (:class:`People`)."""
        return _Tracks([self])

    def root_path_xy(self) -> np.ndarray:
        """``[T, 2]`` the placed root path over one pass of the clip."""
        return self.track[:, self.skeleton.root, :2]

    def joints_at(self, t_s: float) -> np.ndarray:
        """``[J, 3]`` joint positions (metres, world frame) at sim time ``t_s``."""
        return self._alone.at(t_s)[0][0]

    def active_at(self, t_s: float) -> bool:
        """Whether the person is in the scene at ``t_s`` (False only outside the clip for ``vanish``)."""
        return bool(self._alone.at(t_s)[1][0])

    def __repr__(self) -> str:
        return (
            f"ReplayedPerson({self.clip_id!r}, skeleton={self.skeleton.name!r}, on_end={self.on_end!r}, "
            f"time_offset_s={self.time_offset_s}, duration_s={self.duration_s:.2f})"
        )


class _Placement(NamedTuple):
    """A placement as plain numbers (what :func:`placed_person` keys its cache by)."""

    x: float
    y: float
    heading_rad: float


_placed = functools.lru_cache(maxsize=PERSON_CACHE_SIZE)(ReplayedPerson)  # keyed by its (hashable) arguments


def placed_person(
    clip: MotionClip,
    placement: PlacementLike,
    on_end: OnEnd = "hold",
    time_offset_s: float = 0.0,
    skeleton: Literal["nav17", "native"] = "nav17",
    speed_scale: float = 1.0,
) -> ReplayedPerson:
    """``ReplayedPerson(clip, placement, ...)``, built once for the latest ``PERSON_CACHE_SIZE`` argument sets.

    A random scenario places each person while it is drawn (to size the arena) and again when its scene is
    built; both get the same (immutable) person. The key is the clip object and the exact numbers.
    """
    plain = _Placement(placement.x, placement.y, placement.heading_rad)
    return _placed(clip, plain, on_end, time_offset_s, skeleton, speed_scale)


@functools.lru_cache(maxsize=16)
def _radii(skeleton: Skeleton) -> np.ndarray:
    """``[E]`` the capsule radii of a skeleton's bones (:func:`bone_radii`), worked out once per skeleton."""
    return _frozen(bone_radii(skeleton))


def _frozen(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array``: what a shared person or preparation holds can then not change under it."""
    view = array.view()
    view.flags.writeable = False
    return view


# --- many people ------------------------------------------------------------------------------------


def _column(values: Sequence[object], dtype: type = np.float64) -> np.ndarray:
    """``[P, 1]`` array of per-person values, shaped to broadcast against ``[P, N]`` sample times."""
    return np.asarray(values, dtype=dtype).reshape(len(values), 1)


class _Tracks:
    """Every person's placed track padded into one table and sampled for all people with integer index arithmetic.

    Row ``p * F + f`` of ``pairs [P * F, 2, J * 3]`` holds frames ``f`` and ``f + 1`` of person ``p`` (each
    track padded to ``F`` frames by repeating its last), so one gather fetches both ends of every
    interpolation. Sim time maps to a fractional frame ``t * gain + bias`` per person.
    """

    def __init__(self, persons: Sequence[ReplayedPerson]) -> None:
        count = len(persons)
        frames = max((len(p.track) for p in persons), default=1)
        self.num_joints = max((p.skeleton.num_joints for p in persons), default=0)
        tracks = np.zeros((count, frames + 1, self.num_joints, 3), dtype=np.float32)
        for i, person in enumerate(persons):
            track, joints = person.track, person.skeleton.num_joints
            tracks[i, : len(track), :joints] = track
            tracks[i, len(track) :, :joints] = track[-1]
            tracks[i, :, joints:] = tracks[i, :, person.skeleton.root, None]  # padded joints sit on the root
        flat = tracks.reshape(count, frames + 1, self.num_joints * 3)
        self.pairs = np.stack([flat[:, :-1], flat[:, 1:]], axis=2).reshape(count * frames, 2, self.num_joints * 3)
        self.base = _column([i * frames for i in range(count)], np.int64)
        rate, scale = _column([p.rate_hz for p in persons]), _column([p.speed_scale for p in persons])
        self.gain = rate * scale
        self.bias = -_column([p.time_offset_s for p in persons]) * self.gain
        self.last = _column([len(p.track) - 1 for p in persons])  # the clip's end, in frames
        self.loops = _column([p.on_end == "loop" and len(p.track) > 1 for p in persons], bool)
        self.any_loop = bool(self.loops.any())
        self.vanish = _column([p.on_end == "vanish" for p in persons], bool)
        self.any_vanish = bool(self.vanish.any())
        # per stride cycle (0 walks in before the clip, 1 walks on after it): frames, steps and seams
        self.cycle_start = [_column([p.cycles[c].start for p in persons]) for c in (0, 1)]
        self.cycle_period = [
            np.maximum(_column([p.cycles[c].end - p.cycles[c].start for p in persons]), 1e-9) for c in (0, 1)
        ]
        self.cycle_step = [
            np.array([p.cycles[c].step_m for p in persons], dtype=np.float32).reshape(count, 1, 1, 3) for c in (0, 1)
        ]
        seams = np.zeros((2, count, self.num_joints, 3), dtype=np.float32)
        for i, person in enumerate(persons):
            for c in (0, 1):
                seams[c, i, : person.skeleton.num_joints] = person.cycles[c].seam_m
        self.seams = seams[:, :, None]  # [2, P, 1, J, 3]
        self.seam_frames = np.maximum(_column([SEAM_BLEND_S * p.rate_hz * p.speed_scale for p in persons]), 1e-9)
        # a seam keeps bone lengths: joints are rebuilt from the root along the bones, whose ancestors
        # ``above [P, J, B]`` (bone b lies on the path from the root to joint j) come from the tree order
        bones = max((len(p.bones) for p in persons), default=0)
        self.bone_ends = np.zeros((count, bones, 2), dtype=np.int64)  # padded bones run root to root
        self.above = np.zeros((count, self.num_joints, bones), dtype=np.float32)
        self.roots = _column([p.skeleton.root for p in persons], np.int64)
        for i, person in enumerate(persons):
            self.bone_ends[i] = person.skeleton.root
            for b, (parent, child) in enumerate(person.bones):
                self.bone_ends[i, b] = parent, child
                self.above[i, child] = self.above[i, parent]
                self.above[i, child, b] = 1.0

    def sample(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(joints [P, N, J, 3], active [P, N])`` at sim times ``times_s [N]``."""
        return self._interpolate(times_s[None, :] * self.gain + self.bias)

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(joints [P, J, 3], active [P])`` at sim time ``t_s``."""
        joints, active = self._interpolate(t_s * self.gain + self.bias)
        return joints[:, 0], active[:, 0]

    def _interpolate(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints and presence at fractional clip frames ``frame [P, N]`` (consumed in place)."""
        present = ~(self.vanish & ((frame < 0.0) | (frame > self.last))) if self.any_vanish else None
        walk = self._cycles(frame) if self.any_loop else None
        if walk is not None:
            frame = walk[0]
        np.maximum(frame, 0.0, out=frame)
        np.minimum(frame, self.last, out=frame)
        lo = frame.astype(np.int64)
        fraction = frame - lo
        pair = self.pairs[lo + self.base]
        before = pair[..., 0, :]
        joints = pair[..., 1, :] - before
        joints *= fraction.astype(np.float32)[..., None]
        joints += before
        joints = joints.reshape(*frame.shape, self.num_joints, 3)
        if walk is not None:
            joints = self._walk(joints, *walk[1:])
        return joints, np.ones(frame.shape, dtype=bool) if present is None else present

    def _cycles(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]:
        """Where looping people are outside their clip: ``(frame, repetitions, after, fade)`` ``[P, N]``.

        Before the clip a person is in repetition ``k < 0`` of the walk-in cycle (frames ``0..end``), after it
        in ``k > 0`` of the walk-on cycle (``after``; frames ``start..last``); ``frame`` becomes the frame in
        the cycle, and ``fade`` the weight of the seam offset at the start of every repetition (the clip
        itself is the walk-in's ``k = 0``). ``repetitions`` and ``fade`` are None where nothing is to be done.
        """
        after = self.loops & (frame > self.last)
        outside = after | (self.loops & (frame < 0.0))
        start = np.where(after, self.cycle_start[1], 0.0)
        count = None
        if outside.any():
            period = np.where(after, self.cycle_period[1], self.cycle_period[0])
            relative = frame - np.where(after, self.last, 0.0)
            k = np.floor(relative / period)
            count = np.where(outside, k + after, 0.0)
            frame = np.where(outside, start + relative - k * period, frame)
        phase = (frame - start) / self.seam_frames
        near = self.loops & (phase < 1.0)
        if not near.any():
            return frame, count, after, None
        phase = np.clip(phase, 0.0, 1.0)
        return frame, count, after, np.where(near, 1.0 - phase * phase * (3.0 - 2.0 * phase), 0.0)

    def _walk(
        self, joints: np.ndarray, count: np.ndarray | None, after: np.ndarray, fade: np.ndarray | None
    ) -> np.ndarray:
        """``joints [P, N, J, 3]`` within their cycles moved to where the people are: seams blended, then the
        cycle's step taken ``count`` times."""
        if fade is not None:
            self._blend_seam(joints, fade, after)
        if count is not None:  # [P, N, 1, 3]: the repetitions' steps
            joints += count[..., None, None].astype(np.float32) * np.where(
                after[..., None, None], self.cycle_step[1], self.cycle_step[0]
            )
        return joints

    def _blend_seam(self, joints: np.ndarray, fade: np.ndarray, after: np.ndarray) -> None:
        """Add ``fade [P, N]`` of each person's seam offset (walk-on cycle's where ``after``) to ``joints [P, N,
        J, 3]`` in place, keeping bone lengths: the body is rebuilt from the moved root, each bone along its
        moved direction at its length before (a sum over each joint's ancestor bones)."""
        person, sample = np.nonzero(fade > 0.0)
        before = joints[person, sample]  # [K, J, 3]
        seam = np.where(after[person, sample, None, None], self.seams[1][person, 0], self.seams[0][person, 0])
        moved = before + fade[person, sample, None, None].astype(np.float32) * seam
        rows = np.arange(len(person))[:, None] * self.num_joints
        parent, child = (rows + self.bone_ends[person, :, k] for k in (0, 1))  # [K, B] into the flat joints
        flat_before, flat_moved = before.reshape(-1, 3), moved.reshape(-1, 3)
        bone = flat_before[child] - flat_before[parent]
        direction = flat_moved[child] - flat_moved[parent]
        scale = np.sqrt((bone * bone).sum(axis=-1) / np.maximum((direction * direction).sum(axis=-1), 1e-18))
        root = flat_moved[rows[:, 0] + self.roots[person, 0]][:, None]  # [K, 1, 3]
        joints[person, sample] = root + np.matmul(self.above[person], direction * scale[..., None])


class People:
    """Every replayed person of a scene, sampled together; arrays are padded to the largest skeleton.

    ``bones [P, B, 2]`` holds (parent, child) joint indices, ``bone_mask [P, B]`` marks real bones,
    ``joint_mask [P, J]`` real joints (all True when every person has the same skeleton).
    """

    def __init__(self, persons: Sequence[ReplayedPerson]) -> None:
        self.persons = tuple(persons)
        self._tracks = _Tracks(self.persons)
        count = len(self.persons)
        bones = max((len(p.bones) for p in self.persons), default=0)
        joints = self._tracks.num_joints
        self.bones = np.zeros((count, bones, 2), dtype=np.int64)
        self.bone_mask = np.zeros((count, bones), dtype=bool)
        self.radii_m = np.zeros((count, bones))
        self.half_lengths_m = np.zeros((count, bones))
        self.joint_mask = np.zeros((count, joints), dtype=bool)
        for i, person in enumerate(self.persons):
            n = len(person.bones)
            self.bones[i, :n], self.bone_mask[i, :n] = person.bones, True
            self.radii_m[i, :n], self.half_lengths_m[i, :n] = person.radii_m, person.half_lengths_m
            self.joint_mask[i, : person.skeleton.num_joints] = True
        rows = np.arange(count)[:, None] * joints
        self._parents, self._children = (rows + self.bones[..., 0]).ravel(), (rows + self.bones[..., 1]).ravel()

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> People:
        """Load and place every person of a scenario (people placed before are reused: :func:`placed_person`);
        a bad clip reference names its field path."""
        persons = []
        for i, person in enumerate(scenario.people):
            try:
                clip = load_clip_ref(person.clip)
            except UptorSimError as exc:
                raise ScenarioError(f"scenario {scenario.name!r}: people[{i}].clip: {exc}") from None
            persons.append(
                placed_person(
                    clip, person.placement, person.on_end, person.time_offset_s, person.skeleton, person.speed_scale
                )
            )
        return cls(persons)

    @property
    def num_people(self) -> int:
        return len(self.persons)

    @property
    def skeletons(self) -> tuple[Skeleton, ...]:
        return tuple(p.skeleton for p in self.persons)

    def state_at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(joints [P, J, 3] float32, active [P] bool)`` at sim time ``t_s``, in one pass."""
        return self._tracks.at(t_s)

    def joints_at(self, t_s: float) -> np.ndarray:
        """``[P, J, 3]`` float32 joint positions (metres, world frame) at sim time ``t_s``."""
        return self._tracks.at(t_s)[0]

    def active_at(self, t_s: float) -> np.ndarray:
        """``[P]`` bool: which people are in the scene at ``t_s``."""
        return self._tracks.at(t_s)[1]

    def states_at(self, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(joints [N, P, J, 3] float32, active [N, P] bool)`` at sim times ``times_s [N]``, in one pass."""
        joints, active = self._tracks.sample(np.asarray(times_s, dtype=np.float64))
        return np.ascontiguousarray(joints.transpose(1, 0, 2, 3)), np.ascontiguousarray(active.T)

    def future(self, t_s: float, horizon_s: float, rate_hz: float) -> np.ndarray:
        """``[P, T, J, 3]`` true joint positions at ``t_s + k / rate_hz``, ``k = 1 .. round(horizon_s * rate_hz)``."""
        steps = np.arange(1, round(horizon_s * rate_hz) + 1, dtype=np.float64)
        return self._tracks.sample(t_s + steps / rate_hz)[0]

    def bone_poses(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(pos [..., P, B, 3], quat [..., P, B, 4])`` of a capsule between each bone's parent and child joints
        (``joints [..., P, J, 3]``: one pose, or several times at once).

        ``pos`` is the bone's midpoint; ``quat`` (w, x, y, z) rotates +z onto the bone's axis, taken
        in its upward sense (a capsule is the same end for end), which keeps the rotation well away
        from the half turn that a bone along -z would otherwise need; a zero-length bone gets the identity.
        """
        lead = joints.shape[:-3]
        flat = joints.reshape(*lead, -1, 3)
        parent, child = flat[..., self._parents, :], flat[..., self._children, :]
        pos = np.add(parent, child, dtype=np.float64)
        pos *= 0.5
        axis = np.subtract(child, parent, dtype=np.float64)
        axis *= np.copysign(1.0, axis[..., 2:])
        # the half-way quaternion (|a| + a.z, z x a) = (|a| + az, -ay, ax, 0), normalised; az >= 0 keeps w >= |a|
        quat = np.zeros((*axis.shape[:-1], 4))
        quat[..., 0] = np.sqrt(np.einsum("...k,...k->...", axis, axis)) + axis[..., 2] + 1e-12
        quat[..., 1] = -axis[..., 1]
        quat[..., 2] = axis[..., 0]
        quat /= np.sqrt(np.einsum("...k,...k->...", quat, quat))[..., None]
        shape = (*lead, *self.bones.shape[:2])
        return pos.reshape(*shape, 3), quat.reshape(*shape, 4)

"""Forecast people on the plan's clock, and the memory that keeps people out of sight in the plan.

A :class:`PeopleForecast` holds the bodies the controller plans against, with the radius (m) each joint
may stray from its forecast. :class:`TrackMemory` carries a person who left the observation on their
last forecast (held at its end), with that radius grown by ``growth_mps`` per second since they were
last seen, up to ``max_extra_m``: a person nobody sees could have gone anywhere nearby, not nowhere.
The memory is bounded two ways, so the robot is never frozen by ghosts: a track is forgotten
``memory_s`` after it was last seen, and as soon as the sensor looks at where the person would be and
finds nobody there (``seen_empty``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from uptor_sim.skeletons import get_skeleton

__all__ = ["PeopleForecast", "TrackMemory", "resample_poses"]

NAV17 = get_skeleton("nav17")
_FORGET_CHECK_RADIUS_M = 0.5  # largest disk around a lost person's forecast root that must be seen empty


def resample_poses(times_s: np.ndarray, poses: np.ndarray, query_s: np.ndarray, *, extrapolate: bool) -> np.ndarray:
    """``poses [N, S, ...]`` at increasing ``times_s [N, S]`` sampled at ``query_s [Q]``: ``[N, Q, ...]``.

    Linear in time; before the first sample the first pose holds; after the last, the motion of the last two
    samples continues (``extrapolate``) or the last pose holds.
    """
    n, s = times_s.shape
    if s == 1:
        return np.broadcast_to(poses, (n, len(query_s), *poses.shape[2:])).copy()
    index = np.clip((times_s[:, None, :] <= query_s[None, :, None]).sum(axis=2) - 1, 0, s - 2)  # [N, Q]
    t0 = np.take_along_axis(times_s, index, axis=1)
    t1 = np.take_along_axis(times_s, index + 1, axis=1)
    weight = (query_s[None, :] - t0) / np.maximum(t1 - t0, 1e-9)
    weight = np.maximum(weight, 0.0) if extrapolate else np.clip(weight, 0.0, 1.0)
    trailing = (1,) * (poses.ndim - 2)
    p0 = np.take_along_axis(poses, index.reshape(*index.shape, *trailing), axis=1)
    p1 = np.take_along_axis(poses, index.reshape(*index.shape, *trailing) + 1, axis=1)
    return (p0 + (p1 - p0) * weight.reshape(*weight.shape, *trailing).astype(poses.dtype)).astype(np.float32)


@dataclass(frozen=True, eq=False)
class PeopleForecast:
    """Forecast nav17 bodies on the plan's grid: ``keypoints [P, Q, J, 3]`` at ``times_s [Q]`` (controller clock).

    ``fresh [P]`` is False for people carried from memory (out of sight now). ``radius_m [P, Q, J]`` is how
    far each joint may be from its forecast (the forecaster's 90 % radius, or the controller's fixed
    inflation, plus the growth of an unseen person's); None where the forecaster gave none. ``still [P]``
    marks people held still because the forecaster saw them standing.
    """

    track_ids: np.ndarray
    times_s: np.ndarray
    keypoints: np.ndarray
    fresh: np.ndarray
    radius_m: np.ndarray | None = None
    still: np.ndarray | None = None

    @classmethod
    def empty(cls, times_s: np.ndarray) -> PeopleForecast:
        joints, count = NAV17.num_joints, len(times_s)
        return cls(
            np.zeros(0, np.int64), times_s, np.zeros((0, count, joints, 3), np.float32), np.zeros(0, bool),
            np.zeros((0, count, joints), np.float32), np.zeros(0, bool),
        )  # fmt: skip

    def with_radius(self, radius_m: np.ndarray) -> PeopleForecast:
        """This forecast with ``radius_m [P, Q, J]`` as its spread."""
        still = np.zeros(len(self.track_ids), bool) if self.still is None else self.still
        return PeopleForecast(self.track_ids, self.times_s, self.keypoints, self.fresh, radius_m, still)


@dataclass(frozen=True, eq=False)
class _Lost:
    """What is remembered of one track: its last forecast (times, bodies, radii) and when it was last seen."""

    times_s: np.ndarray  # [S]
    keypoints: np.ndarray  # [S, J, 3]
    radius_m: np.ndarray  # [S, J]
    seen_s: float


class TrackMemory:
    """People out of sight, kept in the plan on their last forecast with a radius that grows while unseen."""

    def __init__(self, memory_s: float, growth_mps: float, max_extra_m: float) -> None:
        self.memory_s, self.growth_mps, self.max_extra_m = float(memory_s), float(growth_mps), float(max_extra_m)
        self._tracks: dict[int, _Lost] = {}

    def reset(self) -> None:
        self._tracks = {}

    def update(
        self,
        forecast: PeopleForecast,
        now_s: float,
        seen_empty: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> PeopleForecast:
        """``forecast`` (every radius given) plus the remembered people it lacks; remember those it holds.

        ``seen_empty(xy [K, 2], radius_m [K]) -> [K]`` says which disks the sensor sees empty now; the
        lost people whose forecast root lies in such a disk are forgotten.
        """
        times_s = forecast.times_s
        for track, poses, radii in zip(forecast.track_ids.tolist(), forecast.keypoints, forecast.radius_m, strict=True):
            self._tracks[track] = _Lost(times_s, poses, radii, now_s)
        seen = set(forecast.track_ids.tolist())
        self._tracks = {k: v for k, v in self._tracks.items() if now_s - v.seen_s <= self.memory_s}
        carried = [k for k in self._tracks if k not in seen]
        if not carried:
            return forecast
        lost = [self._tracks[k] for k in carried]
        held = resample_poses(np.stack([v.times_s for v in lost]), np.stack([v.keypoints for v in lost]), times_s,
                              extrapolate=False)  # fmt: skip
        base = resample_poses(np.stack([v.times_s for v in lost]), np.stack([v.radius_m for v in lost]), times_s,
                              extrapolate=False)  # fmt: skip
        unseen_s = times_s[None, :] - np.array([v.seen_s for v in lost])[:, None]  # [K, Q]
        extra = np.minimum(self.growth_mps * unseen_s, self.max_extra_m).astype(np.float32)
        if seen_empty is not None:
            root_now = held[:, 0, NAV17.root, :2]
            gone = seen_empty(root_now, np.minimum(extra[:, 0], _FORGET_CHECK_RADIUS_M))
            for track in np.asarray(carried)[gone].tolist():
                del self._tracks[track]
            keep = ~gone
            carried, held, base, extra = [k for k, g in zip(carried, gone, strict=True) if not g], held[keep], \
                base[keep], extra[keep]  # fmt: skip
            if not carried:
                return forecast
        still = np.zeros(len(forecast.track_ids), bool) if forecast.still is None else forecast.still
        return PeopleForecast(
            np.concatenate([forecast.track_ids, np.array(carried, dtype=np.int64)]),
            times_s,
            np.concatenate([forecast.keypoints, held]),
            np.concatenate([forecast.fresh, np.zeros(len(carried), bool)]),
            np.concatenate([forecast.radius_m, base + extra[..., None]]),
            np.concatenate([still, np.zeros(len(carried), bool)]),
        )

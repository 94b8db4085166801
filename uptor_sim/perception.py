"""What a keypoint sensor does to motion, as numpy functions over batches of windows (no scene, no torch).

The simulator's sensor (``uptor_sim.sim.sensor``) streams one capture at a time through a scene;
the forecaster's training corrupts thousands of recorded windows at once with the same effects:
capture times at the sensor's own rate with jitter, Gaussian noise whose standard deviation grows
with distance, per-joint dropout, whole-frame drops in bursts from a two-state Markov chain, too
few visible joints losing the detection. Latency changes nothing a forecaster reads (a history
ends at the newest frame that arrived; the controller asks for a longer horizon). :class:`SensorParams`
holds the numbers (the fields of ``SensorConfig`` that matter off-line), so the two stay comparable.
Every function takes its random draws from the given generator and is vectorised over windows.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

__all__ = [
    "SensorParams",
    "capture_slots",
    "joint_dropout",
    "markov_drops",
    "range_noise",
]


@dataclass(frozen=True)
class SensorParams:
    """The off-line part of a sensor preset: rate, timing, noise, losses (names and units as ``SensorConfig``)."""

    rate_hz: float = 10.0
    timestamp_jitter_s: float = 0.0
    latency_s: float = 0.0
    range_m: float = 8.0
    noise_sigma_m: float = 0.0
    noise_sigma_per_m: float = 0.0
    drop_rate: float = 0.0
    mean_burst_frames: float | None = None
    joint_dropout: float = 0.0
    min_visible_joints: int = 1

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SensorParams:
        """The params from any mapping of sensor settings (e.g. ``SensorConfig.model_dump()``); others ignored."""
        names = {f.name for f in fields(cls)}
        params = cls(**{k: v for k, v in values.items() if k in names})
        return replace(params, range_m=min(params.range_m, 12.0))  # "unlimited" range: people are within 12 m

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def markov_drops(rng: np.random.Generator, rate: np.ndarray, mean_burst: np.ndarray, frames: int) -> np.ndarray:
    """``[W, frames]`` bool, True where a frame is lost: a two-state chain with stationary loss ``rate [W]`` and
    mean lost-run length ``mean_burst [W]`` (>= 1), drawn through its holding times (geometric runs)."""
    rate = np.clip(np.asarray(rate, dtype=np.float64), 0.0, 0.95)[:, None]
    windows = rate.shape[0]
    leave_missing = 1.0 / np.maximum(np.asarray(mean_burst, dtype=np.float64), 1.0)[:, None]
    enter_missing = np.clip(rate * leave_missing / np.maximum(1.0 - rate, 1e-9), 1e-6, 1.0)
    start_missing = rng.random((windows, 1)) < rate
    run = np.arange(frames)[None, :]
    run_missing = (run % 2 == 0) == start_missing  # runs alternate, starting in the drawn state
    lengths = np.where(
        run_missing,
        rng.geometric(np.broadcast_to(leave_missing, (windows, frames))),
        rng.geometric(np.broadcast_to(enter_missing, (windows, frames))),
    )
    ends = np.cumsum(lengths, axis=1)
    run_of_frame = (ends[:, None, :] <= np.arange(frames)[None, :, None]).sum(axis=2)
    return np.take_along_axis(run_missing, run_of_frame, axis=1) & (rate > 0.0)


def capture_slots(
    rng: np.random.Generator, rate_hz: np.ndarray, jitter_s: np.ndarray, slot_dt_s: float, slots: int
) -> tuple[np.ndarray, np.ndarray]:
    """Which capture of a sensor at ``rate_hz [W]`` with Gaussian timing ``jitter_s [W]`` fills each of ``slots``
    grid slots ``slot_dt_s`` apart, the grid ending at the newest capture (as the forecaster's ``history_to_grid``
    anchors it): ``(offset_s [W, slots], filled [W, slots])``, the nearest capture within half a slot."""
    rate_hz = np.asarray(rate_hz, dtype=np.float64)[:, None]
    windows = rate_hz.shape[0]
    period_s = 1.0 / rate_hz
    captures = int(np.ceil(slots * slot_dt_s * rate_hz.max())) + 2
    bound = period_s / 3
    jitter = np.clip(rng.standard_normal((windows, captures)) * np.asarray(jitter_s)[:, None], -bound, bound)
    jitter[:, 0] = 0.0  # the newest capture defines the grid
    capture_s = (slots - 1) * slot_dt_s - np.arange(captures) * period_s + jitter
    slot_s = np.arange(slots) * slot_dt_s
    offset = capture_s[:, None, :] - slot_s[None, :, None]  # [W, slots, captures]
    inside = (offset > -0.5 * slot_dt_s) & (offset <= 0.5 * slot_dt_s + 1e-9)
    score = np.where(inside, np.abs(offset), np.inf)
    pick = np.argmin(score, axis=2)
    filled = np.isfinite(np.take_along_axis(score, pick[..., None], axis=2)[..., 0])
    return np.where(filled, np.take_along_axis(offset, pick[..., None], axis=2)[..., 0], 0.0), filled


def range_noise(
    rng: np.random.Generator,
    shape: tuple[int, ...],
    distance_m: np.ndarray,
    sigma_m: np.ndarray,
    sigma_per_m: np.ndarray,
) -> np.ndarray:
    """Gaussian noise of ``shape [W, ...]`` with per-window std ``sigma_m + sigma_per_m * distance_m`` (metres)."""
    std = np.asarray(sigma_m) + np.asarray(sigma_per_m) * np.asarray(distance_m)
    return (rng.standard_normal(shape) * std.reshape((-1,) + (1,) * (len(shape) - 1))).astype(np.float32)


def joint_dropout(rng: np.random.Generator, probability: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """``[W, T, J]`` bool, True where a joint is missing from its frame, with per-window ``probability [W]``."""
    return rng.random(shape) < np.asarray(probability)[:, None, None]

"""The two baselines every table carries: the last pose held still, and the last pose carried at constant velocity.

Both read histories with per-frame validity and real timestamps, so they take
exactly the input the learned models take. Shapes: ``keypoints [..., T, J, 3]``,
``valid [..., T]`` bool, ``timestamps [..., T]`` and ``future_times_s [..., K]`` in
seconds; the result is ``[..., K, J, 3]``. A history without any valid frame
gives zeros (callers flag it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["constant_velocity", "last_valid", "zero_velocity"]


def last_valid(valid: np.ndarray, rank: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Index of the ``rank``-th last valid frame along the last axis (0 = the last one) and whether it exists."""
    valid = np.asarray(valid, dtype=bool)
    frames = valid.shape[-1]
    count_after = np.cumsum(valid[..., ::-1], axis=-1)[..., ::-1] - valid  # valid frames strictly after t
    hit = valid & (count_after == rank)
    exists = hit.any(axis=-1)
    return np.where(exists, np.argmax(hit, axis=-1), frames - 1), exists


def _take_frame(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[..., index, ...]`` for one frame index per leading element (values ``[..., T, *rest]``)."""
    lead = index.ndim
    expanded = index.reshape(index.shape + (1,) * (values.ndim - lead))
    return np.take_along_axis(values, expanded, axis=lead).squeeze(lead)


def zero_velocity(keypoints: np.ndarray, valid: np.ndarray, future_times_s: np.ndarray) -> np.ndarray:
    """The last valid pose, held at every future time."""
    index, exists = last_valid(valid)
    pose = np.where(exists[..., None, None], _take_frame(np.asarray(keypoints), index), 0.0)
    steps = np.asarray(future_times_s).shape[-1]
    return np.broadcast_to(pose[..., None, :, :], (*pose.shape[:-2], steps, *pose.shape[-2:])).astype(np.float32)


def constant_velocity(
    keypoints: np.ndarray,
    valid: np.ndarray,
    timestamps: np.ndarray,
    future_times_s: np.ndarray,
    *,
    root: int = 0,
) -> np.ndarray:
    """The last valid pose carried rigidly along the root's last horizontal velocity.

    The velocity comes from the last two valid frames and their real timestamps, so gaps
    and irregular rates are handled exactly; with fewer than two valid frames it is zero.
    Only the horizontal (x, y) velocity is extrapolated: the vertical bob of a gait cycle
    would otherwise be carried for seconds.
    """
    keypoints = np.asarray(keypoints, dtype=np.float64)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    last, has_last = last_valid(valid, 0)
    prev, has_prev = last_valid(valid, 1)
    last_root = _take_frame(keypoints[..., root, :], last)
    prev_root = _take_frame(keypoints[..., root, :], prev)
    dt_s = _take_frame(timestamps, last) - _take_frame(timestamps, prev)
    velocity = np.where(has_prev[..., None], (last_root - prev_root) / np.where(has_prev, dt_s, 1.0)[..., None], 0.0)
    velocity[..., 2] = 0.0
    ahead_s = np.asarray(future_times_s, dtype=np.float64) - _take_frame(timestamps, last)[..., None]
    shift = ahead_s[..., :, None] * velocity[..., None, :]  # [..., K, 3]
    held = zero_velocity(keypoints, valid, future_times_s).astype(np.float64)
    moved = held + shift[..., :, None, :]
    return np.where(has_last[..., None, None, None], moved, 0.0).astype(np.float32)

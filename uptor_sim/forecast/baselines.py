"""The two baselines every table carries: the last pose held still, and the last pose carried at constant velocity.

Both read histories with per-frame validity and real timestamps, so they take
exactly the input the learned models take. Shapes: ``keypoints [..., T, J, 3]``,
``valid [..., T]`` bool, ``timestamps [..., T]`` and ``future_times_s [..., K]`` in
seconds; the result is ``[..., K, J, 3]``. A history without any valid frame
gives zeros (callers flag it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["VELOCITY_WINDOW_S", "constant_velocity", "last_valid", "root_velocity", "zero_velocity"]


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


VELOCITY_WINDOW_S = 0.4
"""How far back the constant-velocity baseline fits the root's velocity (a noisy sensor makes two frames useless)."""


def root_velocity(
    root_xyz: np.ndarray, valid: np.ndarray, timestamps: np.ndarray, *, window_s: float = VELOCITY_WINDOW_S
) -> np.ndarray:
    """Least-squares horizontal velocity ``[..., 3]`` of ``root_xyz [..., T, 3]`` over the valid frames of the last
    ``window_s`` seconds (at least the last two valid frames); zero with fewer than two valid frames."""
    last, has_last = last_valid(valid, 0)
    prev, has_prev = last_valid(valid, 1)
    t_last = _take_frame(timestamps, last)[..., None]
    frames = np.arange(valid.shape[-1])
    used = valid & ((timestamps >= t_last - window_s - 1e-9) | (frames >= prev[..., None]))
    used &= has_prev[..., None]
    weight = used.astype(np.float64)
    count = np.maximum(weight.sum(axis=-1, keepdims=True), 1.0)
    t_mean = (weight * timestamps).sum(axis=-1, keepdims=True) / count
    x_mean = (weight[..., None] * root_xyz).sum(axis=-2, keepdims=True) / count[..., None]
    dt = (timestamps - t_mean) * weight
    spread = np.maximum((dt * (timestamps - t_mean)).sum(axis=-1), 1e-12)
    velocity = (dt[..., None] * (root_xyz - x_mean)).sum(axis=-2) / spread[..., None]
    velocity[..., 2] = 0.0
    return np.where((has_prev & has_last)[..., None], velocity, 0.0)


def constant_velocity(
    keypoints: np.ndarray,
    valid: np.ndarray,
    timestamps: np.ndarray,
    future_times_s: np.ndarray,
    *,
    root: int = 0,
    window_s: float = VELOCITY_WINDOW_S,
) -> np.ndarray:
    """The last valid pose carried rigidly along the root's last horizontal velocity.

    The velocity is a least-squares fit over the valid frames of the last ``window_s`` seconds
    (:func:`root_velocity`), with their real timestamps, so gaps and irregular rates are handled
    exactly and sensor noise is not blown up by differencing two frames. Only the horizontal
    (x, y) velocity is extrapolated: the vertical bob of a gait cycle would otherwise be carried
    for seconds.
    """
    keypoints = np.asarray(keypoints, dtype=np.float64)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    last, has_last = last_valid(valid, 0)
    velocity = root_velocity(keypoints[..., root, :], valid, timestamps, window_s=window_s)
    ahead_s = np.asarray(future_times_s, dtype=np.float64) - _take_frame(timestamps, last)[..., None]
    shift = ahead_s[..., :, None] * velocity[..., None, :]  # [..., K, 3]
    held = zero_velocity(keypoints, valid, future_times_s).astype(np.float64)
    moved = held + shift[..., :, None, :]
    return np.where(has_last[..., None, None, None], moved, 0.0).astype(np.float32)

"""The two baselines every table carries: the last pose held still, and the last pose carried at constant velocity.

Both read histories with per-frame or per-joint validity and real timestamps, so
they take exactly the input the learned models take. Shapes: ``keypoints [..., T, J, 3]``,
``valid [..., T]`` or ``[..., T, J]`` bool, ``timestamps [..., T]`` and
``future_times_s [..., K]`` in seconds; the result is ``[..., K, J, 3]``. Each joint
starts from its own last valid position; a history without any valid frame gives
zeros (callers flag it). :func:`spread_radius` gives each baseline's error radius.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BASELINE_SPREAD_M",
    "VELOCITY_WINDOW_S",
    "constant_velocity",
    "last_valid",
    "root_velocity",
    "spread_radius",
    "zero_velocity",
]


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


def _joint_valid(valid: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    """``[..., T, J]`` validity from a per-frame ``[..., T]`` or per-joint mask."""
    valid = np.asarray(valid, dtype=bool)
    return np.broadcast_to(valid[..., None], keypoints.shape[:-1]) if valid.ndim == keypoints.ndim - 2 else valid


def _last_pose(keypoints: np.ndarray, joint_valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each joint at its last valid frame ``[..., J, 3]``, that frame's index ``[..., J]`` and whether it exists."""
    index, exists = last_valid(np.moveaxis(joint_valid, -1, -2))  # [..., J]
    pose = np.take_along_axis(np.asarray(keypoints), index[..., None, :, None], axis=-3)[..., 0, :, :]
    return np.where(exists[..., None], pose, 0.0), index, exists


def zero_velocity(keypoints: np.ndarray, valid: np.ndarray, future_times_s: np.ndarray) -> np.ndarray:
    """Each joint's last valid position, held at every future time."""
    pose, _, _ = _last_pose(keypoints, _joint_valid(valid, np.asarray(keypoints)))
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
    """Each joint's last valid position carried along the root's last horizontal velocity.

    The velocity is a least-squares fit over the frames of the last ``window_s`` seconds in which
    the root is valid (:func:`root_velocity`), with their real timestamps, so gaps and irregular
    rates are handled exactly and sensor noise is not blown up by differencing two frames. Only the
    horizontal (x, y) velocity is extrapolated: the vertical bob of a gait cycle would otherwise be
    carried for seconds. Each joint moves from the time it was last seen.
    """
    keypoints = np.asarray(keypoints, dtype=np.float64)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    joint_valid = _joint_valid(valid, keypoints)
    velocity = root_velocity(keypoints[..., root, :], joint_valid[..., root], timestamps, window_s=window_s)
    pose, index, exists = _last_pose(keypoints, joint_valid)
    seen_s = np.take_along_axis(timestamps, index, axis=-1)  # [..., J] when each joint was last seen
    ahead_s = np.asarray(future_times_s, dtype=np.float64)[..., :, None] - seen_s[..., None, :]  # [..., K, J]
    moved = pose[..., None, :, :] + ahead_s[..., None] * velocity[..., None, None, :]
    return np.where(exists[..., None, :, None], moved, 0.0).astype(np.float32)


BASELINE_SPREAD_M: dict[str, dict[float, tuple[float, float, float]]] = {
    "constant_velocity": {0.5: (0.063, 0.134, 0.029), 0.9: (0.191, 0.174, 0.401)},
    "zero_velocity": {0.5: (0.004, 1.202, -0.023), 0.9: (0.169, 1.388, 0.015)},
}
"""Error radius ``a + b * lead_s + c * lead_s ** 2`` (metres) that holds the true joint with probability 0.5 and
0.9, per baseline: least-squares parabolas through the per-step quantiles of its joint errors on the 4,363 nav-2s
training windows (stride 2) of the subject split (``uptor_sim.forecast.evaluate.fit_baseline_spread``); also the
default spread of any forecast that brings none."""


def spread_radius(
    lead_s: np.ndarray, joints: int, *, baseline: str = "constant_velocity", level: float = 0.9
) -> np.ndarray:
    """``[..., K, J]`` float32 error radius of a baseline at lead times ``lead_s [..., K]`` (seconds after the
    last observed frame), from :data:`BASELINE_SPREAD_M`; never below 2 cm."""
    a, b, c = BASELINE_SPREAD_M[baseline][level]
    lead_s = np.asarray(lead_s, dtype=np.float64)
    radius = np.maximum(a + b * lead_s + c * lead_s**2, 0.02)
    return np.broadcast_to(radius[..., None], (*radius.shape, joints)).astype(np.float32)

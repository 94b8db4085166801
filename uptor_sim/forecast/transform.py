"""The motion transformation: express a window in the person's own frame, and back.

UPTor predicts in a canonical frame whose origin is the root at the last observed
frame and whose x axis points along the person's heading, so that the model never
has to learn where in the world, or which way round, a person is. Every function
takes numpy arrays or torch tensors (the result has the input's type) and is
batched over any leading dimensions.

Heading, in order of preference: the horizontal root displacement from the valid
frame about ``delta`` frames before the last valid one; when that is shorter than
``min_displacement_m`` (standing, turning in place), the body's facing direction
from hips and shoulders at the last valid frame; when neither is defined, zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from uptor_sim.errors import DataFormatError

__all__ = ["CanonicalFrame", "canonical_frame", "to_canonical", "to_world"]

# A horizontal hip/shoulder span below this (metres) carries no facing direction.
_MIN_ACROSS_M = 1e-3


@dataclass(frozen=True)
class CanonicalFrame:
    """Origin ``[..., 3]`` (metres) and heading ``yaw_rad [...]`` of the canonical frame in the world."""

    origin: Any
    yaw_rad: Any


class _Ops:
    """The few array operations whose names differ between numpy and torch."""

    def __init__(self, like: Any) -> None:
        self.torch = _is_torch(like)
        if self.torch:
            import torch

            self.xp = torch
        else:
            self.xp = np

    def amax(self, x: Any, axis: int) -> Any:
        return x.amax(dim=axis) if self.torch else x.max(axis=axis)

    def amin(self, x: Any, axis: int) -> Any:
        return x.amin(dim=axis) if self.torch else x.min(axis=axis)

    def take(self, x: Any, index: Any, axis: int) -> Any:
        return self.xp.take_along_dim(x, index, dim=axis) if self.torch else np.take_along_axis(x, index, axis=axis)

    def arange(self, n: int, like: Any) -> Any:
        return self.xp.arange(n, device=like.device) if self.torch else np.arange(n)

    def asarray(self, x: Any, like: Any) -> Any:
        if self.torch:
            return self.xp.as_tensor(x, dtype=like.dtype, device=like.device)
        return np.asarray(x, dtype=like.dtype)


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def canonical_frame(
    keypoints: Any,
    valid: Any,
    *,
    root: int,
    delta: int = 3,
    left_right: tuple[tuple[int, int], tuple[int, int]] | None = None,
    min_displacement_m: float = 0.05,
) -> CanonicalFrame:
    """The canonical frame of observed ``keypoints [..., T, J, 3]`` given ``valid [..., T]`` (or ``[..., T, J]``).

    ``left_right = ((l_hip, r_hip), (l_shoulder, r_shoulder))`` enables the facing fallback. With a per-joint
    mask a frame counts as valid when its root is. A history without any valid frame gives origin 0, yaw 0.
    """
    ops = _Ops(keypoints)
    xp = ops.xp
    if keypoints.ndim < 3 or keypoints.shape[-1] != 3:
        raise DataFormatError(
            f"canonical_frame: 'keypoints' must have shape [..., T, J, 3], found {tuple(keypoints.shape)}"
        )
    per_frame = valid.ndim == keypoints.ndim - 2
    if tuple(valid.shape) != tuple(keypoints.shape[: -2 if per_frame else -1]):
        raise DataFormatError(
            f"canonical_frame: 'valid' must have shape [..., T] {tuple(keypoints.shape[:-2])} or [..., T, J] "
            f"{tuple(keypoints.shape[:-1])}, found {tuple(valid.shape)}"
        )
    joint_valid = xp.broadcast_to(valid[..., None] if per_frame else valid, keypoints.shape[:-1])
    frame_valid = joint_valid[..., root]
    num_frames = keypoints.shape[-3]
    frames = ops.arange(num_frames, keypoints)
    last = ops.amax(xp.where(frame_valid, frames, -1), axis=-1)  # [...]
    # The valid frame nearest to `last - delta` from below, else the earliest valid frame.
    earlier = ops.amax(xp.where(frame_valid & (frames <= last[..., None] - delta), frames, -1), axis=-1)
    first = ops.amin(xp.where(frame_valid, frames, num_frames), axis=-1)
    earlier = xp.where(earlier >= 0, earlier, first)
    any_valid = last >= 0
    last, earlier = xp.where(any_valid, last, 0), xp.where(any_valid, earlier, 0)

    last_pose = _frame_at(ops, keypoints, last)  # [..., J, 3]
    origin = last_pose[..., root, :] * any_valid[..., None]
    step = origin[..., :2] - _frame_at(ops, keypoints, earlier)[..., root, :2]
    moved = (step**2).sum(-1) >= min_displacement_m**2
    heading = xp.atan2(step[..., 1], step[..., 0])

    yaw = xp.where(moved, heading, 0.0)
    if left_right is not None:
        (l_hip, r_hip), (l_shoulder, r_shoulder) = left_right
        last_valid = _frame_at(ops, joint_valid[..., None], last)[..., 0]  # [..., J]
        hips_ok = last_valid[..., l_hip] & last_valid[..., r_hip]
        shoulders_ok = last_valid[..., l_shoulder] & last_valid[..., r_shoulder]
        across = (last_pose[..., l_hip, :2] - last_pose[..., r_hip, :2]) * hips_ok[..., None] + (
            last_pose[..., l_shoulder, :2] - last_pose[..., r_shoulder, :2]
        ) * shoulders_ok[..., None]
        faces = any_valid & ((across**2).sum(-1) >= _MIN_ACROSS_M**2)
        facing = xp.atan2(-across[..., 0], across[..., 1])  # forward = (L_y, -L_x)
        yaw = xp.where(~moved & faces, facing, yaw)
    yaw = xp.where(any_valid, yaw, 0.0)
    return CanonicalFrame(origin=origin, yaw_rad=yaw)


def _frame_at(ops: _Ops, x: Any, index: Any) -> Any:
    """``x[..., index, :, :]`` for a per-batch frame index ``index [...]`` into ``x [..., T, J, C]``."""
    picked = ops.take(x, index[..., None, None, None], axis=-3)
    return picked[..., 0, :, :]


def _rotate_z(ops: _Ops, points: Any, yaw_rad: Any) -> Any:
    """Rotate ``points [..., T, J, 3]`` about +z by ``yaw_rad [...]``."""
    c = ops.xp.cos(yaw_rad)[..., None, None]
    s = ops.xp.sin(yaw_rad)[..., None, None]
    x, y = points[..., 0], points[..., 1]
    return ops.xp.stack([c * x - s * y, s * x + c * y, points[..., 2]], -1)


def _frame_like(ops: _Ops, frame: CanonicalFrame, points: Any) -> tuple[Any, Any]:
    return ops.asarray(frame.origin, points), ops.asarray(frame.yaw_rad, points)


def to_canonical(points: Any, frame: CanonicalFrame) -> Any:
    """World ``points [..., T, J, 3]`` in the canonical frame: ``R(-yaw) (p - origin)``."""
    ops = _Ops(points)
    origin, yaw = _frame_like(ops, frame, points)
    return _rotate_z(ops, points - origin[..., None, None, :], -yaw)


def to_world(points: Any, frame: CanonicalFrame) -> Any:
    """Canonical ``points [..., T, J, 3]`` back in the world: ``R(yaw) p + origin`` (inverse of to_canonical)."""
    ops = _Ops(points)
    origin, yaw = _frame_like(ops, frame, points)
    return _rotate_z(ops, points, yaw) + origin[..., None, None, :]

"""The motion transformation: round trip, heading from displacement, facing fallback, numpy/torch agreement."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from uptor_sim.errors import DataFormatError
from uptor_sim.forecast.transform import CanonicalFrame, canonical_frame, to_canonical, to_world
from uptor_sim.skeletons import get_skeleton

NAV17 = get_skeleton("nav17")
LEFT_RIGHT = (
    (NAV17.index("l_hip"), NAV17.index("r_hip")),
    (NAV17.index("l_shoulder"), NAV17.index("r_shoulder")),
)

# A standing nav17 pose facing +x (its left side towards +y), metres.
STANDING_FACING_X = np.array(
    [
        [0.0, 0.0, 0.95], [0.0, -0.1, 0.9], [0.0, -0.1, 0.5], [0.0, -0.1, 0.08], [0.0, 0.1, 0.9],
        [0.0, 0.1, 0.5], [0.0, 0.1, 0.08], [0.0, 0.0, 1.1], [0.0, 0.0, 1.3], [0.0, 0.0, 1.5],
        [0.05, 0.0, 1.65], [0.0, 0.18, 1.4], [0.0, 0.2, 1.15], [0.0, 0.2, 0.9], [0.0, -0.18, 1.4],
        [0.0, -0.2, 1.15], [0.0, -0.2, 0.9],
    ],
    dtype=np.float32,
)  # fmt: skip


def _rotate(points: np.ndarray, yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
    return points @ rot.T


def person(heading_rad: float, speed_mps: float, frames: int = 10, dt_s: float = 0.1, facing_rad: float | None = None):
    """A person facing ``facing_rad`` (default: the heading) moving at ``speed_mps`` along ``heading_rad``."""
    pose = _rotate(STANDING_FACING_X, heading_rad if facing_rad is None else facing_rad)
    times = np.arange(frames) * dt_s
    step = np.array([np.cos(heading_rad), np.sin(heading_rad), 0.0], dtype=np.float32)
    return (pose[None] + (speed_mps * times)[:, None, None].astype(np.float32) * step).astype(np.float32)


def test_round_trip_error_below_1e_5_m_batched() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-20.0, 20.0, size=(2, 3, 10, 17, 3)).astype(np.float32)
    frame = CanonicalFrame(origin=rng.uniform(-20, 20, size=(2, 3, 3)).astype(np.float32),
                           yaw_rad=rng.uniform(-np.pi, np.pi, size=(2, 3)).astype(np.float32))  # fmt: skip
    back = to_world(to_canonical(points, frame), frame)
    assert back.dtype == np.float32 and back.shape == points.shape
    assert np.abs(back - points).max() < 1e-5
    tensor = torch.as_tensor(points)
    back_t = to_world(to_canonical(tensor, frame), frame)
    assert isinstance(back_t, torch.Tensor)
    assert (back_t - tensor).abs().max().item() < 1e-5


def test_walking_person_is_moved_to_origin_facing_x() -> None:
    world = person(heading_rad=2.0, speed_mps=1.3) + np.float32([5.0, -3.0, 0.0])
    valid = np.ones(10, dtype=bool)
    frame = canonical_frame(world, valid, root=0, left_right=LEFT_RIGHT)
    np.testing.assert_allclose(frame.yaw_rad, 2.0, atol=1e-5)
    canonical = to_canonical(world, frame)
    np.testing.assert_allclose(canonical[-1, 0], [0.0, 0.0, 0.0], atol=1e-5)  # root at the last frame
    travel = canonical[-1, 0] - canonical[0, 0]
    assert travel[0] > 1.0 and abs(travel[1]) < 1e-5  # moved along +x only
    left = canonical[-1, NAV17.index("l_hip")] - canonical[-1, NAV17.index("r_hip")]
    assert left[1] > 0.15  # the left hip is on the +y side


def test_standing_person_facing_y_falls_back_to_facing() -> None:
    rng = np.random.default_rng(1)
    world = person(heading_rad=0.0, speed_mps=0.0, facing_rad=np.pi / 2)
    world = world + rng.normal(scale=0.003, size=world.shape).astype(np.float32)  # sensor jitter, no motion
    frame = canonical_frame(world, np.ones(10, dtype=bool), root=0, left_right=LEFT_RIGHT)
    assert abs(float(frame.yaw_rad) - np.pi / 2) < 0.05


def test_standing_without_facing_information_gives_zero_yaw_not_noise() -> None:
    rng = np.random.default_rng(2)
    world = person(heading_rad=0.0, speed_mps=0.0, facing_rad=1.0) + rng.normal(scale=0.003, size=(10, 17, 3))
    frame = canonical_frame(world.astype(np.float32), np.ones(10, dtype=bool), root=0, left_right=None)
    assert float(frame.yaw_rad) == 0.0


def test_uses_last_valid_frame_and_skips_gaps() -> None:
    world = person(heading_rad=-1.0, speed_mps=1.0)
    valid = np.ones(10, dtype=bool)
    valid[[6, 8, 9]] = False  # last valid frame is 7; delta=3 reaches frame 4
    garbage = world.copy()
    garbage[~valid] = 100.0
    frame = canonical_frame(garbage, valid, root=0, left_right=LEFT_RIGHT)
    np.testing.assert_allclose(frame.origin, world[7, 0], atol=1e-6)
    np.testing.assert_allclose(frame.yaw_rad, -1.0, atol=1e-5)


def test_heading_uses_earliest_valid_frame_when_delta_reaches_before_it() -> None:
    world = person(heading_rad=0.5, speed_mps=1.0)
    valid = np.zeros(10, dtype=bool)
    valid[[8, 9]] = True  # only one step of 0.1 m available
    frame = canonical_frame(world, valid, root=0, delta=3, left_right=None)
    np.testing.assert_allclose(frame.yaw_rad, 0.5, atol=1e-5)


def test_no_valid_frame_gives_origin_zero_and_yaw_zero() -> None:
    world = person(heading_rad=1.0, speed_mps=1.0) + np.float32([3.0, 4.0, 0.0])
    frame = canonical_frame(world, np.zeros(10, dtype=bool), root=0, left_right=LEFT_RIGHT)
    np.testing.assert_array_equal(frame.origin, 0.0)
    assert float(frame.yaw_rad) == 0.0


def test_per_joint_mask_uses_root_validity() -> None:
    world = person(heading_rad=0.3, speed_mps=1.0)
    valid = np.ones((10, 17), dtype=bool)
    valid[9, 0] = False  # root missing in the last frame: frame 8 is the last valid root
    frame = canonical_frame(world, valid, root=0, left_right=LEFT_RIGHT)
    np.testing.assert_allclose(frame.origin, world[8, 0], atol=1e-6)
    np.testing.assert_allclose(frame.yaw_rad, 0.3, atol=1e-5)


def _batch(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """People walking, standing, partly invalid and fully invalid: ``[6, 10, 17, 3]`` and ``[6, 10]``."""
    headings = rng.uniform(-np.pi, np.pi, size=6)
    speeds = np.array([1.2, 0.0, 2.5, 0.3, 1.0, 0.0])
    world = np.stack([person(h, s, facing_rad=h + 0.4) for h, s in zip(headings, speeds, strict=True)])
    world = world + rng.uniform(-10, 10, size=(6, 1, 1, 3)).astype(np.float32)
    valid = rng.random((6, 10)) > 0.2
    valid[5] = False
    return world.astype(np.float32), valid


def test_numpy_and_torch_paths_agree() -> None:
    world, valid = _batch(np.random.default_rng(3))
    f_np = canonical_frame(world, valid, root=0, left_right=LEFT_RIGHT)
    f_t = canonical_frame(torch.as_tensor(world), torch.as_tensor(valid), root=0, left_right=LEFT_RIGHT)
    assert isinstance(f_t.origin, torch.Tensor) and isinstance(f_np.origin, np.ndarray)
    np.testing.assert_allclose(f_t.origin.numpy(), f_np.origin, atol=1e-6)
    np.testing.assert_allclose(f_t.yaw_rad.numpy(), f_np.yaw_rad, atol=1e-6)
    c_np = to_canonical(world, f_np)
    c_t = to_canonical(torch.as_tensor(world), f_t)
    np.testing.assert_allclose(c_t.numpy(), c_np, atol=1e-5)


def test_canonical_input_is_invariant_to_world_translation_and_rotation() -> None:
    rng = np.random.default_rng(4)
    world, valid = _batch(rng)
    base = to_canonical(world, canonical_frame(world, valid, root=0, left_right=LEFT_RIGHT))
    for _ in range(5):
        yaw = rng.uniform(-np.pi, np.pi)
        moved = _rotate(world, yaw) + rng.uniform(-10, 10, size=3).astype(np.float32)
        again = to_canonical(moved, canonical_frame(moved, valid, root=0, left_right=LEFT_RIGHT))
        rows = valid.any(axis=1)  # without any valid frame there is no frame to be invariant in
        np.testing.assert_allclose(again[rows], base[rows], atol=2e-5)


def test_bad_mask_shape_is_rejected_with_a_message() -> None:
    world = person(0.0, 1.0)
    with pytest.raises(DataFormatError, match="valid"):
        canonical_frame(world, np.ones(9, dtype=bool), root=0)

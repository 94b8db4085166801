"""MotionClip validation and its vectorised operations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uptor_sim import DataFormatError, MotionClip, get_skeleton, load_clip


def _walker(rate_hz: float = 120.0, seconds: float = 2.0, speed_mps: float = 1.2) -> MotionClip:
    """A synthetic nav17 body translating along +x, facing +x."""
    nav = get_skeleton("nav17")
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    rng = np.random.default_rng(0)
    body = rng.normal(0, 0.2, (nav.num_joints, 3)).astype(np.float32)
    body[nav.index("l_hip")] = (0.0, 0.1, 0.9)
    body[nav.index("r_hip")] = (0.0, -0.1, 0.9)
    body[nav.index("l_shoulder")] = (0.0, 0.2, 1.4)
    body[nav.index("r_shoulder")] = (0.0, -0.2, 1.4)
    joints = body[None] + (speed_mps * t)[:, None, None] * np.array([1, 0, 0], dtype=np.float32)
    return MotionClip(joints=joints, timestamps=t, skeleton=nav)


def test_shape_and_order_checks_name_the_field() -> None:
    nav = get_skeleton("nav17")
    with pytest.raises(DataFormatError, match=r"field 'joints'.*17 joints, found 3"):
        MotionClip(joints=np.zeros((4, 3, 3)), timestamps=np.arange(4.0), skeleton=nav)
    with pytest.raises(DataFormatError, match="field 'timestamps': not strictly increasing at frame 2"):
        MotionClip(joints=np.zeros((4, 17, 3)), timestamps=np.array([0, 1, 1, 2.0]), skeleton=nav)
    with pytest.raises(DataFormatError, match="field 'valid'"):
        MotionClip(joints=np.zeros((4, 17, 3)), timestamps=np.arange(4.0), skeleton=nav, valid=np.ones(3, bool))
    with pytest.raises(DataFormatError, match="non-finite"):
        MotionClip(joints=np.full((2, 17, 3), np.nan), timestamps=np.arange(2.0), skeleton=nav)


def test_speed_heading_facing() -> None:
    clip = _walker().transformed(yaw_rad=np.pi / 2)
    assert clip.speed()[5:-5] == pytest.approx(1.2, abs=1e-4)
    assert clip.heading()[10] == pytest.approx(np.pi / 2, abs=1e-4)
    assert clip.facing()[10] == pytest.approx(np.pi / 2, abs=1e-4)
    assert clip.distance_travelled_m() == pytest.approx(1.2 * clip.duration_s, rel=1e-4)


def test_resample_keeps_shared_timestamps_and_honours_gaps() -> None:
    clip = _walker()
    valid = np.ones(clip.num_frames, bool)
    valid[30:50] = False
    gappy = clip.replace(valid=valid)
    low = gappy.resample(10.0)
    assert low.rate_hz == pytest.approx(10.0)
    np.testing.assert_array_equal(low.joints, clip.joints[::12][: low.num_frames])
    np.testing.assert_array_equal(low.valid, valid[::12][: low.num_frames])
    # a sample between a valid and an invalid frame is invalid
    joints, ok = gappy.sample(np.array([29.5 / 120, 28.5 / 120]))
    assert ok.tolist() == [False, True]
    np.testing.assert_allclose(joints[1], (clip.joints[28] + clip.joints[29]) / 2, atol=1e-6)


def test_slice_transform_mirror_roundtrips() -> None:
    clip = _walker()
    part = clip.slice_time(0.5, 1.0)
    assert part.timestamps[0] >= 0.5 and part.timestamps[-1] <= 1.0 and part.num_frames == 61
    moved = clip.transformed(translation_m=(1.0, -2.0, 0.0), yaw_rad=0.7)
    back = moved.transformed(translation_m=(-1.0, 2.0, 0.0)).transformed(yaw_rad=-0.7)
    np.testing.assert_allclose(back.joints, clip.joints, atol=1e-5)
    np.testing.assert_array_equal(clip.mirrored().mirrored().joints, clip.joints)
    nav = clip.skeleton
    mirrored = clip.mirrored()
    np.testing.assert_allclose(mirrored.joints[:, nav.index("l_hip"), 1], -clip.joints[:, nav.index("r_hip"), 1])


def test_per_joint_validity_follows_skeleton_mapping(data_root: Path) -> None:
    clip = load_clip(data_root / "cmu/bvh/07/07_01.bvh")
    valid = np.ones(clip.joints.shape[:2], bool)
    valid[:, clip.skeleton.index("RightUpLeg")] = False
    nav = clip.replace(valid=valid).to_skeleton("nav17")
    assert nav.valid.shape == (clip.num_frames, 17)
    assert not nav.valid[:, 1].any() and nav.valid[:, [0, 2, 3]].all()
    np.testing.assert_array_equal(nav.joints[:, 0], clip.joints[:, 0])


@pytest.mark.data
def test_real_clip_mirror_and_resample(data_root: Path) -> None:
    clip = load_clip(data_root / "cmu/bvh/09/09_01.bvh")
    np.testing.assert_array_equal(clip.mirrored().mirrored().joints, clip.joints)
    low = clip.resample(10.0)
    shared = np.searchsorted(clip.timestamps, low.timestamps)
    np.testing.assert_allclose(low.joints, clip.joints[shared], atol=1e-6)
    assert clip.speed().mean() > 2.5

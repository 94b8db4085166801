"""The zero- and constant-velocity baselines on histories with gaps and irregular timestamps."""

from __future__ import annotations

import numpy as np

from uptor_sim.forecast.baselines import constant_velocity, last_valid, root_velocity, spread_radius, zero_velocity


def _moving_history() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two joints moving at (1.5, -0.5, 0.2) m/s, sampled at irregular times, with gaps."""
    times = np.array([[0.0, 0.07, 0.21, 0.30, 0.38, 0.52]])
    velocity = np.array([1.5, -0.5, 0.2])
    offsets = np.array([[0.0, 0.0, 1.0], [0.1, 0.2, 1.5]])
    keypoints = offsets[None, None] + times[..., None, None] * velocity  # [1, T, 2, 3]
    valid = np.array([[True, True, False, True, True, False]])
    return keypoints * valid[..., None, None], valid, times


def test_last_valid_finds_the_last_and_second_last_valid_frames() -> None:
    valid = np.array([[True, False, True, True, False], [False] * 5, [False, True, False, False, False]])
    index, exists = last_valid(valid)
    np.testing.assert_array_equal(exists, [True, False, True])
    np.testing.assert_array_equal(index[exists], [3, 1])
    index, exists = last_valid(valid, rank=1)
    np.testing.assert_array_equal(exists, [True, False, False])
    assert index[0] == 2


def test_zero_velocity_holds_the_last_valid_pose() -> None:
    keypoints, valid, times = _moving_history()
    future = times[:, -1:] + np.array([[0.1, 0.2, 0.3]])
    pred = zero_velocity(keypoints, valid, future)
    assert pred.shape == (1, 3, 2, 3) and pred.dtype == np.float32
    np.testing.assert_allclose(pred[0], np.broadcast_to(keypoints[0, 4], (3, 2, 3)), atol=1e-6)


def test_constant_velocity_extrapolates_horizontally_from_real_timestamps() -> None:
    keypoints, valid, times = _moving_history()
    future = times[:, -1:] + np.array([[0.1, 0.5, 2.0]])
    pred = constant_velocity(keypoints, valid, times, future, root=0)
    ahead = future[0] - times[0, 4]  # from the last valid frame, not the last slot
    expected = keypoints[0, 4][None] + ahead[:, None, None] * np.array([1.5, -0.5, 0.0])
    np.testing.assert_allclose(pred[0], expected, atol=1e-5)


def test_constant_velocity_with_one_or_no_valid_frame() -> None:
    keypoints, _, times = _moving_history()
    keypoints = np.concatenate([keypoints, keypoints])
    times = np.concatenate([times, times])
    valid = np.zeros((2, 6), dtype=bool)
    valid[0, 3] = True
    future = times[:, -1:] + np.array([[0.1, 0.2]])
    pred = constant_velocity(keypoints, valid, times, future)
    np.testing.assert_allclose(pred[0], np.broadcast_to(keypoints[0, 3], (2, 2, 3)), atol=1e-6)
    assert np.all(pred[1] == 0.0) and np.all(np.isfinite(pred))


def test_constant_velocity_fits_the_window_so_noise_is_not_amplified() -> None:
    rng = np.random.default_rng(0)
    times = np.arange(15)[None] / 15.0  # a 15 Hz sensor
    truth = np.array([1.2, 0.4, 0.0])
    keypoints = (times[0, :, None] * truth)[None, :, None, :] + rng.normal(0, 0.03, (200, 15, 1, 3))
    times = np.broadcast_to(times, (200, 15))
    valid = np.ones((200, 15), dtype=bool)
    fitted = root_velocity(keypoints[..., 0, :], valid, times)
    two_frames = root_velocity(keypoints[..., 0, :], valid, times, window_s=0.0)
    error_fit = np.linalg.norm(fitted[:, :2] - truth[:2], axis=1).mean()
    error_two = np.linalg.norm(two_frames[:, :2] - truth[:2], axis=1).mean()
    assert error_fit < 0.25 * error_two
    assert np.all(fitted[:, 2] == 0.0)
    # on exact data both read the true velocity
    exact = root_velocity((times[..., None] * truth)[:1], valid[:1], times[:1])
    np.testing.assert_allclose(exact[0], truth, atol=1e-9)


def test_baselines_start_each_joint_where_it_was_last_seen() -> None:
    keypoints, valid, times = _moving_history()
    joint_valid = np.repeat(valid[..., None], 2, axis=-1)
    joint_valid[0, 4, 1] = False  # joint 1 missing from the newest valid frame
    future = times[:, -1:] + np.array([[0.1, 0.5]])
    held = zero_velocity(keypoints, joint_valid, future)
    np.testing.assert_allclose(held[0, :, 0], np.broadcast_to(keypoints[0, 4, 0], (2, 3)), atol=1e-6)
    np.testing.assert_allclose(held[0, :, 1], np.broadcast_to(keypoints[0, 3, 1], (2, 3)), atol=1e-6)
    moved = constant_velocity(keypoints, joint_valid, times, future)
    velocity = np.array([1.5, -0.5, 0.0])  # the root's horizontal velocity, carried from each joint's last sighting
    expected = keypoints[0, 3, 1] + (future[0, :, None] - times[0, 3]) * velocity
    np.testing.assert_allclose(moved[0, :, 1], expected, atol=1e-5)


def test_baseline_spread_grows_with_lead_time_and_is_never_zero() -> None:
    lead_s = np.arange(1, 21) / 10.0
    for baseline in ("constant_velocity", "zero_velocity"):
        r50, r90 = (spread_radius(lead_s, 17, baseline=baseline, level=q) for q in (0.5, 0.9))
        assert r90.shape == (20, 17) and r90.dtype == np.float32
        assert np.all(r90 > r50) and np.all(r50 >= 0.02) and np.all(np.diff(r90[:, 0]) > 0)
    assert spread_radius(lead_s, 17, baseline="zero_velocity")[-1, 0] > spread_radius(lead_s, 17)[-1, 0]

"""The flat observation of learned planners: robot-frame geometry, masks, fixed size, forecasts, env checkers."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uptor_sim  # noqa: F401  (registers the environments)
from uptor_sim.control.features import FEATURE_BOUND, EncoderConfig, ObservationEncoder
from uptor_sim.errors import UptorSimError
from uptor_sim.skeletons import get_skeleton

NAV17 = get_skeleton("nav17")
CROSSING = Path(__file__).resolve().parents[1] / "scenarios" / "crossing.yaml"
ROOT = NAV17.root


def raw_observation(slots: int = 3, history: int = 4, yaw: float = math.pi / 2) -> dict[str, np.ndarray]:
    """A robot at (1, 2) facing ``yaw``, one person walking at 1 m/s along +x, seen in every frame (10 Hz)."""
    ages = np.arange(history)[::-1] * 0.1
    keypoints = np.zeros((slots, history, NAV17.num_joints, 3), np.float32)
    keypoints[0, :, :, 0] = (3.0 - ages)[:, None]  # x = 3 m now, 1 m/s
    keypoints[0, :, :, 1] = 2.0
    keypoints[0, :, :, 2] = np.linspace(0.1, 1.7, NAV17.num_joints)
    joint_valid = np.zeros((slots, history, NAV17.num_joints), np.int8)
    joint_valid[0] = 1
    joint_valid[0, -1, NAV17.names.index("head")] = 0  # the head missed in the newest frame
    frame_valid = np.zeros((slots, history), np.int8)
    frame_valid[0] = 1
    track_ids = np.full(slots, -1, np.int64)
    track_ids[0] = 7
    return {
        "robot": np.array([1.0, 2.0, math.cos(yaw), math.sin(yaw), 0.5, 0.0], np.float32),
        "goal": np.array([4.0, 0.0], np.float32),
        "keypoints": keypoints,
        "joint_valid": joint_valid,
        "frame_valid": frame_valid,
        "ages_s": np.tile(ages.astype(np.float32), (slots, 1)),
        "track_ids": track_ids,
    }


def person_frames(vector: np.ndarray, config: EncoderConfig, slot: int) -> np.ndarray:
    """``[frames, 2 + 4 * J]`` of a slot: (valid, age, then x, y, z, valid per joint)."""
    start = 11 + slot * config.person_size
    return vector[start + 1 : start + config.person_size].reshape(config.frames, -1)


def test_people_are_in_the_robot_frame_with_masks_and_ages() -> None:
    config = EncoderConfig(people=2, frames=2, joints=("pelvis", "head"))
    vector = ObservationEncoder(config).encode(raw_observation())
    assert vector.shape == (config.size,) and vector.dtype == np.float32
    assert vector[11] == 1.0 and vector[11 + config.person_size] == 0.0  # slot 0 present, slot 1 empty
    frames = person_frames(vector, config, 0)
    newest = frames[-1]
    assert newest[0] == 1.0 and newest[1] == pytest.approx(0.0)
    assert frames[0][1] == pytest.approx(0.1)  # the older frame's age
    # facing +y from (1, 2): a point at (3, 2) is 2 m to the right (robot y = -2)
    pelvis = newest[2:6]
    np.testing.assert_allclose(pelvis[:2] * config.position_scale_m, [0.0, -2.0], atol=1e-5)
    assert pelvis[3] == 1.0
    head = newest[6:10]
    np.testing.assert_array_equal(head, 0.0)  # missing: zero, mask 0
    assert not person_frames(vector, config, 1).any()
    goal = vector[6:11]
    np.testing.assert_allclose(goal, [0.8, 0.0, 0.8, 1.0, 0.0], atol=1e-6)


def test_size_is_fixed_whatever_the_slots_and_history_of_the_env() -> None:
    config = EncoderConfig(people=4, frames=3)
    encoder = ObservationEncoder(config)
    small, large = encoder.encode(raw_observation(1, 2)), encoder.encode(raw_observation(6, 16))
    assert small.shape == large.shape == (config.size,)
    # the same person, newest frame, whatever the history length
    np.testing.assert_allclose(person_frames(small, config, 0)[-1], person_frames(large, config, 0)[-1], atol=1e-6)
    assert not person_frames(small, config, 0)[0].any()  # a history shorter than `frames` pads the oldest


def test_far_values_are_clipped_to_the_box() -> None:
    observation = raw_observation()
    observation["goal"] = np.array([500.0, -500.0], np.float32)
    vector = ObservationEncoder(EncoderConfig()).encode(observation)
    assert np.abs(vector).max() <= FEATURE_BOUND and np.isfinite(vector).all()


def test_forecast_gives_robot_frame_future_roots_and_radius() -> None:
    config = EncoderConfig(people=2, frames=2, forecast="constant_velocity", forecast_steps=2, forecast_horizon_s=1.0)
    vector = ObservationEncoder(config).encode(raw_observation())
    forecast = vector[11 + 2 * config.person_size :].reshape(2, config.forecast_size)
    assert forecast[0, 0] == 1.0 and not forecast[1].any()
    steps = forecast[0, 1:].reshape(2, 3) * config.position_scale_m  # (x, y, radius90) at 0.5 s and 1.0 s
    # walking +x at 1 m/s is walking to the robot's right (-y) when it faces +y
    np.testing.assert_allclose(steps[:, :2], [[0.0, -2.5], [0.0, -3.0]], atol=0.05)
    assert (steps[:, 2] > 0).all() and steps[1, 2] >= steps[0, 2]  # a spread that grows with the lead time


def test_oracle_forecasts_need_the_env_info() -> None:
    encoder = ObservationEncoder(EncoderConfig(forecast="oracle"))
    with pytest.raises(UptorSimError, match="info"):
        encoder.encode(raw_observation())


def test_bad_joint_names_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown nav17 joints"):
        EncoderConfig(joints=("pelvis", "tail"))


@pytest.mark.data
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [("uptor_sim/HumanNavFlat-v0", {}), ("uptor_sim/HumanNavForecast-v0", {"predictor": "constant_velocity"})],
)
def test_flat_envs_pass_both_env_checkers_without_warnings(env_id: str, kwargs: dict) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, scenario=CROSSING, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
    observation, _ = env.reset(seed=0)
    assert env.observation_space.contains(observation)
    env.close()

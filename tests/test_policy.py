"""One Policy interface: the sampling controller, straight-to-goal and a loaded learned policy, and planner specs."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from test_wrappers import raw_observation

from uptor_sim.bench.closed_loop import run_episode
from uptor_sim.control.features import FEATURE_BOUND, EncoderConfig, ObservationEncoder
from uptor_sim.control.planner import HumanAwareController, make_forecaster
from uptor_sim.control.policy import (
    Policy,
    StraightToGoal,
    check_planner,
    is_policy_spec,
    load_policy,
    planner_label,
    save_policy,
)
from uptor_sim.errors import CheckpointError, ScenarioError
from uptor_sim.sim.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


class FlatSpaces(gym.Env):
    """Only the spaces of a flat-observation env: enough to build (not train) a model."""

    def __init__(self, size: int) -> None:
        self.observation_space = gym.spaces.Box(-FEATURE_BOUND, FEATURE_BOUND, (size,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)


@pytest.fixture
def saved_policy(tmp_path: Path) -> tuple[Path, EncoderConfig]:
    from stable_baselines3 import PPO

    config = EncoderConfig(people=2, frames=2, forecast="constant_velocity", forecast_steps=2)
    model = PPO("MlpPolicy", FlatSpaces(config.size), n_steps=16, batch_size=16, seed=0, device="cpu")
    path = save_policy(model, tmp_path / "run" / "policy.zip", "ppo", config, {"timesteps": 0})
    return path, config


def test_straight_to_goal_turns_toward_the_goal_and_drives_at_it() -> None:
    policy = StraightToGoal()
    observation = raw_observation()
    observation["goal"] = np.array([3.0, 0.0], np.float32)
    np.testing.assert_allclose(policy.act(observation), [1.0, 0.0])
    observation["goal"] = np.array([1.0, 1.0], np.float32)
    forward, turn = policy.act(observation)
    assert forward == pytest.approx(math.cos(math.pi / 4)) and turn > 0
    observation["goal"] = np.array([-2.0, -0.1], np.float32)
    forward, turn = policy.act(observation)
    assert forward == 0.0 and turn < 0  # behind and a little to the right: turn on the spot, clockwise


def test_a_loaded_policy_acts_on_raw_observations_through_its_encoder(saved_policy) -> None:
    path, config = saved_policy
    policy = load_policy(path)
    assert isinstance(policy, Policy) and policy.encoder.config == config
    observation = raw_observation()
    action = policy.act(observation)
    expected, _ = policy.model.predict(ObservationEncoder(config).encode(observation), deterministic=True)
    np.testing.assert_allclose(action, np.clip(expected, -1, 1), atol=1e-6)
    assert action.shape == (2,) and np.abs(action).max() <= 1.0
    oracle = policy.with_forecaster(make_forecaster("oracle"))
    assert oracle.encoder.forecaster.name == "oracle" and policy.encoder.forecaster.name == "constant_velocity"


def test_every_planner_is_a_policy(saved_policy) -> None:
    scenario = load_scenario(SCENARIOS / "crossing.yaml")
    controller = HumanAwareController.from_scenario(scenario, "constant_velocity")
    for policy in (controller, StraightToGoal(), load_policy(saved_policy[0])):
        assert isinstance(policy, Policy)


def test_planner_specs_name_their_records_and_fail_early() -> None:
    assert planner_label("ppo=runs/a/policy.zip") == "ppo" and planner_label("runs/a/policy.zip") == "a"
    assert planner_label("sampling-no-memory") == "sampling-no-memory"
    assert is_policy_spec("straight") and is_policy_spec("x=p.zip") and not is_policy_spec("sampling")
    check_planner("sampling")
    with pytest.raises(ScenarioError, match="unknown name 'samplin'"):
        check_planner("samplin")
    with pytest.raises(CheckpointError, match="no such policy file"):
        check_planner("ppo=missing/policy.zip")


def test_a_zip_without_planner_metadata_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", "{}")
    with pytest.raises(CheckpointError, match=r"other\.zip: expected a policy zip"):
        load_policy(path)


@pytest.mark.data
def test_episodes_run_with_straight_and_learned_planners(saved_policy) -> None:
    for spec, label in (("straight", "straight"), (f"mine={saved_policy[0]}", "mine")):
        result = run_episode("crossing", "constant_velocity", seed=0, planner=spec, time_limit_s=2.0)
        assert result.planner == label and result.predictor == "constant_velocity"
        assert result.steps == 20 and math.isfinite(result.controller_ms_mean)
        assert math.isnan(result.ade_tr_m)  # no forecast errors: these planners show the benchmark no forecast

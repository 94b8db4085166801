"""HumanNav-v0 refuses actions that are not a finite real (2,) vector, and bad constructor arguments, clearly."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uptor_sim  # noqa: F401  (registers the environment)
from uptor_sim.envs.nav import HumanNavEnv
from uptor_sim.errors import ActionError, ConfigError

EMPTY = {"robot": {"start": {"x": -2.0, "y": 0.0}, "goal": {"x": 2.0, "y": 0.0}}, "time_limit_s": 5.0}


@pytest.fixture
def env() -> HumanNavEnv:
    env = HumanNavEnv(EMPTY)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize(
    ("action", "problem"),
    [
        (np.zeros((2, 1), np.float32), r"expected shape \(2,\).*found shape \(2, 1\)"),
        (np.zeros(3, np.float32), r"found shape \(3,\)"),
        (0.5, r"found shape \(\)"),
        (np.array([True, False]), "expected real numbers, found dtype bool"),
        (np.array([0.5 + 1j, 0.0]), "expected real numbers, found dtype complex128"),
        (np.array(["0.5", "0"]), "expected real numbers, found dtype <U3"),
        (["fast", "left"], "expected real numbers, found dtype <U4"),
        (np.array([np.nan, 0.0], np.float32), r"expected finite values, found \[nan, 0.0\]"),
        (np.array([0.0, np.inf]), "expected finite values"),
    ],
)
def test_bad_actions_raise_action_error(env: HumanNavEnv, action: object, problem: str) -> None:
    with pytest.raises(ActionError, match=problem):
        env.step(action)


def test_good_actions_of_any_real_dtype_step(env: HumanNavEnv) -> None:
    for action in (np.array([0.5, 0.0], np.float32), [1, 0], np.array([0.2, -0.3]), (0.1, 0.1)):
        obs, reward, *_ = env.step(action)
        assert np.isfinite(reward) and np.isfinite(obs["robot"]).all()


@pytest.mark.parametrize(
    ("kwargs", "problem"),
    [
        ({"info_future_s": -1}, r"info_future_s: expected a finite number of seconds >= 0, found -1"),
        ({"info_future_s": float("nan")}, "info_future_s: expected a finite number"),
        ({"info_future_s": "2"}, "info_future_s: expected a finite number"),
        ({"render_width": -5}, "render_width: expected a whole number >= 1, found -5"),
        ({"render_height": 0}, "render_height: expected a whole number >= 1, found 0"),
        ({"render_width": 64.5}, "render_width: expected a whole number >= 1, found 64.5"),
        ({"render_width": 4000}, "at most 1280 x 960 .*, found 4000 x 480"),
        ({"max_people": 0}, "max_people: expected a whole number >= 1"),
        ({"history_len": True}, "history_len: expected a whole number >= 1, found True"),
        ({"people_capacity": 0}, "people_capacity: expected a whole number >= 1"),
        ({"render_mode": "video"}, "render_mode: expected one of"),
        ({"camera": "side"}, "camera: expected one of"),
        ({"split": "val"}, "split: expected one of"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode:UserWarning")
def test_bad_arguments_raise_config_error(kwargs: dict, problem: str) -> None:
    with pytest.raises(ConfigError, match=problem):
        gym.make("uptor_sim/HumanNav-v0", scenario=EMPTY, **kwargs)

"""Flat-observation views of ``HumanNav-v0`` for standard RL libraries (one ``Box`` instead of the ``Dict``).

:class:`EgocentricObservation` encodes the robot state, the goal and the nearest people's robot-frame
keypoints with their masks and ages (:class:`~uptor_sim.control.features.ObservationEncoder`);
:class:`ForecastObservation` adds a predictor's forecast of those people. They wrap a
:class:`~uptor_sim.envs.nav.HumanNavEnv` by holding it (``self.env``) rather than as a ``gym.Wrapper``, so
that each is its own unwrapped env: registered as ``uptor_sim/HumanNavFlat-v0`` and
``uptor_sim/HumanNavForecast-v0``, both pass Gymnasium's and Stable-Baselines3's env checkers without
warnings. The env's ``info`` is handed to the encoder (oracle forecasters read it). A trained policy acts on
the raw observation through the same encoder (:func:`uptor_sim.control.policy.load_policy`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from uptor_sim.control.features import FEATURE_BOUND, EncoderConfig, ObservationEncoder
from uptor_sim.control.planner import Forecaster
from uptor_sim.envs.nav import HumanNavEnv

__all__ = ["EgocentricObservation", "ForecastObservation"]


class EgocentricObservation(gym.Env):
    """``env`` (or a ``HumanNavEnv(**env_kwargs)``) observed as the flat robot-frame vector of ``config``."""

    metadata: ClassVar[dict[str, Any]] = HumanNavEnv.metadata

    def __init__(
        self,
        env: HumanNavEnv | None = None,
        *,
        config: EncoderConfig | None = None,
        forecaster: Forecaster | None = None,
        **env_kwargs: Any,
    ) -> None:
        self.env = env if env is not None else HumanNavEnv(**env_kwargs)
        self.encoder = ObservationEncoder(config or EncoderConfig(), forecaster)
        self.observation_space = spaces.Box(-FEATURE_BOUND, FEATURE_BOUND, (self.encoder.size,), dtype=np.float32)
        self.action_space = self.env.action_space
        self.metadata = self.env.metadata
        self.render_mode = self.env.render_mode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        observation, info = self.env.reset(seed=seed, options=options)
        self.metadata = self.env.metadata
        return self.encoder.encode(observation, info), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return self.encoder.encode(observation, info), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


class ForecastObservation(EgocentricObservation):
    """:class:`EgocentricObservation` plus ``predictor``'s forecast of each person slot (``EncoderConfig.forecast_*``).

    ``predictor`` is any spec of :func:`~uptor_sim.control.planner.make_forecaster`: ``none``,
    ``constant_velocity``, ``uptor``, ``oracle`` or a checkpoint path.
    """

    def __init__(
        self,
        env: HumanNavEnv | None = None,
        *,
        predictor: str | Path = "constant_velocity",
        config: EncoderConfig | None = None,
        forecaster: Forecaster | None = None,
        **env_kwargs: Any,
    ) -> None:
        spec = (config or EncoderConfig()).model_dump()
        config = EncoderConfig.model_validate({**spec, "forecast": str(predictor)})
        super().__init__(env, config=config, forecaster=forecaster, **env_kwargs)

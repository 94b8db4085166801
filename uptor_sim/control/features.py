"""Flat robot-frame encodings of ``HumanNav-v0`` observations, for learned planners.

:class:`ObservationEncoder` turns the env's raw ``Dict`` observation into one float32 vector of a fixed
size, whatever the env's number of person slots and history length (so a policy trained on random
scenarios acts in any benchmark scenario). Everything is in the robot frame (x forward, y left), scaled
by fixed constants and clipped to ``[-FEATURE_BOUND, FEATURE_BOUND]``; missing values are zeros beside
a 0/1 mask, never NaN. The layout (``docs/planners.md`` has the table):

- robot ``[6]``: world x and y over ``position_scale_m``, cos and sin of the yaw, v and omega over
  ``speed_scale`` (the arenas are centred, so the world position says where the walls are);
- goal ``[5]``: its robot-frame x and y and its distance over ``position_scale_m``, cos and sin of its bearing;
- per person slot (the ``people`` nearest tracks, nearest first): present, then for each of the last
  ``frames`` history frames: frame valid, age over ``age_scale_s``, and per joint of ``joints`` its
  robot-frame x, y, z over ``position_scale_m`` and its 0/1 validity;
- with a ``forecast`` predictor, per person slot: forecast present, then for each of ``forecast_steps``
  times up to ``forecast_horizon_s``: the root's robot-frame x and y, optionally its ``radius90``
  (``forecast_radius``), optionally every joint's x, y, z (``forecast_joints``, with their radii too).

The forecast comes from the controller's forecaster machinery (:func:`~uptor_sim.control.planner.make_forecaster`,
which reads the observation through :func:`~uptor_sim.control.planner.observation_history`), so any
predictor the closed loop takes (a name, a checkpoint path, the oracles with the env's ``info``) can feed
a learned planner. A forecaster that gives no ``radius90`` leaves that feature 0 (documented, not hidden:
the baselines and UPTor all give one).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from uptor_sim.control.planner import Forecaster, make_forecaster
from uptor_sim.errors import ScenarioError
from uptor_sim.skeletons import get_skeleton

__all__ = ["FEATURE_BOUND", "EncoderConfig", "ObservationEncoder"]

NAV17 = get_skeleton("nav17")
FEATURE_BOUND = 10.0  # every feature is clipped to +-this (scaled units), the bounds of the observation Box
_ROBOT_SIZE, _GOAL_SIZE = 6, 5


class EncoderConfig(BaseModel):
    """What the flat observation holds; stored with a trained policy so that it is encoded the same way."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    people: int = Field(4, ge=1, description="person slots: the nearest tracks, nearest first")
    frames: int = Field(3, ge=1, description="latest history frames per person")
    joints: tuple[str, ...] | None = Field(None, description="nav17 joint names per frame; None for all 17")
    position_scale_m: float = Field(5.0, gt=0, description="positions and distances are divided by this")
    speed_scale: float = Field(1.0, gt=0, description="v (m/s) and omega (rad/s) are divided by this")
    age_scale_s: float = Field(1.0, gt=0, description="frame ages are divided by this")
    forecast: str | None = Field(None, description="predictor spec of make_forecaster; None for no forecast")
    forecast_horizon_s: float = Field(2.0, gt=0, description="how far ahead the last forecast step lies")
    forecast_steps: int = Field(4, ge=1, description="forecast times, evenly spaced up to the horizon")
    forecast_radius: bool = Field(True, description="add the forecast's radius90 at each step")
    forecast_joints: bool = Field(False, description="add every joint's forecast, not only the root's")

    @field_validator("joints")
    @classmethod
    def _known_joints(cls, value: tuple[str, ...] | None) -> tuple[str, ...] | None:
        unknown = [name for name in value or () if name not in NAV17.names]
        if unknown:
            raise ValueError(f"unknown nav17 joints {unknown}; expected names from {list(NAV17.names)}")
        return value

    @property
    def joint_index(self) -> np.ndarray:
        """Indices of the encoded joints in nav17."""
        names = self.joints if self.joints is not None else NAV17.names
        return np.array([NAV17.names.index(name) for name in names], dtype=np.int64)

    @property
    def person_size(self) -> int:
        return 1 + self.frames * (2 + 4 * len(self.joint_index))

    @property
    def forecast_size(self) -> int:
        """Features per person slot of the forecast (0 without one)."""
        if self.forecast is None:
            return 0
        joints = NAV17.num_joints if self.forecast_joints else 1
        return 1 + self.forecast_steps * joints * (2 + int(self.forecast_joints) + int(self.forecast_radius))

    @property
    def size(self) -> int:
        """Length of the encoded vector."""
        return _ROBOT_SIZE + _GOAL_SIZE + self.people * (self.person_size + self.forecast_size)

    @property
    def forecast_times_s(self) -> np.ndarray:
        """``[S]`` forecast times after now."""
        return self.forecast_horizon_s * np.arange(1, self.forecast_steps + 1) / self.forecast_steps


def _to_robot_frame(xy: np.ndarray, robot: np.ndarray) -> np.ndarray:
    """World-frame ``xy [..., 2]`` in the frame of ``robot = (x, y, cos yaw, sin yaw, ...)``."""
    dx, dy = xy[..., 0] - robot[0], xy[..., 1] - robot[1]
    c, s = robot[2], robot[3]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


class ObservationEncoder:
    """Encodes raw observations as :class:`EncoderConfig` says; ``forecaster`` overrides the config's predictor."""

    def __init__(self, config: EncoderConfig, forecaster: Forecaster | None = None) -> None:
        self.config = config
        if forecaster is None and config.forecast is not None:
            forecaster = make_forecaster(config.forecast)
        if forecaster is not None and config.forecast is None:
            raise ScenarioError("encoder: a forecaster was given but the encoder config has no forecast features")
        self.forecaster = forecaster

    @property
    def size(self) -> int:
        return self.config.size

    def encode(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any] | None = None) -> np.ndarray:
        """The flat float32 vector of one raw observation (``info`` is read only by oracle forecasters)."""
        cfg = self.config
        robot = np.asarray(observation["robot"], dtype=np.float64)
        slots = np.flatnonzero(np.asarray(observation["track_ids"]) >= 0)[: cfg.people]
        parts = [self._robot(robot), self._goal(np.asarray(observation["goal"], dtype=np.float64))]
        parts.append(self._people(observation, robot, slots))
        if self.forecaster is not None:
            parts.append(self._forecast(observation, info, robot, slots))
        vector = np.concatenate([p.ravel() for p in parts])
        return np.clip(vector, -FEATURE_BOUND, FEATURE_BOUND).astype(np.float32)

    def _robot(self, robot: np.ndarray) -> np.ndarray:
        scale = np.array([self.config.position_scale_m] * 2 + [1.0, 1.0] + [self.config.speed_scale] * 2)
        return robot / scale

    def _goal(self, goal: np.ndarray) -> np.ndarray:
        distance = float(np.hypot(*goal))
        bearing = np.arctan2(goal[1], goal[0])
        scale = self.config.position_scale_m
        return np.array([goal[0] / scale, goal[1] / scale, distance / scale, np.cos(bearing), np.sin(bearing)])

    def _people(self, observation: Mapping[str, np.ndarray], robot: np.ndarray, slots: np.ndarray) -> np.ndarray:
        """``[people, person_size]``: each slot's latest frames, joints in the robot frame, with masks and ages."""
        cfg = self.config
        joints = cfg.joint_index
        keypoints = np.asarray(observation["keypoints"], dtype=np.float64)[slots][:, -cfg.frames :][:, :, joints]
        frame_valid = np.asarray(observation["frame_valid"], dtype=bool)[slots][:, -cfg.frames :]
        joint_valid = np.asarray(observation["joint_valid"], dtype=bool)[slots][:, -cfg.frames :][:, :, joints]
        joint_valid &= frame_valid[..., None]
        ages = np.asarray(observation["ages_s"], dtype=np.float64)[slots][:, -cfg.frames :]
        xyz = np.concatenate([_to_robot_frame(keypoints[..., :2], robot), keypoints[..., 2:]], axis=-1)
        xyz = np.where(joint_valid[..., None], xyz / cfg.position_scale_m, 0.0)
        per_joint = np.concatenate([xyz, joint_valid[..., None]], axis=-1).reshape(*frame_valid.shape, 4 * len(joints))
        per_frame = np.concatenate([frame_valid[..., None], (ages / cfg.age_scale_s)[..., None], per_joint], axis=-1)
        frames = np.zeros((len(slots), cfg.frames, per_frame.shape[-1]))
        frames[:, cfg.frames - per_frame.shape[1] :] = per_frame  # a history shorter than `frames` pads the oldest
        out = np.zeros((cfg.people, cfg.person_size))
        out[: len(slots), 0] = 1.0
        out[: len(slots), 1:] = frames.reshape(len(slots), cfg.person_size - 1)
        return out

    def _forecast(
        self,
        observation: Mapping[str, np.ndarray],
        info: Mapping[str, Any] | None,
        robot: np.ndarray,
        slots: np.ndarray,
    ) -> np.ndarray:
        """``[people, forecast_size]``: each slot's forecast root (or joints) at the forecast times, with radius90."""
        cfg = self.config
        out = np.zeros((cfg.people, cfg.forecast_size))
        if slots.size == 0:
            return out
        forecast = self.forecaster.forecast(observation, info, 0.0, cfg.forecast_times_s)
        slot_ids = np.asarray(observation["track_ids"])[slots]
        match = forecast.track_ids[:, None] == slot_ids[None, :]
        rows, slot_of = np.nonzero(match)
        if rows.size == 0:
            return out
        joints = slice(None) if cfg.forecast_joints else slice(NAV17.root, NAV17.root + 1)
        bodies = np.asarray(forecast.keypoints, dtype=np.float64)[rows][:, :, joints]  # [N, S, J', 3]
        features = [_to_robot_frame(bodies[..., :2], robot) / cfg.position_scale_m]
        if cfg.forecast_joints:
            features.append(bodies[..., 2:] / cfg.position_scale_m)
        if cfg.forecast_radius:
            radius = np.zeros(bodies.shape[:3]) if forecast.radius_m is None else forecast.radius_m[rows][:, :, joints]
            features.append(np.asarray(radius, dtype=np.float64)[..., None] / cfg.position_scale_m)
        out[slot_of, 0] = 1.0
        out[slot_of, 1:] = np.concatenate(features, axis=-1).reshape(len(rows), cfg.forecast_size - 1)
        return out

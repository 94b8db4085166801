"""The differential-drive robot: its MJCF, a (v, omega) command limiter, and a helper that reads and drives it.

The base (``assets/robots/diffdrive.xml``) moves in the plane on joints ``x``, ``y`` and ``yaw`` and is
pushed by three velocity actuators acting in its own frame through the ``base`` site: ``forward``
(along the heading), ``lateral`` (held at zero: the wheels do not slip sideways) and ``turn``. A
command therefore stays a body-frame command for the whole control step while MuJoCo integrates the
arc and resolves contacts, and no Python runs per physics step. Actuator forces are limited, so the
robot stops against walls and people instead of passing through them.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uptor_sim.errors import UptorSimError
from uptor_sim.resources import asset_path

if TYPE_CHECKING:
    from uptor_sim.sim.scenario import Pose2D, RobotConfig
    from uptor_sim.sim.scene import Scene

__all__ = ["FOOTPRINT_RADIUS_M", "ROBOT_HEIGHT_M", "ROBOT_MJCF", "DiffDriveController", "Robot"]

ROBOT_MJCF = asset_path("robots/diffdrive.xml")


def _chassis_size_m(mjcf: Path) -> tuple[float, float]:
    """Radius and top height of the robot MJCF's ``chassis`` cylinder: the body clearances are measured to."""
    chassis = ET.parse(mjcf).getroot().find(".//geom[@name='chassis']")
    if chassis is None or chassis.get("type") != "cylinder":
        raise UptorSimError(f"{mjcf}: expected a cylinder geom named 'chassis'")
    radius_m, half_height_m = (float(v) for v in chassis.get("size", "").split())
    return radius_m, float(chassis.get("pos", "0 0 0").split()[2]) + half_height_m


FOOTPRINT_RADIUS_M, ROBOT_HEIGHT_M = _chassis_size_m(ROBOT_MJCF)  # 0.35 m radius, 0.35 m top for diffdrive.xml
JOINTS = ("x", "y", "yaw")
ACTUATORS = ("forward", "lateral", "turn")


@dataclass
class DiffDriveController:
    """Limits (v, omega) commands to the robot's speed range and, per control step, to its acceleration limits."""

    max_speed_mps: float
    max_reverse_speed_mps: float
    max_angular_speed_radps: float
    max_linear_accel_mps2: float
    max_angular_accel_radps2: float
    v_mps: float = 0.0
    omega_radps: float = 0.0

    @classmethod
    def from_config(cls, config: RobotConfig) -> DiffDriveController:
        return cls(
            config.max_speed_mps,
            config.max_reverse_speed_mps,
            config.max_angular_speed_radps,
            config.max_linear_accel_mps2,
            config.max_angular_accel_radps2,
        )

    def reset(self) -> None:
        self.v_mps, self.omega_radps = 0.0, 0.0

    def limit(self, v_mps: float, omega_radps: float, dt_s: float) -> tuple[float, float]:
        """The command to apply for the next ``dt_s``, which becomes the current command.

        The request is clipped to the speed range, then moved from the current command by at most
        ``accel * dt_s``.
        """
        if not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
            raise UptorSimError(f"robot command must be finite, found v={v_mps}, omega={omega_radps}")
        v = min(max(float(v_mps), -self.max_reverse_speed_mps), self.max_speed_mps)
        omega = min(max(float(omega_radps), -self.max_angular_speed_radps), self.max_angular_speed_radps)
        dv, dw = self.max_linear_accel_mps2 * dt_s, self.max_angular_accel_radps2 * dt_s
        self.v_mps = min(max(v, self.v_mps - dv), self.v_mps + dv)
        self.omega_radps = min(max(omega, self.omega_radps - dw), self.omega_radps + dw)
        return self.v_mps, self.omega_radps


class Robot:
    """Reads the robot's pose and velocity from a :class:`~uptor_sim.sim.scene.Scene` and drives it by (v, omega)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.config = scene.scenario.robot
        self.controller = DiffDriveController.from_config(self.config)
        self._qpos = _as_slice(scene.robot_qpos_adr)
        self._qvel = _as_slice(scene.robot_qvel_adr)
        self._ctrl = scene.robot_actuator_ids

    def reset(self, pose: Pose2D | None = None) -> None:
        """Put the robot at ``pose`` (default: the scenario's start), at rest, with a zero command."""
        start = self.config.start if pose is None else pose
        data = self.scene.data
        data.qpos[self._qpos] = (start.x, start.y, start.yaw_rad)
        data.qvel[self._qvel] = 0.0
        data.ctrl[self._ctrl] = 0.0
        self.controller.reset()

    @property
    def pose(self) -> np.ndarray:
        """``[3]`` (x m, y m, yaw rad in [-pi, pi)) in the world frame."""
        pose = self.scene.data.qpos[self._qpos].copy()
        pose[2] = (pose[2] + math.pi) % math.tau - math.pi
        return pose

    @property
    def velocity(self) -> np.ndarray:
        """``[2]`` (v m/s along the heading, omega rad/s) measured from the joint velocities."""
        vx, vy, omega = self.scene.data.qvel[self._qvel].tolist()
        yaw = float(self.scene.data.qpos[self._qpos][2])
        return np.array([math.cos(yaw) * vx + math.sin(yaw) * vy, omega])

    def apply_command(self, v_mps: float, omega_radps: float, dt_s: float) -> tuple[float, float]:
        """Limit the command (see :class:`DiffDriveController`) and set the actuators; returns what was applied."""
        v, omega = self.controller.limit(v_mps, omega_radps, dt_s)
        self.scene.data.ctrl[self._ctrl] = (v, 0.0, omega)
        return v, omega


def _as_slice(addresses: np.ndarray) -> slice | np.ndarray:
    """Consecutive addresses (the robot's x, y, yaw joints) as a slice, which reads without a gather."""
    first = int(addresses[0])
    consecutive = np.array_equal(addresses, np.arange(first, first + len(addresses)))
    return slice(first, first + len(addresses)) if consecutive else addresses

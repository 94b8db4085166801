"""The differential-drive robot: command limits, driving, turning, and collisions with people and walls."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from uptor_sim.errors import UptorSimError
from uptor_sim.sim.humans import People
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M, ROBOT_MJCF, DiffDriveController, Robot
from uptor_sim.sim.scenario import load_scenario
from uptor_sim.sim.scene import Scene, build_scene

DT_S = 0.1


def scene_with(people: list[dict] | None = None, **robot: float) -> Scene:
    scenario = load_scenario({
        "name": "robot-test",
        "arena": {"size_m": [12.0, 8.0]},
        "robot": {"start": {"x": -4.0, "y": 0.0, "yaw_rad": 0.0}, "goal": {"x": 4.0, "y": 0.0}, **robot},
        "people": people or [],
    })  # fmt: skip
    return build_scene(scenario, People.from_scenario(scenario))


def drive(scene: Scene, robot: Robot, v_mps: float, omega_radps: float, seconds: float) -> list[tuple[float, float]]:
    """Command (v, omega) every control step for ``seconds``; returns the applied commands."""
    applied = []
    for step in range(round(seconds / DT_S)):
        scene.set_people(step * DT_S)
        applied.append(robot.apply_command(v_mps, omega_radps, DT_S))
        mujoco.mj_step(scene.model, scene.data, nstep=scene.scenario.physics_steps_per_control)
    return applied


def test_mjcf_footprint_matches_the_constant() -> None:
    chassis = ET.parse(ROBOT_MJCF).getroot().find(".//geom[@name='chassis']")
    assert chassis is not None
    radius, half_height = (float(v) for v in chassis.get("size", "").split())
    top_m = float(chassis.get("pos", "").split()[2]) + half_height
    assert radius == FOOTPRINT_RADIUS_M
    assert 0.3 <= top_m <= 0.4


def test_controller_limits_speed_and_acceleration() -> None:
    controller = DiffDriveController(1.0, 0.3, 1.5, max_linear_accel_mps2=2.0, max_angular_accel_radps2=4.0)
    commands = [controller.limit(5.0, -9.0, DT_S) for _ in range(12)]
    v, omega = np.asarray(commands).T
    np.testing.assert_allclose(np.diff(np.concatenate([[0.0], v])).max(), 0.2)
    np.testing.assert_allclose(np.diff(np.concatenate([[0.0], omega])).min(), -0.4)
    assert v[-1] == 1.0 and omega[-1] == -1.5
    assert controller.limit(-5.0, 0.0, 10.0) == (-0.3, 0.0)
    with pytest.raises(UptorSimError, match="finite"):
        controller.limit(math.nan, 0.0, DT_S)


def test_driving_forward_for_one_second_moves_about_v() -> None:
    scene = scene_with()
    robot = Robot(scene)
    robot.reset()
    drive(scene, robot, 0.8, 0.0, 1.0)  # ramp up at the acceleration limit
    before = robot.pose
    drive(scene, robot, 0.8, 0.0, 1.0)
    x, y, yaw = robot.pose
    assert x - before[0] == pytest.approx(0.8, abs=0.01)
    assert abs(y) < 1e-6 and abs(yaw) < 1e-6
    np.testing.assert_allclose(robot.velocity, [0.8, 0.0], atol=1e-3)


def test_turning_in_place_and_on_an_arc_has_no_lateral_slip() -> None:
    scene = scene_with(max_angular_accel_radps2=100.0, max_linear_accel_mps2=100.0)
    robot = Robot(scene)
    robot.reset()
    drive(scene, robot, 0.0, 1.0, 1.0)
    assert robot.pose[2] == pytest.approx(1.0, abs=0.03)
    np.testing.assert_allclose(robot.pose[:2], [-4.0, 0.0], atol=1e-3)
    start = robot.pose
    drive(scene, robot, 0.5, 0.5, 2.0)
    data = scene.data
    vx, vy, _ = data.qvel[scene.robot_qvel_adr]
    yaw = data.qpos[scene.robot_qpos_adr[2]]
    lateral = -math.sin(yaw) * vx + math.cos(yaw) * vy
    assert abs(lateral) < 0.01
    # an arc of radius v / omega = 1 m about the centre to the left of the pose where it began
    centre = start[:2] + np.asarray([-math.sin(start[2]), math.cos(start[2])])
    assert np.linalg.norm(robot.pose[:2] - centre) == pytest.approx(1.0, abs=0.02)
    assert robot.pose[2] == pytest.approx(2.0, abs=0.05)


def test_accelerating_respects_the_limit() -> None:
    scene = scene_with(max_linear_accel_mps2=0.5)
    robot = Robot(scene)
    robot.reset()
    applied = drive(scene, robot, 1.0, 0.0, 1.0)
    np.testing.assert_allclose([v for v, _ in applied], 0.05 * np.arange(1, 11))
    assert robot.velocity[0] == pytest.approx(0.5, abs=0.02)


def test_a_wall_stops_the_robot() -> None:
    scene = scene_with()
    robot = Robot(scene)
    robot.reset()
    drive(scene, robot, -0.3, 0.0, 6.0)  # reverse into the wall at x = -6
    assert robot.pose[0] > -6.0 + FOOTPRINT_RADIUS_M - 0.02
    assert scene.robot_contacts().static


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_driving_into_a_standing_person_collides_and_cannot_pass() -> None:
    standing = {"clip": "cmu:02_10", "placement": {"x": 0.0, "y": 0.0, "heading_rad": math.pi}}
    scene = scene_with([standing], max_linear_accel_mps2=5.0)
    robot = Robot(scene)
    robot.reset()
    touched = []
    for step in range(60):
        scene.set_people(step * DT_S)
        robot.apply_command(1.0, 0.0, DT_S)
        mujoco.mj_step(scene.model, scene.data, nstep=scene.scenario.physics_steps_per_control)
        touched.append(scene.robot_contacts().people[0])
    assert any(touched)
    pairs = scene.data.contact.geom[: scene.data.ncon]
    human = set(scene.person_geom_ids.ravel())
    robot_geoms = set(scene.robot_geom_ids)
    assert any(({a, b} & human) and ({a, b} & robot_geoms) for a, b in pairs)
    names = {scene.model.geom(g).name for pair in pairs for g in pair}
    assert any(re.match(r"person0/", n) for n in names)
    joints = scene.people.joints_at(6.0)
    front_m = robot.pose[0] + FOOTPRINT_RADIUS_M
    assert front_m < joints[0, :, 0].max()  # the robot's front never passed the person's far side
    assert robot.velocity[0] < 0.1  # stopped, although it is still commanded forward

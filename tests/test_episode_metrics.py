"""Social-navigation metrics of an episode on hand-made states whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uptor_sim.bench.metrics import EpisodeStates, social_metrics

DT_S = 0.1
GOAL = np.array([10.0, 0.0])
CONTACT_M = 0.5  # centre distance at which these round bodies touch


def _states(robot_xy: np.ndarray, person_xy: np.ndarray, yaw_rad: np.ndarray | None = None) -> EpisodeStates:
    """One person; clearance is the centre distance less ``CONTACT_M``, contact where it is not positive."""
    gap = np.hypot(*(person_xy - robot_xy).T) - CONTACT_M
    return EpisodeStates(
        dt_s=DT_S,
        robot_xy=robot_xy,
        robot_yaw_rad=np.zeros(len(robot_xy)) if yaw_rad is None else yaw_rad,
        people_xy=person_xy[:, None],
        active=np.ones((len(robot_xy), 1), bool),
        clearance_m=gap[:, None],
        contact=(gap <= 0.0)[:, None],
    )


def _line(start: float, speed_mps: float, steps: int) -> np.ndarray:
    return np.stack([start + speed_mps * DT_S * np.arange(steps), np.zeros(steps)], axis=1)


def test_robot_driving_into_a_standing_person_is_the_robots_fault() -> None:
    robot = _line(0.0, 1.0, 40)
    person = np.tile([3.0, 0.0], (40, 1))
    metrics = social_metrics(_states(robot, person), success=False, shortest_path_m=9.7, goal_xy=GOAL)
    assert metrics.collision_fault == "robot"
    assert metrics.contact_speed_mps == pytest.approx(1.0)
    assert metrics.min_ttc_s == 0.0  # in contact
    assert metrics.spl == 0.0
    # within 1.2 m of clearance from 1.3 m of travel on, all of it closed by the robot
    assert metrics.time_within_1_2m_person_s == 0.0
    assert metrics.time_within_1_2m_robot_s > 0.0 and metrics.time_within_0_5m_robot_s > 0.0


def test_person_walking_into_a_stopped_robot_is_the_persons_fault() -> None:
    robot = np.zeros((40, 2))
    person = _line(4.0, -1.0, 40)
    metrics = social_metrics(_states(robot, person), success=False, shortest_path_m=9.7, goal_xy=GOAL)
    assert metrics.collision_fault == "person"
    assert metrics.contact_speed_mps == pytest.approx(0.0)
    assert metrics.time_within_1_2m_robot_s == 0.0 and metrics.time_within_1_2m_person_s > 0.0
    assert metrics.time_not_moving_s == pytest.approx(39 * DT_S)


def test_time_to_collision_is_the_straight_line_one() -> None:
    robot = np.zeros((3, 2))
    person = np.array([[5.2, 0.0], [5.1, 0.0], [5.0, 0.0]])  # 1 m/s towards the robot, 4.5 m of clearance left
    metrics = social_metrics(_states(robot, person), success=False, shortest_path_m=9.7, goal_xy=GOAL)
    assert metrics.min_ttc_s == pytest.approx(4.5)
    assert metrics.collision_fault == "none" and math.isnan(metrics.contact_speed_mps)
    passing = np.array([[5.2, 1.0], [5.1, 1.0], [5.0, 1.0]])  # passes 1 m to the side: never on a collision course
    assert social_metrics(_states(robot, passing), False, 9.7, GOAL).min_ttc_s == math.inf


def test_spl_and_path_irregularity() -> None:
    robot = _line(0.0, 1.0, 98)  # 9.7 m straight at the goal
    person = np.tile([5.0, 20.0], (98, 1))
    straight = social_metrics(_states(robot, person), success=True, shortest_path_m=9.7, goal_xy=GOAL)
    assert straight.spl == pytest.approx(1.0)
    assert straight.path_irregularity_rad_per_m == pytest.approx(0.0)
    assert social_metrics(_states(robot, person), True, 4.85, GOAL).spl == pytest.approx(0.5)
    weaving = np.sin(np.arange(98) * 0.5) * 0.3  # the heading swings +-0.3 rad about the goal direction
    wavy = social_metrics(_states(robot, person, weaving), success=True, shortest_path_m=9.7, goal_xy=GOAL)
    expected = np.abs(np.diff(weaving)).sum() / 9.7
    assert wavy.path_irregularity_rad_per_m == pytest.approx(expected)
    turned = np.full(98, -0.5)  # starts 0.5 rad off the goal direction and turns 0.5 rad back at once: needed
    turned[1:] = 0.0
    assert social_metrics(_states(robot, person, turned), True, 9.7, GOAL).path_irregularity_rad_per_m == 0.0

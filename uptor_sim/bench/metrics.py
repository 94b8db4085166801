"""Social-navigation metrics of one episode, vectorised over its per-step arrays (``docs/control.md``).

The metrics follow the ones social-navigation studies report (Francis et al. 2023, "Principles and
guidelines for evaluating social robot navigation algorithms"; SEAN 2.0): who was at fault in a
collision and how fast the robot was, the least straight-line time to collision, success weighted by
path length against the static shortest path, path irregularity, time spent standing still, and time
near people split by who closed the distance. Everything is computed from the states of the episode
(robot poses, people's roots, exact clearances, contacts) at its control steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "FAULT_SPEED_MPS",
    "NEAR_DISTANCES_M",
    "STILL_SPEED_MPS",
    "EpisodeStates",
    "SocialMetrics",
    "social_metrics",
]

FAULT_SPEED_MPS = 0.1  # the robot is at fault when it closes on the person faster than this at first contact
STILL_SPEED_MPS = 0.05  # the robot is not moving below this speed
NEAR_DISTANCES_M = (0.5, 1.2)  # clearances whose time is split by who closes the distance (intimate, personal)
MIN_PATH_M = 0.1  # shorter paths have no defined irregularity


@dataclass(frozen=True)
class EpisodeStates:
    """An episode's states at its ``T`` control steps (the reset state included), all in the world frame."""

    dt_s: float
    robot_xy: np.ndarray  # [T, 2] m
    robot_yaw_rad: np.ndarray  # [T]
    people_xy: np.ndarray  # [T, P, 2] m, each person's root
    active: np.ndarray  # [T, P] bool: the person is in the scene
    clearance_m: np.ndarray  # [T, P] exact surface distance robot-body, inf where absent
    contact: np.ndarray  # [T, P] bool: contact during the step that ended at this state


@dataclass(frozen=True)
class SocialMetrics:
    """The per-episode social-navigation metrics (NaN where undefined, inf where never reached)."""

    collision_fault: str  # robot, person or none
    contact_speed_mps: float
    min_ttc_s: float
    spl: float
    shortest_path_m: float
    path_irregularity_rad_per_m: float
    time_not_moving_s: float
    time_within_0_5m_robot_s: float
    time_within_0_5m_person_s: float
    time_within_1_2m_robot_s: float
    time_within_1_2m_person_s: float


def _backward_velocity(xy: np.ndarray, dt_s: float, valid: np.ndarray | None = None) -> np.ndarray:
    """``[T, ..., 2]`` velocity over the step into each state (zero at the first, and where ``valid`` breaks)."""
    velocity = np.zeros_like(xy, dtype=np.float64)
    velocity[1:] = np.diff(xy, axis=0) / dt_s
    if valid is not None:
        both = np.zeros(valid.shape, dtype=bool)
        both[1:] = valid[1:] & valid[:-1]
        velocity = np.where(both[..., None], velocity, 0.0)
    return velocity


def _time_to_collision(offset: np.ndarray, relative_velocity: np.ndarray, clearance: np.ndarray) -> np.ndarray:
    """``[...]`` straight-line time until the clearance reaches zero if both kept their velocities.

    The robot-to-person centre ``offset`` moves with ``relative_velocity`` (person minus robot); contact is
    at the centre distance ``|offset| - clearance`` (the clearance of the current bodies): the smaller root
    of ``|offset + w t| = R``, 0 in contact, inf when they are not closing in.
    """
    distance = np.hypot(offset[..., 0], offset[..., 1])
    radius = np.maximum(distance - clearance, 0.0)
    a = np.einsum("...k,...k->...", relative_velocity, relative_velocity)
    b = 2.0 * np.einsum("...k,...k->...", offset, relative_velocity)
    c = distance**2 - radius**2
    disc = b**2 - 4.0 * a * c
    closing = (a > 1e-12) & (b < 0.0) & (disc >= 0.0)
    root = (-b - np.sqrt(np.where(closing, disc, 0.0))) / np.where(closing, 2.0 * a, 1.0)
    ttc = np.where(closing, np.maximum(root, 0.0), np.inf)
    return np.where(clearance <= 0.0, 0.0, ttc)


def _closed_by_robot(near: np.ndarray, robot_closes: np.ndarray) -> np.ndarray:
    """``[T]`` the steps of each stay ``near`` a person (a run of True) that the robot brought about: it was
    closing in faster than the person at the step the stay began."""
    entries = near & ~np.concatenate([[False], near[:-1]])
    stay = np.cumsum(entries) - 1  # index of the stay each step belongs to
    return near & robot_closes[entries][np.maximum(stay, 0)] if entries.any() else near


def social_metrics(states: EpisodeStates, success: bool, shortest_path_m: float, goal_xy: np.ndarray) -> SocialMetrics:
    """The social-navigation metrics of an episode; ``shortest_path_m`` is the static shortest way to the goal
    region (the cost-to-go field at the start less the goal tolerance)."""
    dt = states.dt_s
    active = np.asarray(states.active, dtype=bool)
    clearance = np.where(active, states.clearance_m, np.inf)
    robot_v = _backward_velocity(states.robot_xy, dt)  # [T, 2]
    people_v = _backward_velocity(states.people_xy, dt, active)  # [T, P, 2]
    offset = states.people_xy - states.robot_xy[:, None]  # [T, P, 2] robot -> person
    direction = offset / np.maximum(np.hypot(offset[..., 0], offset[..., 1]), 1e-9)[..., None]
    robot_closing = np.einsum("tk,tpk->tp", robot_v, direction)  # robot's speed towards each person
    person_closing = -np.einsum("tpk,tpk->tp", people_v, direction)  # each person's speed towards the robot

    contact = np.asarray(states.contact, dtype=bool) & active
    hit_steps = np.flatnonzero(contact.any(axis=1))
    if hit_steps.size:
        step = int(hit_steps[0])
        person = int(np.argmin(np.where(contact[step], clearance[step], np.inf)))
        before = max(step - 1, 0)  # the approach: the step into contact is already pushed apart by it
        fault = "robot" if robot_closing[before, person] > FAULT_SPEED_MPS else "person"
        contact_speed = float(np.hypot(*robot_v[before]))
    else:
        fault, contact_speed = "none", math.nan

    ttc = _time_to_collision(offset, people_v - robot_v[:, None], clearance)
    ttc = np.where(active, ttc, np.inf)

    steps = np.diff(states.robot_xy, axis=0)
    path_m = float(np.hypot(steps[:, 0], steps[:, 1]).sum())
    if not success:
        spl = 0.0
    elif shortest_path_m <= 0.0:  # started inside the goal region
        spl = 1.0
    else:
        spl = shortest_path_m / max(path_m, shortest_path_m)

    turning = np.abs(np.diff(np.unwrap(states.robot_yaw_rad))).sum()
    to_goal = np.asarray(goal_xy, dtype=np.float64) - states.robot_xy[0]
    needed = abs(math.remainder(math.atan2(to_goal[1], to_goal[0]) - float(states.robot_yaw_rad[0]), math.tau))
    irregularity = max(float(turning) - needed, 0.0) / path_m if path_m >= MIN_PATH_M else math.nan

    still = np.hypot(robot_v[1:, 0], robot_v[1:, 1]) < STILL_SPEED_MPS
    nearest = np.argmin(clearance, axis=1)[:, None]
    nearest_gap = np.take_along_axis(clearance, nearest, axis=1)[1:, 0]
    robot_closes = (
        np.take_along_axis(robot_closing, nearest, axis=1)[1:, 0]
        >= np.take_along_axis(person_closing, nearest, axis=1)[1:, 0]
    )
    robot_near = {d: _closed_by_robot(nearest_gap < d, robot_closes) for d in NEAR_DISTANCES_M}
    near = {d: nearest_gap < d for d in NEAR_DISTANCES_M}
    return SocialMetrics(
        collision_fault=fault,
        contact_speed_mps=contact_speed,
        min_ttc_s=float(ttc.min(initial=np.inf)),
        spl=float(spl),
        shortest_path_m=float(shortest_path_m),
        path_irregularity_rad_per_m=irregularity,
        time_not_moving_s=float(still.sum() * dt),
        time_within_0_5m_robot_s=float(robot_near[0.5].sum() * dt),
        time_within_0_5m_person_s=float((near[0.5] & ~robot_near[0.5]).sum() * dt),
        time_within_1_2m_robot_s=float(robot_near[1.2].sum() * dt),
        time_within_1_2m_person_s=float((near[1.2] & ~robot_near[1.2]).sum() * dt),
    )

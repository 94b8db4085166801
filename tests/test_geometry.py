"""Capsule and cylinder distances against brute-force point sampling."""

from __future__ import annotations

import numpy as np
import pytest

from uptor_sim.geometry import (
    Capsules,
    body_capsules,
    clearance,
    cylinder_segment_distance,
    disk_box_distance,
    disk_circle_distance,
    disk_interior_distance,
    person_clearance,
    point_cylinder_distance,
    point_segment_distance,
    segment_segment_distance,
    surface_distance,
    vertical_segment_distance,
)

HEIGHT = (0.0, 0.35)
SAMPLES = np.linspace(0.0, 1.0, 1201)


def _random_segments(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """Random segment pairs, with points, coincident and parallel cases mixed in."""
    p0, p1, q0, q1 = (rng.normal(size=(n, 3)) for _ in range(4))
    p1[:10] = p0[:10]  # p a point
    q1[10:20] = q0[10:20]  # q a point
    p1[20:25], q1[20:25] = p0[20:25], q0[20:25]  # both points
    q1[25:40] = q0[25:40] + (p1[25:40] - p0[25:40]) * rng.uniform(-2, 2, (15, 1))  # parallel
    q0[40:45], q1[40:45] = p0[40:45] + 0.2 * (p1[40:45] - p0[40:45]), p1[40:45]  # overlapping, collinear
    return p0, p1, q0, q1


def _points_on(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, None] + SAMPLES[None, :, None] * (b - a)[:, None]


def test_segment_segment_distance_matches_sampling() -> None:
    rng = np.random.default_rng(0)
    p0, p1, q0, q1 = _random_segments(rng, 200)
    exact = segment_segment_distance(p0, p1, q0, q1)
    coarse = SAMPLES[::6]
    p = p0[:, None] + coarse[None, :, None] * (p1 - p0)[:, None]
    q = q0[:, None] + coarse[None, :, None] * (q1 - q0)[:, None]
    sampled = np.linalg.norm(p[:, :, None] - q[:, None, :], axis=-1).min(axis=(1, 2))
    # the exact distance is a lower bound of every sample and within the sampling step of the best one
    assert np.all(exact <= sampled + 1e-12)
    step = np.linalg.norm(p1 - p0, axis=1) + np.linalg.norm(q1 - q0, axis=1)
    assert np.all(sampled - exact <= step * (coarse[1] - coarse[0]))
    assert np.allclose(exact[40:45], 0.0, atol=1e-9)


def test_segment_distance_is_symmetric_and_broadcasts() -> None:
    rng = np.random.default_rng(1)
    p0, p1, q0, q1 = _random_segments(rng, 100)
    assert np.allclose(segment_segment_distance(p0, p1, q0, q1), segment_segment_distance(q0, q1, p0, p1))
    grid = segment_segment_distance(p0[:, None], p1[:, None], q0[None], q1[None])
    assert grid.shape == (100, 100)
    assert np.allclose(np.diagonal(grid), segment_segment_distance(p0, p1, q0, q1))


def test_point_segment_distance_matches_sampling() -> None:
    rng = np.random.default_rng(2)
    x, a, b = (rng.normal(size=(100, 3)) for _ in range(3))
    b[:5] = a[:5]
    sampled = np.linalg.norm(_points_on(a, b) - x[:, None], axis=-1).min(axis=1)
    exact = point_segment_distance(x, a, b)
    assert np.all(exact <= sampled + 1e-12)
    assert np.allclose(exact, sampled, atol=2e-3)


def test_point_cylinder_distance_matches_surface_sampling() -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.5, 1.5, size=(300, 3))
    centre, radius = np.array([0.2, -0.1]), 0.35
    # the closest point of a solid cylinder to an outside point lies on its surface: side, top and bottom
    angle, z = np.meshgrid(np.linspace(0, 2 * np.pi, 361), np.linspace(*HEIGHT, 36))
    side = np.stack([centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle), z], -1).reshape(-1, 3)
    rho, phi = np.meshgrid(np.linspace(0, radius, 36), np.linspace(0, 2 * np.pi, 361))
    disk = np.stack([centre[0] + rho * np.cos(phi), centre[1] + rho * np.sin(phi)], -1).reshape(-1, 2)
    caps = [np.column_stack([disk, np.full(len(disk), h)]) for h in HEIGHT]
    surface = np.concatenate([side, *caps])
    sampled = np.linalg.norm(points[:, None] - surface[None], axis=-1).min(axis=1)
    exact = point_cylinder_distance(points, centre, radius, HEIGHT)
    inside = (np.hypot(*(points[:, :2] - centre).T) <= radius) & (points[:, 2] >= 0) & (points[:, 2] <= 0.35)
    assert np.all(exact[inside] == 0.0)
    assert np.allclose(exact[~inside], sampled[~inside], atol=5e-3)
    assert np.all(exact[~inside] <= sampled[~inside] + 1e-9)


def test_cylinder_segment_distance_matches_sampling() -> None:
    rng = np.random.default_rng(4)
    a = rng.uniform(-1.2, 1.2, size=(400, 3)) + np.array([0, 0, 0.6])
    b = a + rng.normal(scale=0.5, size=(400, 3))
    b[:10] = a[:10]
    centre, radius = rng.normal(scale=0.3, size=(400, 2)), rng.uniform(0.2, 0.5, 400)
    exact = cylinder_segment_distance(centre, radius, HEIGHT, a, b)
    sampled = point_cylinder_distance(_points_on(a, b), centre[:, None], radius[:, None], HEIGHT).min(axis=1)
    assert np.all(exact <= sampled + 1e-9)
    length = np.linalg.norm(b - a, axis=1)
    assert np.all(sampled - exact <= length * (SAMPLES[1] - SAMPLES[0]) + 1e-9)
    assert (exact == 0).any() and (exact > 0).any()  # both touching and separate cases were drawn


def test_vertical_segment_distance_is_the_general_one() -> None:
    rng = np.random.default_rng(5)
    a, b, xy = rng.normal(size=(500, 3)), rng.normal(size=(500, 3)), rng.normal(size=(500, 2))
    b[:20] = a[:20]
    b[20:40, :2] = a[20:40, :2]  # vertical bones, parallel to the axis
    base = np.column_stack([xy, np.full(500, HEIGHT[0])])
    top = np.column_stack([xy, np.full(500, HEIGHT[1])])
    assert np.allclose(vertical_segment_distance(xy, HEIGHT, a, b), segment_segment_distance(a, b, base, top))


def test_capsule_robot_is_a_lower_bound_exact_in_the_slab() -> None:
    rng = np.random.default_rng(6)
    segments = rng.uniform(-1.5, 1.5, size=(7, 16, 2, 3)) + np.array([0, 0, 0.8])
    capsules = Capsules(segments, np.full(16, 0.05))
    xy = rng.uniform(-1.0, 1.0, size=(5, 2))
    exact = surface_distance(xy, 0.35, capsules, height_range_m=HEIGHT)
    approx = surface_distance(xy, 0.35, capsules, height_range_m=HEIGHT, exact=False)
    assert exact.shape == approx.shape == (5, 7, 16)
    assert np.all(approx <= exact + 1e-9)
    # bones lying inside the robot's height range and apart from it see the same distance either way
    flat = segments.copy()
    flat[..., 2] = rng.uniform(0.05, 0.3, size=flat.shape[:-1])
    flat_capsules = Capsules(flat, np.full(16, 0.05))
    exact = surface_distance(xy, 0.35, flat_capsules, height_range_m=HEIGHT)
    approx = surface_distance(xy, 0.35, flat_capsules, height_range_m=HEIGHT, exact=False)
    apart = exact > 0
    assert apart.sum() > 100
    assert np.allclose(exact[apart], approx[apart], atol=1e-6)


def test_clearance_reduces_and_masks_absent_people() -> None:
    rng = np.random.default_rng(7)
    keypoints = rng.normal(size=(10, 3, 17, 3)) + np.array([2.0, 0.0, 1.0])  # time x people x joints
    radii = np.full(16, 0.06)
    present = np.ones((10, 3), dtype=bool)
    present[:, 1] = False
    capsules = body_capsules(keypoints, radii, present=present)
    assert capsules.segments.shape == (10, 3, 16, 2, 3)
    robot = rng.normal(size=(4, 10, 2))  # candidates x time
    per_person = person_clearance(robot, 0.35, capsules, height_range_m=HEIGHT)
    assert per_person.shape == (4, 10, 3)
    assert np.all(np.isinf(per_person[..., 1])) and np.all(np.isfinite(per_person[..., [0, 2]]))
    overall = clearance(robot, 0.35, capsules, height_range_m=HEIGHT)
    assert np.allclose(overall, per_person.min(axis=-1))
    nobody = body_capsules(keypoints[:, :0], radii)
    assert np.all(np.isinf(clearance(robot, 0.35, nobody, height_range_m=HEIGHT)))


@pytest.mark.parametrize("radius", [0.0, 0.35])
def test_planar_obstacle_distances_match_sampling(radius: float) -> None:
    rng = np.random.default_rng(8)
    xy = rng.uniform(-3, 3, size=(200, 2))
    t = np.linspace(0, 1, 801)
    # a rotated box: sample its outline
    centre, yaw, half = np.array([[0.5, -0.3]]), np.array([0.6]), np.array([[1.0, 0.4]])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * half[0]
    outline = np.concatenate([corners[i] + t[:, None] * (corners[i + 1] - corners[i]) for i in range(4)])
    c, s = np.cos(yaw[0]), np.sin(yaw[0])
    outline = outline @ np.array([[c, s], [-s, c]]) + centre[0]
    to_outline = np.linalg.norm(xy[:, None] - outline[None], axis=-1).min(axis=1)
    local = (xy - centre[0]) @ np.array([[c, -s], [s, c]])
    inside = np.all(np.abs(local) < half[0], axis=1)
    expected = np.where(inside, -to_outline, to_outline) - radius
    assert np.allclose(disk_box_distance(xy, radius, centre, yaw, half)[:, 0], expected, atol=5e-3)
    circle = disk_circle_distance(xy, radius, np.array([[1.0, 1.0]]), np.array([0.5]))[:, 0]
    assert np.allclose(circle, np.hypot(*(xy - 1.0).T) - 0.5 - radius)
    walls = disk_interior_distance(xy, radius, (3.5, 3.2))
    assert np.allclose(walls, np.minimum(3.5 - np.abs(xy[:, 0]), 3.2 - np.abs(xy[:, 1])) - radius)

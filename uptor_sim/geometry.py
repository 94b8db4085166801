"""Body capsules and distances: bone radii, and the robot footprint to capsules, vectorised over people and time.

The one home of the body's geometry, below ``sim``, ``control`` and ``envs`` (numpy and skeletons only):
:func:`bone_radii` gives every bone's capsule radius (``NAV17_RADII_M`` for nav17), the rest measures.

The robot is a solid vertical cylinder: a disk of radius ``r`` centred at ``(x, y)`` swept over the height
range ``[z0, z1]``. A person is a set of capsules, one per bone: the points within ``radius`` of the segment
between a bone's two joints. Arrays follow the project's layout: ``segments [..., P, B, 2, 3]`` (people,
bones, the two ends, xyz in metres), ``radii_m [..., P, B]`` (broadcast), robot positions ``[..., 2]``
whose leading axes broadcast against the capsules' (time, candidates, ...).

Two robot models are offered. ``exact=True`` measures to the cylinder itself: the distance from a segment
to a solid cylinder is a convex function of the position along the segment, minimised by golden-section
search to well under a micrometre (there is no closed form: the segment-to-disk distance needs a quartic's
roots). ``exact=False`` takes the robot as the capsule around its vertical axis (the cylinder plus half
balls on top and bottom), a closed form that is cheaper and never larger than the exact distance; the
controller uses it inside its rollouts, where it errs on the safe side above the robot's top rim.

Static obstacles are measured in the plane (walls, boxes and cylinders stand on the floor and rise above
the robot), as signed distances from the robot's disk (negative when overlapping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uptor_sim.errors import UptorSimError
from uptor_sim.skeletons import Skeleton, get_skeleton, joint_map

__all__ = [
    "EXTREMITY_RADIUS_M",
    "NAV17_BONE_RADII_M",
    "NAV17_RADII_M",
    "UNMAPPED_RADIUS_M",
    "Capsules",
    "body_capsules",
    "bone_radii",
    "clearance",
    "cylinder_segment_distance",
    "disk_box_distance",
    "disk_circle_distance",
    "disk_interior_distance",
    "person_clearance",
    "point_cylinder_distance",
    "point_segment_distance",
    "segment_segment_distance",
    "surface_distance",
    "vertical_segment_distance",
]

# Capsule radius of each nav17 bone, keyed by the bone's child joint.
NAV17_BONE_RADII_M: dict[str, float] = {
    "r_hip": 0.09, "r_knee": 0.07, "r_ankle": 0.05,
    "l_hip": 0.09, "l_knee": 0.07, "l_ankle": 0.05,
    "spine": 0.13, "thorax": 0.14, "neck": 0.06, "head": 0.10,
    "l_shoulder": 0.06, "l_elbow": 0.045, "l_wrist": 0.04,
    "r_shoulder": 0.06, "r_elbow": 0.045, "r_wrist": 0.04,
}  # fmt: skip
EXTREMITY_RADIUS_M = 0.03  # hands, fingers, toes: bones beyond the last nav17 joint of a limb
UNMAPPED_RADIUS_M = 0.05  # every bone of a skeleton that does not map onto nav17


def bone_radii(skeleton: Skeleton) -> np.ndarray:
    """``[E]`` capsule radius of every bone of ``skeleton``, in edge order.

    A bone of another skeleton takes the radius of the nav17 bone it lies on: the one ending at
    its child joint's nav17 equivalent, else at the nearest mapped joint below it; bones below
    every mapped joint (hands, toes) are extremities.
    """
    nav17 = get_skeleton("nav17")
    try:
        mapping = joint_map(skeleton, nav17)
    except UptorSimError:
        return np.full(len(skeleton.edges), UNMAPPED_RADIUS_M)
    nav_name = {int(j): nav17.names[n] for n, j in enumerate(mapping)}
    children: dict[int, list[int]] = {j: [] for j in range(skeleton.num_joints)}
    for parent, child in skeleton.edges:
        children[parent].append(child)

    def radius_below(joint: int) -> float:
        frontier = [joint]
        while frontier:
            hit = next((nav_name[j] for j in frontier if j in nav_name and nav_name[j] in NAV17_BONE_RADII_M), None)
            if hit is not None:
                return NAV17_BONE_RADII_M[hit]
            frontier = [c for j in frontier for c in children[j]]
        return EXTREMITY_RADIUS_M

    return np.asarray([radius_below(child) for _, child in skeleton.edges])


NAV17_RADII_M = bone_radii(get_skeleton("nav17")).astype(np.float32)
"""``[16]`` capsule radius of each nav17 bone, in edge order (float32 metres)."""

_EPS_M2 = 1e-12  # squared length below which a segment is a point
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
GOLDEN_ITERATIONS = 40  # shrinks the search interval by 0.618**40 ~ 4e-9 of the segment length


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...k,...k->...", u, v)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` clipped to [0, 1], 0 where ``den`` is (nearly) zero (in-place ufuncs: it runs per env step)."""
    shape = np.shape(num)
    out = np.zeros(shape if shape == np.shape(den) else np.broadcast_shapes(shape, np.shape(den)))
    np.divide(num, den, out=out, where=den > _EPS_M2)
    return np.minimum(np.maximum(out, 0.0, out=out), 1.0, out=out)


# --- segments ------------------------------------------------------------------------------------


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[...]`` distance from ``points [..., D]`` to the segments ``a-b`` (``[..., D]``, broadcast)."""
    d = b - a
    s = _ratio(_dot(points - a, d), _dot(d, d))
    gap = a + s[..., None] * d - points
    return np.sqrt(_dot(gap, gap))


def segment_segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``[...]`` shortest distance between segments ``p0-p1`` and ``q0-q1`` (``[..., 3]``, broadcast).

    The closed form of Ericson (Real-Time Collision Detection, 5.1.9), with every degenerate case (either
    or both segments a point, parallel segments) resolved branch-free.
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, b = _dot(d1, d1), _dot(d2, d2), _dot(d1, d2)
    c, f = _dot(d1, r), _dot(d2, r)
    p_point, q_point = a <= _EPS_M2, e <= _EPS_M2
    # general case: s on the lines' common perpendicular (0 for parallel lines), then t for that s
    s = _ratio(b * f - c * e, a * e - b * b)
    t = (b * s + f) / np.where(q_point, 1.0, e)
    s = np.where(t < 0.0, _ratio(-c, a), np.where(t > 1.0, _ratio(b - c, a), s))
    t = np.clip(t, 0.0, 1.0)
    # q a point: t = 0 and s from the projection of q0; p a point: s = 0 and t from the projection of p0
    s = np.where(q_point, _ratio(-c, a), s)
    t = np.where(q_point, 0.0, t)
    t = np.where(p_point, _ratio(f, e), t)
    s = np.where(p_point, 0.0, s)
    gap = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.sqrt(_dot(gap, gap))


def vertical_segment_distance(
    xy: np.ndarray, height_range_m: tuple[float, float], a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """``[...]`` distance from segments ``a-b`` (``[..., 3]``) to the vertical segments over ``xy [..., 2]``.

    :func:`segment_segment_distance` specialised to a vertical second segment: of its dot products only
    the one coupling the bone's direction with the horizontal offset depends on ``xy``, so the rest is
    computed once per bone and broadcast.
    """
    z0, z1 = height_range_m
    h = z1 - z0
    d = b - a
    e = h * h
    a2, bb = _dot(d, d), h * d[..., 2]
    f = h * (a[..., 2] - z0)
    dx, dy = a[..., 0] - xy[..., 0], a[..., 1] - xy[..., 1]
    c = d[..., 0] * dx + d[..., 1] * dy + d[..., 2] * (a[..., 2] - z0)
    s = _ratio(bb * f - c * e, a2 * e - bb * bb)
    t = (bb * s + f) / e
    s = np.where(t < 0.0, _ratio(-c, a2), np.where(t > 1.0, _ratio(bb - c, a2), s))
    t = np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)
    gx, gy = dx + s * d[..., 0], dy + s * d[..., 1]
    gz = a[..., 2] + s * d[..., 2] - z0 - t * h
    return np.sqrt(gx * gx + gy * gy + gz * gz)


# --- the robot's cylinder -------------------------------------------------------------------------


def point_cylinder_distance(
    points: np.ndarray, centre_xy: np.ndarray, radius_m: float | np.ndarray, height_range_m: tuple[float, float]
) -> np.ndarray:
    """``[...]`` distance from ``points [..., 3]`` to a solid vertical cylinder (0 inside)."""
    z0, z1 = height_range_m
    radial = np.maximum(np.hypot(points[..., 0] - centre_xy[..., 0], points[..., 1] - centre_xy[..., 1]) - radius_m, 0)
    vertical = np.maximum(np.maximum(z0 - points[..., 2], points[..., 2] - z1), 0.0)
    return np.hypot(radial, vertical)


def cylinder_segment_distance(
    centre_xy: np.ndarray,
    radius_m: float | np.ndarray,
    height_range_m: tuple[float, float],
    a: np.ndarray,
    b: np.ndarray,
    *,
    iterations: int = GOLDEN_ITERATIONS,
) -> np.ndarray:
    """``[...]`` distance from segments ``a-b`` (``[..., 3]``) to solid vertical cylinders (0 where they meet).

    The distance to a convex body along a segment is convex in the segment parameter, so golden-section
    search finds its minimum; the ends are checked too.
    """
    a, b = np.broadcast_arrays(np.asarray(a), np.asarray(b))
    centre_xy = np.asarray(centre_xy)
    d = b - a

    def at(s: np.ndarray) -> np.ndarray:
        return point_cylinder_distance(a + s[..., None] * d, centre_xy, radius_m, height_range_m)

    shape = np.broadcast_shapes(a.shape[:-1], centre_xy.shape[:-1], np.shape(radius_m))
    lo, hi = np.zeros(shape), np.ones(shape)
    x1, x2 = hi - _GOLDEN, lo + _GOLDEN
    f1, f2 = at(x1), at(x2)
    for _ in range(iterations):
        left = f1 <= f2  # the minimum lies in [lo, x2]
        lo, hi = np.where(left, lo, x1), np.where(left, x2, hi)
        probe = np.where(left, hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo))
        value = at(probe)
        x1, x2 = np.where(left, probe, x2), np.where(left, x1, probe)
        f1, f2 = np.where(left, value, f2), np.where(left, f1, value)
    return np.minimum(np.minimum(f1, f2), np.minimum(at(np.zeros(shape)), at(np.ones(shape))))


# --- bodies ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Capsules:
    """Body capsules: ``segments [..., P, B, 2, 3]`` (metres), ``radii_m`` broadcasting to ``[..., P, B]``.

    ``present`` (bool, broadcasting to ``[..., P, B]``) marks the capsules that exist; absent ones are
    infinitely far (people not in the scene, padded bones).
    """

    segments: np.ndarray
    radii_m: np.ndarray
    present: np.ndarray | None = None


def body_capsules(
    keypoints: np.ndarray,
    radii_m: np.ndarray,
    skeleton: str | Skeleton = "nav17",
    present: np.ndarray | None = None,
) -> Capsules:
    """Capsules of every bone of ``skeleton`` from joints ``keypoints [..., P, J, 3]``; ``radii_m [B]`` per bone.

    ``present [..., P]`` marks the people that exist (all by default).
    """
    edges = np.asarray(get_skeleton(skeleton).edges, dtype=np.int64).reshape(-1, 2)
    segments = np.asarray(keypoints)[..., edges, :]  # [..., P, B, 2, 3]
    mask = None if present is None else np.asarray(present, dtype=bool)[..., None]
    return Capsules(segments, np.asarray(radii_m), mask)


def surface_distance(
    robot_xy: np.ndarray,
    robot_radius_m: float,
    capsules: Capsules,
    *,
    height_range_m: tuple[float, float],
    exact: bool = True,
) -> np.ndarray:
    """``[..., P, B]`` signed surface distance from the robot at ``robot_xy [..., 2]`` to every capsule.

    Negative values measure penetration only approximately (the depth along the axes' closest points).
    """
    xy = np.asarray(robot_xy)[..., None, None, :]
    start, end = capsules.segments[..., 0, :], capsules.segments[..., 1, :]
    if exact:
        axis = cylinder_segment_distance(xy, robot_radius_m, height_range_m, start, end)
    else:
        axis = vertical_segment_distance(xy, height_range_m, start, end) - robot_radius_m
    gap = axis - capsules.radii_m
    return gap if capsules.present is None else np.where(capsules.present, gap, np.inf)


def person_clearance(
    robot_xy: np.ndarray,
    robot_radius_m: float,
    capsules: Capsules,
    *,
    height_range_m: tuple[float, float],
    exact: bool = True,
) -> np.ndarray:
    """``[..., P]`` surface distance from the robot to each person's nearest capsule (inf if absent)."""
    gap = surface_distance(robot_xy, robot_radius_m, capsules, height_range_m=height_range_m, exact=exact)
    return gap.min(axis=-1, initial=np.inf)


def clearance(
    robot_xy: np.ndarray,
    robot_radius_m: float,
    capsules: Capsules,
    *,
    height_range_m: tuple[float, float],
    exact: bool = True,
) -> np.ndarray:
    """``[...]`` smallest surface distance from the robot to any capsule of any person (inf if none)."""
    gap = person_clearance(robot_xy, robot_radius_m, capsules, height_range_m=height_range_m, exact=exact)
    return gap.min(axis=-1, initial=np.inf)


# --- static obstacles (planar) ---------------------------------------------------------------------------


def disk_interior_distance(xy: np.ndarray, radius_m: float, half_extents_m: tuple[float, float]) -> np.ndarray:
    """``[...]`` signed distance from a disk at ``xy [..., 2]`` to the walls of a centred rectangle, from inside."""
    hx, hy = half_extents_m
    return np.minimum(hx - np.abs(xy[..., 0]), hy - np.abs(xy[..., 1])) - radius_m


def disk_box_distance(
    xy: np.ndarray, radius_m: float, centre_xy: np.ndarray, yaw_rad: np.ndarray, half_extents_m: np.ndarray
) -> np.ndarray:
    """``[..., K]`` signed distance from a disk at ``xy [..., 2]`` to K boxes (``centre [K, 2]``, ``yaw [K]``,
    ``half_extents [K, 2]``)."""
    offset = xy[..., None, :] - centre_xy
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    local = np.stack([c * offset[..., 0] + s * offset[..., 1], -s * offset[..., 0] + c * offset[..., 1]], axis=-1)
    q = np.abs(local) - half_extents_m
    outside = np.hypot(np.maximum(q[..., 0], 0.0), np.maximum(q[..., 1], 0.0))
    inside = np.minimum(np.maximum(q[..., 0], q[..., 1]), 0.0)
    return outside + inside - radius_m


def disk_circle_distance(xy: np.ndarray, radius_m: float, centre_xy: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
    """``[..., K]`` signed distance from a disk at ``xy [..., 2]`` to K discs (``centre [K, 2]``, ``radii [K]``)."""
    offset = xy[..., None, :] - centre_xy
    return np.hypot(offset[..., 0], offset[..., 1]) - radii_m - radius_m

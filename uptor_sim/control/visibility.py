"""Where the robot's sensor has looked recently: a planar grid of the times each cell was last in view.

Every control step :meth:`VisibilityMap.observe` casts rays across the sensor's horizontal field of
view (one per degree, out to its range) in the plane, stops each at the first wall or obstacle cell or
at the first tracked person (a disc around their body), and stamps the cells the rays reach with the
time. Cells in walls and obstacles count as seen (nobody steps out of them). :meth:`near_unseen` then
marks the places where a disk of the given radius would overlap space not seen for ``memory_s``: where
someone the robot does not know about could be.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from uptor_sim.sim.sensor import SensorConfig, sensor_pose

if TYPE_CHECKING:
    from uptor_sim.control.planner import StaticMap

__all__ = ["VisibilityMap"]

_RAYS_PER_DEG = 1.0
_OCCLUDER_RADIUS_M = 0.25  # a tracked person hides what is behind this disc around their pelvis


class VisibilityMap:
    """Last-seen times of the cells of a grid over the arena, from the sensor's field of view and range."""

    def __init__(self, static_map: StaticMap, sensor: SensorConfig, resolution_m: float) -> None:
        half = np.asarray(static_map.half_extents_m, dtype=np.float64)
        self.sensor, self.resolution_m, self.walls = sensor, float(resolution_m), static_map.walls
        self.origin = -half
        self.shape = tuple(int(c) for c in np.ceil(2 * half / resolution_m).astype(int) + 1)
        ij = np.stack(np.meshgrid(*(np.arange(n) for n in self.shape), indexing="ij"), axis=-1)
        self.centres = self.origin + ij * self.resolution_m  # [X, Y, 2]
        self.blocked = static_map.distance(self.centres, 0.0) < 0.0  # walls and obstacles
        reach_m = min(sensor.range_m, float(np.hypot(*(2 * half))))
        self._steps_m = np.arange(1, math.ceil(reach_m / (0.5 * resolution_m)) + 1) * 0.5 * resolution_m
        rays = max(2, math.ceil(sensor.fov_deg * _RAYS_PER_DEG) + 1)
        half_fov = math.radians(sensor.fov_deg) / 2
        self._ray_offsets = np.linspace(-half_fov, half_fov, rays, endpoint=sensor.fov_deg < 360.0)
        self.reset()

    def reset(self) -> None:
        """Nothing seen yet."""
        self.last_seen_s = np.full(self.shape, -np.inf)
        self._in_fov = np.zeros(self.shape, bool)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest cell indices of ``xy [..., 2]`` (clipped to the grid) and whether they lie on it."""
        cell = np.rint((np.asarray(xy, dtype=np.float64) - self.origin) / self.resolution_m).astype(np.int64)
        top = np.array(self.shape) - 1
        inside = np.all((cell >= 0) & (cell <= top), axis=-1)
        cell = np.clip(cell, 0, top)
        return cell[..., 0], cell[..., 1], inside

    def observe(
        self, robot_xy: np.ndarray, robot_yaw_rad: float, now_s: float, people_xy: np.ndarray, robot_radius_m: float
    ) -> None:
        """Stamp the cells in view now (rays stopped by walls, obstacles and the people at ``people_xy [P, 2]``)."""
        origin, yaw = sensor_pose(self.sensor.mount, np.asarray(robot_xy, dtype=np.float64), robot_yaw_rad)
        bearings = yaw + self._ray_offsets
        directions = np.stack([np.cos(bearings), np.sin(bearings)], axis=-1)  # [R, 2]
        points = origin[:2] + self._steps_m[None, :, None] * directions[:, None, :]  # [R, S, 2]
        i, j, inside = self._cells(points)
        stop = self.blocked[i, j] | (~inside if self.walls else np.zeros_like(inside))
        free_m = np.where(stop.any(axis=1), self._steps_m[np.argmax(stop, axis=1)], self._steps_m[-1])
        if len(people_xy):
            offset = np.asarray(people_xy, dtype=np.float64)[None] - origin[:2]  # [1, P, 2]
            along = (offset * directions[:, None, :]).sum(axis=-1)  # [R, P]
            across = np.abs(offset[..., 0] * directions[:, None, 1] - offset[..., 1] * directions[:, None, 0])
            hit = (along > 0.0) & (across < _OCCLUDER_RADIUS_M)
            free_m = np.minimum(free_m, np.where(hit, along + _OCCLUDER_RADIUS_M, np.inf).min(axis=1))
        rel = self.centres - origin[:2]
        distance = np.hypot(rel[..., 0], rel[..., 1])
        bearing = np.angle(np.exp(1j * (np.arctan2(rel[..., 1], rel[..., 0]) - yaw)))
        rays = len(self._ray_offsets)
        ray = np.rint((bearing - self._ray_offsets[0]) / (self._ray_offsets[1] - self._ray_offsets[0])).astype(np.int64)
        ray = ray % rays if self.sensor.fov_deg >= 360.0 else np.clip(ray, 0, rays - 1)
        self._in_fov = np.abs(bearing) <= math.radians(self.sensor.fov_deg) / 2 + 1e-9
        seen = self._in_fov & (distance <= free_m[ray] + 0.5 * self.resolution_m)
        own = np.hypot(*np.moveaxis(self.centres - robot_xy, -1, 0)) <= robot_radius_m
        self.last_seen_s[seen | own] = now_s

    def unseen(self, now_s: float, memory_s: float) -> np.ndarray:
        """``[X, Y]`` cells of open space not in view for longer than ``memory_s``."""
        return (now_s - self.last_seen_s > memory_s) & ~self.blocked

    def near_unseen(self, now_s: float, memory_s: float, radius_m: float, within_view: bool = False) -> np.ndarray:
        """``[X, Y]`` cells within ``radius_m`` of open space not seen for ``memory_s`` (a dilation of it);
        ``within_view`` keeps only the unseen space inside the field of view of the last :meth:`observe`
        (hidden behind something, or beyond the range), not the space outside it (beside and behind)."""
        unseen = self.unseen(now_s, memory_s)
        if within_view:
            unseen &= self._in_fov
        reach = math.ceil(radius_m / self.resolution_m)
        di, dj = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1), indexing="ij")
        disk = np.hypot(di, dj) * self.resolution_m <= radius_m
        padded = np.pad(unseen, reach, constant_values=not self.walls)
        near = np.zeros_like(unseen)
        nx, ny = self.shape
        for a, b in zip(di[disk].tolist(), dj[disk].tolist(), strict=True):
            near |= padded[reach + a : reach + a + nx, reach + b : reach + b + ny]
        return near

    def lookup(self, mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """``mask [X, Y]`` read at the nearest cells of ``xy [..., 2]`` (off the grid: True only without walls)."""
        i, j, inside = self._cells(xy)
        return np.where(inside, mask[i, j], not self.walls)

    def seen_empty(self, xy: np.ndarray, radius_m: np.ndarray, now_s: float, people_xy: np.ndarray) -> np.ndarray:
        """``[K]`` whether the disks ``xy [K, 2]``, ``radius_m [K]`` are in view now with no tracked person in them.

        The disk is checked at its centre and at eight points on its rim.
        """
        angles = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
        rim = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        points = np.concatenate([xy[:, None], xy[:, None] + radius_m[:, None, None] * rim[None]], axis=1)  # [K, 9, 2]
        i, j, inside = self._cells(points)
        in_view = (inside & (self.last_seen_s[i, j] >= now_s)).all(axis=1)
        if len(people_xy):
            gap = np.hypot(*np.moveaxis(xy[:, None] - np.asarray(people_xy)[None], -1, 0))  # [K, P]
            in_view &= ~(gap <= radius_m[:, None] + _OCCLUDER_RADIUS_M).any(axis=1)
        return in_view

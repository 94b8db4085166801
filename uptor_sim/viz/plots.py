"""Figures for people who will not open a viewer: an episode seen from above and a forecast's skeleton strip.

Every figure has a fixed size in pixels (:data:`TOPDOWN_SIZE_PX`; :data:`STRIP_WIDTH_PX` by
:data:`STRIP_ROW_HEIGHT_PX` per row) so that reports can lay them out blind. They are drawn on matplotlib's
Agg canvas without pyplot, so plotting touches no global state and needs no display; matplotlib is
imported only when a figure is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from uptor_sim.errors import UptorSimError
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M
from uptor_sim.skeletons import Skeleton, get_skeleton

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from uptor_sim.bench.closed_loop import EpisodeResult
    from uptor_sim.control.planner import PlanStep
    from uptor_sim.sim.scenario import Arena, Scenario

__all__ = [
    "DPI",
    "STRIP_ROW_HEIGHT_PX",
    "STRIP_WIDTH_PX",
    "TOPDOWN_SIZE_PX",
    "ArenaBoxes",
    "ClosestApproach",
    "EpisodeTrace",
    "TraceRecorder",
    "arena_boxes",
    "closest_approach",
    "plot_episode_topdown",
    "plot_forecast_strip",
    "plot_trace",
]

DPI = 100
TOPDOWN_SIZE_PX = (800, 800)  # (width, height) of plot_episode_topdown's image
STRIP_WIDTH_PX = 1200  # width of plot_forecast_strip's image
STRIP_ROW_HEIGHT_PX = 220  # height of each of its rows (observed, true future, one per predictor)
ROBOT_COLOR = "#222222"
PEOPLE_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
ARROW_TAIL_M = 0.15  # a path's end arrow points from its last point at least this far back
STRIP_SLOT_M = 1.2  # width of one pose's column in a forecast strip
OBSERVED_STRIP_COLOR, TRUE_STRIP_COLOR, GHOST_COLOR = "#555555", "#1f77b4", "#cccccc"
MIN_TRAVEL_M = 0.05  # below this root displacement a strip keeps the world x axis as its forward direction


# --- episode geometry shared with the rerun recordings ---------------------------------------------------


class ArenaBoxes(NamedTuple):
    """Every static box of an arena, walls first: centres and half extents ``[N, 3]`` (m), yaw ``[N]`` (rad)."""

    centres_m: np.ndarray
    half_sizes_m: np.ndarray
    yaw_rad: np.ndarray
    is_wall: np.ndarray


def arena_boxes(arena: Arena) -> ArenaBoxes:
    """The walls (placed as the MuJoCo scene places them, outside the floor's edges) and the obstacle boxes."""
    half_x, half_y = arena.size_m[0] / 2, arena.size_m[1] / 2
    t, h = arena.wall_thickness_m, arena.wall_height_m
    walls = np.array(
        [
            [half_x + t / 2, 0.0, h / 2, t / 2, half_y + t, h / 2],
            [-half_x - t / 2, 0.0, h / 2, t / 2, half_y + t, h / 2],
            [0.0, half_y + t / 2, h / 2, half_x + t, t / 2, h / 2],
            [0.0, -half_y - t / 2, h / 2, half_x + t, t / 2, h / 2],
        ]
    )[: 4 if arena.walls else 0]
    boxes = np.array(
        [[b.x, b.y, b.size_m[2] / 2, b.size_m[0] / 2, b.size_m[1] / 2, b.size_m[2] / 2] for b in arena.boxes]
    ).reshape(-1, 6)
    rows = np.concatenate([walls, boxes])
    yaw = np.concatenate([np.zeros(len(walls)), [b.yaw_rad for b in arena.boxes]])
    is_wall = np.arange(len(rows)) < len(walls)
    return ArenaBoxes(rows[:, :3], rows[:, 3:], yaw, is_wall)


@dataclass(frozen=True)
class ClosestApproach:
    """The moment of an episode when the robot came closest to anyone, and where both were."""

    time_s: float
    robot_xy: np.ndarray  # [2] m
    person_xy: np.ndarray  # [2] m, the person's root joint
    clearance_m: float  # surface distance from the robot to the person's nearest body segment
    person: int


def closest_approach(
    times_s: np.ndarray, robot_xy: np.ndarray, people_xy: np.ndarray, clearance_m: np.ndarray
) -> ClosestApproach | None:
    """The least clearance over ``times_s [T]`` (``robot_xy [T, 2]``, ``people_xy [P, T, 2]``, ``clearance [T, P]``).

    Non-finite clearances (a person absent) are skipped; None when nobody was ever present.
    """
    clearance = np.asarray(clearance_m, dtype=np.float64)
    if clearance.size == 0 or not np.isfinite(clearance).any():
        return None
    step, person = np.unravel_index(np.argmin(np.where(np.isfinite(clearance), clearance, np.inf)), clearance.shape)
    return ClosestApproach(
        time_s=float(times_s[step]),
        robot_xy=np.asarray(robot_xy[step], dtype=np.float64),
        person_xy=np.asarray(people_xy[person][step], dtype=np.float64),
        clearance_m=float(clearance[step, person]),
        person=int(person),
    )


@dataclass(frozen=True)
class EpisodeTrace:
    """What an episode did, per control step: enough for plots and summaries without a recording."""

    scenario: Scenario  # the episode's own (jittered) scenario: arena, goal
    times_s: np.ndarray  # [T]
    robot_pose: np.ndarray  # [T, 3] x m, y m, yaw rad
    people_root_xy: np.ndarray  # [P, T, 2] m, NaN while a person is absent
    clearance_m: np.ndarray  # [T, P] m (the env's), inf while a person is absent

    def closest_approach(self) -> ClosestApproach | None:
        """The moment of least clearance (None when nobody was ever present)."""
        return closest_approach(self.times_s, self.robot_pose[:, :2], self.people_root_xy, self.clearance_m)


class TraceRecorder:
    """A :class:`~uptor_sim.bench.closed_loop.Recorder` keeping an episode's :class:`EpisodeTrace` for plots."""

    def __init__(self) -> None:
        self._scenario: Scenario | None = None
        self._rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.result: EpisodeResult | None = None

    def begin(self, scenario: Scenario) -> None:
        self._scenario, self._rows, self.result = scenario, [], None

    def record(self, step: int, observation: Mapping[str, Any], info: Mapping[str, Any], plan: PlanStep | None) -> None:
        """Keep the state's time, robot pose, people's roots (nav17 pelvis) and presence, and clearances."""
        people = int(info["num_people"])
        root = get_skeleton("nav17").root  # info keypoints are nav17
        self._rows.append(
            (
                float(info["time_s"]),
                np.asarray(info["robot_pose"], dtype=np.float64),
                np.asarray(info["people_keypoints"])[:people, root, :2],
                np.asarray(info["people_active"])[:people],
                np.asarray(info["clearance_m"], dtype=np.float64)[:people],
            )
        )

    def end(self, result: EpisodeResult | None) -> None:
        self.result = result

    def trace(self) -> EpisodeTrace:
        """The recorded episode's trace (after the episode has run)."""
        if self._scenario is None or not self._rows:
            raise UptorSimError("TraceRecorder: no episode recorded yet (run_episode(..., recorder=this) first)")
        times, poses, roots, active, clearance = (np.stack(column) for column in zip(*self._rows, strict=True))
        return EpisodeTrace(
            scenario=self._scenario,
            times_s=times,
            robot_pose=poses,
            people_root_xy=np.where(active[..., None], roots, np.nan).transpose(1, 0, 2),
            clearance_m=clearance,
        )


# --- figures ------------------------------------------------------------------------------------------------


def _figure(width_px: int, height_px: int) -> Figure:
    """A figure of exactly ``width_px x height_px`` pixels at :data:`DPI`, on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_px / DPI, height_px / DPI), dpi=DPI)
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path_png: str | Path) -> Path:
    """Write ``figure`` as PNG (creating the folder) at its fixed size; no tight bounding box."""
    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", dpi=DPI)
    return path


def _as_array(name: str, value: np.ndarray, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as float64, checked against ``shape`` (None matches any length)."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, array.shape, strict=True)):
        expected = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise UptorSimError(f"{name}: expected shape {expected}, found {list(array.shape)}")
    return array


def _draw_arena(axes: Axes, arena: Arena) -> None:
    """Floor, walls, obstacle boxes (rotated) and cylinders, from above."""
    from matplotlib.collections import PatchCollection, PolyCollection
    from matplotlib.patches import Circle, Rectangle

    half_x, half_y = arena.size_m[0] / 2, arena.size_m[1] / 2
    axes.add_patch(Rectangle((-half_x, -half_y), 2 * half_x, 2 * half_y, facecolor="#f2f2ef", edgecolor="none"))
    boxes = arena_boxes(arena)
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    c, s = np.cos(boxes.yaw_rad), np.sin(boxes.yaw_rad)
    rotation = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # [N, 2, 2]
    local = corners[None] * boxes.half_sizes_m[:, None, :2]
    polygons = boxes.centres_m[:, None, :2] + np.einsum("nij,nkj->nki", rotation, local)
    colors = np.where(boxes.is_wall[:, None], [0.72, 0.66, 0.58], [0.45, 0.5, 0.58])
    axes.add_collection(PolyCollection(list(polygons), facecolors=colors, edgecolors="none"))
    circles = [Circle((cyl.x, cyl.y), cyl.radius_m) for cyl in arena.cylinders]
    axes.add_collection(PatchCollection(circles, facecolor=(0.45, 0.5, 0.58), edgecolor="none"))


def plot_episode_topdown(
    path_png: str | Path,
    robot_path: np.ndarray,
    people_root_paths: Sequence[np.ndarray],
    arena: Arena | None = None,
    closest: ClosestApproach | None = None,
    *,
    goal_xy: Sequence[float] | None = None,
    robot_radius_m: float = FOOTPRINT_RADIUS_M,
    title: str | None = None,
) -> Path:
    """Write a :data:`TOPDOWN_SIZE_PX` PNG of an episode from above: arena, robot and people paths, closest approach.

    ``robot_path [T, 2]`` and each person's ``[T_p, 2]`` root path are world x, y in metres (NaN rows, where a
    person is absent, break the line); the closest approach is drawn as the robot's footprint there, a line
    to the person and a label with the clearance and time.
    """
    from matplotlib.patches import Circle

    robot = _as_array("robot_path", robot_path, (None, 2))
    people = [_as_array(f"people_root_paths[{p}]", path, (None, 2)) for p, path in enumerate(people_root_paths)]
    figure = _figure(*TOPDOWN_SIZE_PX)
    axes = figure.add_axes((0.08, 0.07, 0.88, 0.86))
    if arena is not None:
        _draw_arena(axes, arena)
    for p, path in enumerate(people):
        color = PEOPLE_COLORS[p % len(PEOPLE_COLORS)]
        axes.plot(path[:, 0], path[:, 1], color=color, lw=1.6, label=f"person {p}")
        seen = path[np.isfinite(path).all(axis=1)]
        if len(seen):
            axes.plot(*seen[0], "o", color=color, ms=5)
        behind = np.flatnonzero(np.hypot(*(seen - seen[-1]).T) > ARROW_TAIL_M) if len(seen) else []
        if len(behind):  # an arrowhead at the end, pointing along the last stretch of the path
            axes.annotate("", xy=seen[-1], xytext=seen[behind[-1]], arrowprops={"arrowstyle": "-|>", "color": color})
    axes.plot(robot[:, 0], robot[:, 1], color=ROBOT_COLOR, lw=2.2, label="robot")
    if len(robot):
        axes.add_patch(Circle(robot[0], robot_radius_m, fill=False, edgecolor=ROBOT_COLOR, lw=1.0, ls=":"))
    if goal_xy is not None:
        axes.plot(*goal_xy, marker="*", color="#d62728", ms=14, ls="none", label="goal")
    if closest is not None:
        axes.add_patch(Circle(closest.robot_xy, robot_radius_m, fill=False, edgecolor="#d62728", lw=1.5))
        segment = np.stack([closest.robot_xy, closest.person_xy])
        axes.plot(segment[:, 0], segment[:, 1], color="#d62728", lw=1.2, ls="--")
        axes.plot(*closest.person_xy, marker="x", color="#d62728", ms=9, mew=2, ls="none")
        axes.annotate(
            f"closest: {closest.clearance_m:.2f} m at {closest.time_s:.1f} s (person {closest.person})",
            xy=closest.robot_xy,
            xytext=(8, 10),
            textcoords="offset points",
            color="#d62728",
            fontsize=9,
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 1.5},
        )
    axes.set_aspect("equal", adjustable="box")
    if arena is not None:
        margin = arena.wall_thickness_m + 0.3
        axes.set_xlim(-arena.size_m[0] / 2 - margin, arena.size_m[0] / 2 + margin)
        axes.set_ylim(-arena.size_m[1] / 2 - margin, arena.size_m[1] / 2 + margin)
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.legend(loc="upper right", fontsize=8, framealpha=0.8)
    if title:
        axes.set_title(title)
    return _save(figure, path_png)


def _side_view(joints: np.ndarray, forward_xy: np.ndarray) -> np.ndarray:
    """``[..., J, 2]`` (distance along ``forward_xy``, height) of world joints ``[..., J, 3]``."""
    return np.stack([joints[..., :2] @ forward_xy, joints[..., 2]], axis=-1)


def _strip_frames(length: int, every_n: int) -> np.ndarray:
    """Every ``every_n``-th frame index of ``length`` frames, counted back so that the last frame is shown."""
    return np.arange(length - 1, -1, -every_n)[::-1]


def _draw_poses(axes: Axes, poses_2d: np.ndarray, edges: np.ndarray, color: str, width: float = 1.6) -> None:
    """Bones of ``poses_2d [S, J, 2]`` as one line collection."""
    from matplotlib.collections import LineCollection

    if len(poses_2d):
        axes.add_collection(LineCollection(poses_2d[:, edges].reshape(-1, 2, 2), colors=color, linewidths=width))


def _slot_label(offset: int, rate_hz: float | None) -> str:
    """A strip column's time from the last observed frame: seconds when the rate is known, else frames."""
    return f"{offset / rate_hz:+.1f} s" if rate_hz else f"{offset:+d}"


def plot_trace(path_png: str | Path, trace: EpisodeTrace, *, title: str | None = None) -> Path:
    """:func:`plot_episode_topdown` of a recorded episode: its arena, goal, paths and closest approach."""
    scenario = trace.scenario
    return plot_episode_topdown(
        path_png,
        trace.robot_pose[:, :2],
        list(trace.people_root_xy),
        scenario.arena,
        trace.closest_approach(),
        goal_xy=(scenario.robot.goal.x, scenario.robot.goal.y),
        title=title or scenario.name,
    )


def plot_forecast_strip(
    path_png: str | Path,
    observed: np.ndarray,
    future: np.ndarray,
    predicted: Mapping[str, np.ndarray],
    skeleton: str | Skeleton = "nav17",
    *,
    every_n: int = 5,
    observed_valid: np.ndarray | None = None,
    rate_hz: float | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG strip of poses seen from the side: the observed and true poses, then one row per prediction.

    ``observed [T_in, J, 3]``, ``future [T_out, J, 3]`` and each ``predicted[name] [T_out, J, 3]`` are world
    joints in metres. Every ``every_n``-th frame (always including the last observed and the last future
    frame) gets a column, labelled with its time from the last observed frame (seconds given ``rate_hz``,
    else frames); dropped observed frames (``observed_valid [T_in]`` False) leave their column empty. The
    view looks across the direction of travel; each column is centred on the true root at its frame, so
    a prediction's horizontal offset in its column is its error along the way. Prediction rows show the
    true pose in grey beneath and their mean joint error at the last frame. The image is
    :data:`STRIP_WIDTH_PX` wide and :data:`STRIP_ROW_HEIGHT_PX` high per row (``1 + len(predicted)`` rows).
    """
    skeleton = get_skeleton(skeleton)
    joints = skeleton.num_joints
    past = _as_array("observed", observed, (None, joints, 3))
    truth = _as_array("future", future, (None, joints, 3))
    guesses = {name: _as_array(f"predicted[{name!r}]", p, truth.shape) for name, p in predicted.items()}
    valid = np.ones(len(past), bool) if observed_valid is None else np.asarray(observed_valid, dtype=bool)
    if valid.shape != (len(past),):
        raise UptorSimError(f"observed_valid: expected shape [{len(past)}], found {list(valid.shape)}")
    if every_n < 1:
        raise UptorSimError(f"every_n: expected a positive frame step, found {every_n}")
    if not valid.any():
        raise UptorSimError("observed_valid: no observed frame is valid, so the strip has no reference pose")

    root, edges = skeleton.root, np.asarray(skeleton.edges)
    travel = truth[-1, root, :2] - past[np.flatnonzero(valid)[0], root, :2]
    norm = float(np.hypot(*travel))
    forward_xy = travel / norm if norm > MIN_TRAVEL_M else np.array([1.0, 0.0])

    shown_past, shown_future = _strip_frames(len(past), every_n), _strip_frames(len(truth), every_n)
    columns = len(shown_past) + len(shown_future)
    centres_m = np.arange(columns) * STRIP_SLOT_M

    def placed(poses: np.ndarray, reference_xy: np.ndarray, column: np.ndarray) -> np.ndarray:
        """Side views of ``poses [S, J, 3]``, shifted so that each ``reference_xy [S, 2]`` sits in its column."""
        view = _side_view(poses, forward_xy)
        view[..., 0] += (centres_m[column] - reference_xy @ forward_xy)[:, None]
        return view

    seen = np.flatnonzero(valid[shown_past])  # columns of the observed frames that arrived
    past_2d = placed(past[shown_past[seen]], past[shown_past[seen], root, :2], seen)
    future_columns = len(shown_past) + np.arange(len(shown_future))
    truth_xy = truth[shown_future, root, :2]
    truth_2d = placed(truth[shown_future], truth_xy, future_columns)
    rows = [("observed | true", truth_2d, TRUE_STRIP_COLOR, "")]
    for k, (name, guess) in enumerate(guesses.items()):
        error_m = float(np.linalg.norm(guess[-1] - truth[-1], axis=-1).mean())
        guess_2d = placed(guess[shown_future], truth_xy, future_columns)
        rows.append((f"{name}\n{error_m:.2f} m at end", guess_2d, PEOPLE_COLORS[(k + 1) % len(PEOPLE_COLORS)], "g"))

    height_px = STRIP_ROW_HEIGHT_PX * len(rows)
    figure = _figure(STRIP_WIDTH_PX, height_px)
    axes_rows = figure.subplots(len(rows), 1, squeeze=False)[:, 0]
    figure.subplots_adjust(left=0.13, right=0.98, bottom=45 / height_px, top=1 - 30 / height_px, hspace=0.12)
    heights = np.concatenate([past_2d[..., 1].ravel(), *(poses[..., 1].ravel() for _, poses, _, _ in rows)])
    labels = [_slot_label(int(f) - (len(past) - 1), rate_hz) for f in shown_past]
    labels += [_slot_label(int(f) + 1, rate_hz) for f in shown_future]
    now_m = (len(shown_past) - 0.5) * STRIP_SLOT_M
    for axes, (label, poses, color, ghost) in zip(axes_rows, rows, strict=True):
        _draw_poses(axes, past_2d, edges, OBSERVED_STRIP_COLOR)
        if ghost:
            _draw_poses(axes, truth_2d, edges, GHOST_COLOR, width=2.4)
        _draw_poses(axes, poses, edges, color)
        axes.axvline(now_m, color="#999999", lw=0.8, ls="--")
        axes.axhline(0.0, color="#999999", lw=0.6)
        axes.set_xlim(centres_m[0] - STRIP_SLOT_M / 2, centres_m[-1] + STRIP_SLOT_M / 2)
        axes.set_ylim(min(float(heights.min()), 0.0) - 0.05, float(heights.max()) + 0.1)
        axes.set_aspect("equal", adjustable="box")  # the same limits in every row, so the same scale and box
        axes.set_xticks(centres_m, labels if axes is axes_rows[-1] else [])
        axes.set_yticks([])
        axes.set_ylabel(label, rotation=0, ha="right", va="center", fontsize=9)
        axes.tick_params(labelsize=8)
    for column in np.flatnonzero(~valid[shown_past]):
        axes_rows[0].text(centres_m[column], 0.9, "dropped", ha="center", va="center", color="#999999", fontsize=8)
    axes_rows[-1].set_xlabel("time from the last observed frame (observed left of the dashed line)", fontsize=9)
    if title:
        figure.suptitle(title, fontsize=10)
    return _save(figure, path_png)

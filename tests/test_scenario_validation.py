"""Scenario input that used to crash later or pass silently: non-finite numbers, blocked start or goal, binary files."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest

from uptor_sim.errors import ScenarioError
from uptor_sim.sim.scenario import load_scenario

BASE = {
    "robot": {"start": {"x": -2.0, "y": 0.0, "yaw_rad": 0.0}, "goal": {"x": 2.0, "y": 0.0}},
    "arena": {"size_m": [10.0, 10.0], "boxes": [{"x": 0.0, "y": 3.0, "size_m": [1.0, 1.0, 1.0]}]},
    "people": [{"clip": "cmu:07_01", "placement": {"x": 0.0, "y": -2.0, "heading_rad": 1.57}, "time_offset_s": 1.0}],
}


def _with(path: tuple[str | int, ...], value: object) -> dict:
    spec = copy.deepcopy(BASE)
    node = spec
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return spec


NON_FINITE_FIELDS = {
    "people[0].time_offset_s": ("people", 0, "time_offset_s"),
    "people[0].placement.heading_rad": ("people", 0, "placement", "heading_rad"),
    "people[0].placement.x": ("people", 0, "placement", "x"),
    "robot.start.yaw_rad": ("robot", "start", "yaw_rad"),
    "robot.goal.y": ("robot", "goal", "y"),
    "arena.boxes[0].size_m": ("arena", "boxes", 0, "size_m"),
    "arena.boxes[0].yaw_rad": ("arena", "boxes", 0, "yaw_rad"),
    "time_limit_s": ("time_limit_s",),
}


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("field", NON_FINITE_FIELDS, ids=NON_FINITE_FIELDS)
def test_non_finite_numbers_are_refused_naming_the_field(field: str, bad: float) -> None:
    path = NON_FINITE_FIELDS[field]
    value = [1.0, bad, 1.0] if path[-1] == "size_m" else bad
    with pytest.raises(ScenarioError, match=re.escape(field) + ".*finite"):
        load_scenario(_with(path, value))


def test_non_finite_numbers_in_yaml_text_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "nan.yaml"
    path.write_text("robot:\n  start: {x: -2.0, y: 0.0, yaw_rad: .nan}\n  goal: {x: 2.0, y: 0.0}\n")
    with pytest.raises(ScenarioError, match=r"nan.yaml: robot.start.yaw_rad"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("field", "obstacle"),
    [
        ("goal", {"boxes": [{"x": 2.0, "y": 0.0, "size_m": [1.0, 1.0, 1.0]}]}),
        ("goal", {"cylinders": [{"x": 2.1, "y": 0.0, "radius_m": 0.4}]}),
        ("start", {"boxes": [{"x": -2.0, "y": 0.5, "yaw_rad": 0.7, "size_m": [0.4, 0.4, 1.0]}]}),
        ("start", {"cylinders": [{"x": -2.5, "y": 0.0, "radius_m": 0.3}]}),
    ],
)
def test_start_or_goal_inside_an_obstacle_is_refused(field: str, obstacle: dict) -> None:
    spec = copy.deepcopy(BASE)
    spec["arena"] = {"size_m": [10.0, 10.0], **obstacle}
    with pytest.raises(ScenarioError, match=f"robot.{field} .* of arena.(boxes|cylinders)"):
        load_scenario(spec)


def test_obstacles_clear_of_start_and_goal_are_accepted() -> None:
    spec = copy.deepcopy(BASE)
    spec["arena"]["cylinders"] = [{"x": -2.0, "y": 0.6, "radius_m": 0.2}]  # 0.4 m from the start: clear by 0.05 m
    assert load_scenario(spec).arena.cylinders[0].radius_m == 0.2


def test_a_binary_file_is_refused_in_one_error(tmp_path: Path) -> None:
    path = tmp_path / "binary.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ScenarioError, match=r"binary\.yaml: expected a UTF-8 YAML text file"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("tiny:\n  scenarios: [crossing, 3]\n", r"tiny\.scenarios\[1\]: expected a name or mapping, found 3"),
        ("tiny: [crossing, doorway]\n", r"tiny: expected a mapping with 'scenarios', found \['crossing'"),
        ("tiny:\n", r"tiny: expected a mapping with 'scenarios', found None"),
        ("tiny:\n  scenarios: []\n", r"tiny\.scenarios: expected a non-empty list of scenarios, found \[\]"),
        ("tiny:\n  description: no list\n", r"tiny\.scenarios: expected a non-empty list of scenarios, found None"),
        ("tiny: {scenarios: [crossing\n", r"expected a YAML suites file"),
        ("- just\n- a list\n", r"no suite named 'tiny'; found list"),
    ],
)
def test_suite_file_problems_are_one_scenario_error(tmp_path: Path, text: str, problem: str) -> None:
    from uptor_sim.bench.closed_loop import load_suite

    path = tmp_path / "suites.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=problem):
        load_suite("tiny", path)


def test_a_binary_suites_file_is_one_scenario_error(tmp_path: Path) -> None:
    from uptor_sim.bench.closed_loop import load_suite

    path = tmp_path / "suites.yaml"
    path.write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(ScenarioError, match="expected a YAML suites file"):
        load_suite("tiny", path)

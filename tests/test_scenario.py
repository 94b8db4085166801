"""Scenario files: every shipped file loads, bad files name the field, random scenarios interact and split."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from uptor_sim.errors import ScenarioError
from uptor_sim.sim.humans import People, ReplayedPerson, cached_catalog, load_clip_ref
from uptor_sim.sim.scenario import Scenario, dump_scenario, load_scenario, random_scenario
from uptor_sim.sim.sensor import SensorConfig

# Every scenario file; suites.yaml lists suites of them for the benchmark and is not a scenario itself.
SCENARIOS = sorted(p for p in (Path(__file__).resolve().parents[1] / "scenarios").glob("*.yaml") if p.stem != "suites")
MINIMAL = {"robot": {"start": {"x": -2.0, "y": 0.0}, "goal": {"x": 2.0, "y": 0.0}}}


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_loads(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert scenario.people and scenario.description


def test_the_shipped_set_is_complete() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {"crossing", "head_on_corridor", "overtaking", "standing_person", "group"} <= names


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_resolves_its_clips(path: Path) -> None:
    scenario = load_scenario(path)
    people = People.from_scenario(scenario)
    assert people.num_people == len(scenario.people)
    assert np.isfinite(people.joints_at(1.0)).all()


def test_defaults_and_derived_rates() -> None:
    scenario = load_scenario(MINIMAL)
    assert scenario.control_rate_hz == 10.0 and scenario.physics_steps_per_control == 10
    assert scenario.sensor == SensorConfig.preset("kinect-metrabs")
    assert scenario.arena.walls and scenario.people == ()


def test_sensor_accepts_a_preset_name_or_overrides() -> None:
    assert load_scenario({**MINIMAL, "sensor": "degraded"}).sensor == SensorConfig.preset("degraded")
    sensor = load_scenario({**MINIMAL, "sensor": {"preset": "degraded", "drop_rate": 0.1, "mount": {"height_m": 1.3}}})
    assert sensor.sensor.drop_rate == 0.1 and sensor.sensor.mount.height_m == 1.3
    assert sensor.sensor.latency_s == SensorConfig.preset("degraded").latency_s
    assert sensor.sensor.mount.forward_m == SensorConfig.preset("degraded").mount.forward_m


def test_dump_round_trips() -> None:
    scenario = load_scenario(SCENARIOS[0])
    assert load_scenario(yaml.safe_load(dump_scenario(scenario))) == scenario


ROBOT = "robot: {start: {x: 0, y: 0}, goal: {x: 1, y: 0}}\n"
MALFORMED = [
    (
        ROBOT + "people:\n  - {clip: 'cmu:07_01', placement: {x: 0, y: 0}}\n"
        "  - {clip: 'cmu:07_02', placement: {x: 0, y: 0, heading_rad: abc}}\n",
        r"people\[1\]\.placement\.heading_rad: input should be a valid number.*found 'abc'",
    ),
    ("arena: {size_m: [10, 10]}\n", r"robot: field required"),
    ("arena: {wallz: false}\n" + ROBOT, r"arena\.wallz: extra inputs are not permitted"),
    (ROBOT + "sensor: blurry\n", r"sensor: .*unknown name 'blurry'"),
    (ROBOT + "sensor: {preset: perfect, rate_hz: -3}\n", r"sensor\.rate_hz: input should be greater than 0"),
    (ROBOT + "people: [{clip: walk, placement: {x: 0, y: 0}}]\n", r"people\[0\]\.clip: expected a catalog id"),
    (
        ROBOT + "people: [{clip: 'cmu:07_01', placement: {x: 0, y: 0}, on_end: explode}]\n",
        r"people\[0\]\.on_end: input should be 'hold', 'loop' or 'vanish'",
    ),
    ("robot: {start: {x: 0, y: 0}, goal: {x: 9, y: 0}}\n", r"robot\.goal \(9\.0, 0\.0\) must lie inside the walls"),
    (ROBOT + "control_rate_hz: 7\n", r"not a whole number of physics steps"),
    ("arena: {size_m: [10, -1]}\n" + ROBOT, r"arena\.size_m: .*positive"),
    ("robot: {start: {x: 0, y: 0}\n", r"line \d+: invalid YAML"),
    ("- just\n- a list\n", r"expected a mapping of scenario fields, found list"),
]


@pytest.mark.parametrize(("text", "expected"), MALFORMED)
def test_malformed_files_name_the_file_and_field(tmp_path: Path, text: str, expected: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError, match=expected) as caught:
        load_scenario(path)
    assert str(caught.value).startswith(str(path))


def test_missing_file_and_mapping_errors() -> None:
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario("/no/such/scenario.yaml")
    with pytest.raises(ScenarioError, match=r"scenario 'x': robot\.start\.x: field required"):
        load_scenario({"name": "x", "robot": {"start": {"y": 0}, "goal": {"x": 1, "y": 0}}})


def test_a_scenario_passes_through() -> None:
    scenario = load_scenario(MINIMAL)
    assert load_scenario(scenario) is scenario and isinstance(scenario, Scenario)


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_unknown_clip_id_names_the_person() -> None:
    scenario = load_scenario({**MINIMAL, "people": [{"clip": "cmu:99_99", "placement": {"x": 0, "y": 0}}]})
    with pytest.raises(ScenarioError, match=r"people\[0\]\.clip: clip 'cmu:99_99': not a catalog id"):
        People.from_scenario(scenario)


def _root_paths(scenario: Scenario) -> np.ndarray:
    """``[P, T, 2]`` every person's root over the scenario's time limit."""
    people = People.from_scenario(scenario)
    times = np.arange(0.0, scenario.time_limit_s, 0.1)
    return np.stack([people.joints_at(float(t))[:, 0, :2] for t in times], axis=1)


def _distance_to_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    along = np.clip(((points - a) @ (b - a)) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(points - (a + along[..., None] * (b - a)), axis=-1)


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
@pytest.mark.parametrize("kind", ["crossing", "head_on", "overtaking", "group", "mixed"])
def test_random_scenarios_put_people_on_the_robots_way(kind: str) -> None:
    for seed in range(3):
        scenario = random_scenario(np.random.default_rng(seed), kind, "train")
        assert scenario.people
        start = np.asarray([scenario.robot.start.x, scenario.robot.start.y])
        goal = np.asarray([scenario.robot.goal.x, scenario.robot.goal.y])
        assert 6.0 <= np.linalg.norm(goal - start) <= 9.0
        paths = _root_paths(scenario)
        assert np.all(_distance_to_segment(paths, start, goal).min(axis=1) < 0.8)
        half = np.asarray(scenario.arena.size_m) / 2
        assert np.all(np.abs(paths) < half)  # every path stays inside the walls


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_random_scenarios_are_reproducible_and_keep_splits_apart() -> None:
    first = random_scenario(np.random.default_rng(7), "mixed", "test", num_people=4)
    assert first == random_scenario(np.random.default_rng(7), "mixed", "test", num_people=4)
    assert len(first.people) == 4
    split = {e.clip_id: e.split for e in cached_catalog()}
    for name in ("train", "test"):
        for seed in range(4):
            scenario = random_scenario(np.random.default_rng(seed), "mixed", name)
            assert {split[p.clip] for p in scenario.people} == {name}


def test_random_scenario_rejects_unknown_kinds() -> None:
    with pytest.raises(ScenarioError, match="unknown kind 'parade'"):
        random_scenario(np.random.default_rng(0), "parade")  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match="unknown split 'val'"):
        random_scenario(np.random.default_rng(0), "crossing", "val")  # type: ignore[arg-type]


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_random_scenarios_load_and_place_each_person_once() -> None:
    """Clips are loaded once per process, and the people a random scenario placed to size its arena are the
    ones its scene replays: equal to people placed afresh."""
    assert load_clip_ref("cmu:07_01") is load_clip_ref("cmu:07_01")
    scenario = random_scenario(np.random.default_rng(3), "mixed", "train", num_people=4)
    people = People.from_scenario(scenario)
    again = People.from_scenario(scenario)
    assert all(a is b for a, b in zip(people.persons, again.persons, strict=True))
    for person, config in zip(people.persons, scenario.people, strict=True):
        clip = load_clip_ref(config.clip)
        fresh = ReplayedPerson(
            clip, config.placement, config.on_end, config.time_offset_s, speed_scale=config.speed_scale
        )
        np.testing.assert_array_equal(person.track, fresh.track)

"""Closed-loop episodes on real motion data: the oracle controller's safety, the tiny benchmark, reproducibility."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from uptor_sim.bench.closed_loop import (
    SCENARIOS_DIR,
    TIMING_FIELDS,
    EpisodeResult,
    Jitter,
    episode_scenario,
    load_suite,
    make_env,
    run_episode,
)
from uptor_sim.bench.report import load_results, save_results, write_outputs
from uptor_sim.bench.sweep import run_suite
from uptor_sim.cli import main
from uptor_sim.errors import ScenarioError
from uptor_sim.geometry import NAV17_RADII_M, body_capsules, person_clearance
from uptor_sim.sim.scenario import load_scenario

pytestmark = pytest.mark.data

# A CMU walker (test split) crossing the robot's line at a right angle, timed so that driving straight on collides.
PERPENDICULAR_WALKER = {
    "name": "perpendicular_walker",
    "arena": {"size_m": [10.0, 8.0]},
    "robot": {"start": {"x": -4.0, "y": 0.0}, "goal": {"x": 4.0, "y": 0.0}},
    "people": [{"clip": "cmu:08_03", "placement": {"x": 0.5, "y": 2.5, "heading_rad": -1.5708}, "time_offset_s": 3.4}],
    "sensor": "kinect-metrabs",
    "time_limit_s": 15.0,
}
METRICS = (
    "min_clearance_m",
    "intrusion_time_s",
    "time_to_goal_s",
    "path_length_m",
    "mean_abs_jerk_mps3",
    "ade_tr_m",
    "mpjpe_global_m",
    "controller_ms_mean",
    "controller_ms_p95",
    "predict_ms_mean",
)


def _straight_drive_clearance(scenario_spec: dict) -> float:
    """Smallest true clearance when the robot drives straight at full speed, ignoring everyone."""
    env = make_env(load_scenario(scenario_spec), 2.0)
    env.reset(seed=0)
    nearest, done = math.inf, False
    while not done:
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        nearest = min(nearest, float(info["min_clearance_m"]))
        done = terminated or truncated
    env.close()
    return nearest


def test_oracle_passes_a_standing_person_and_a_perpendicular_walker(data_root: Path) -> None:
    assert _straight_drive_clearance(PERPENDICULAR_WALKER) < 0.05  # the walker really is in the way
    walker = run_episode(load_scenario(PERPENDICULAR_WALKER), "oracle", seed=0)
    standing = run_episode("standing_person", "oracle", seed=0)
    for result in (walker, standing):
        assert result.success and not result.collision, result
        assert result.min_clearance_m > 0.3, result
    assert standing.path_length_m > 7.0 - 0.3 + 0.2  # a detour: the straight way is 7 m less the 0.3 m tolerance


def test_benchmark_clearance_is_exact_and_never_above_the_env_bound(data_root: Path) -> None:
    env = make_env(load_scenario(SCENARIOS_DIR / "crossing.yaml"), 2.0)
    _, info = env.reset(seed=0)
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(np.array([0.6, 0.1], dtype=np.float32))
        capsules = body_capsules(info["people_keypoints"], NAV17_RADII_M, present=info["people_active"])
        exact = person_clearance(info["robot_pose"][:2], 0.35, capsules, height_range_m=(0.0, 0.35))
        # the env measures to the robot's capsule (taller than its cylinder), so it is never larger
        env_bound = np.asarray(info["clearance_m"])
        assert np.all(exact >= env_bound - 1e-6)
        assert np.all(exact - env_bound < 0.2)
        if terminated or truncated:
            break
    env.close()


def test_tiny_benchmark_gives_every_metric_and_a_report_from_its_records(data_root: Path, tmp_path: Path) -> None:
    predictors, drops = ["none", "oracle"], [0.0, 0.5]
    first = run_suite("tiny", predictors, drops, seeds=1, workers=1, out_dir=tmp_path / "sweep", progress=False)
    suite = load_suite("tiny")
    assert len(first) == len(suite.scenarios) * len(predictors) * len(drops)
    for result in first:
        record = result.to_dict()
        for key in METRICS:
            if key == "time_to_goal_s" and not result.success:
                continue
            assert record[key] is not None and math.isfinite(record[key]), (result.scenario, result.predictor, key)
        assert result.forecasts > 0 and result.steps > 0
    assert {r.predictor for r in first} == set(predictors)
    assert all(r.ade_tr_m < 1e-5 and r.mpjpe_global_m < 1e-5 for r in first if r.predictor == "oracle")
    assert all(r.ade_tr_m > 0.0 for r in first if r.predictor == "none")

    def stripped(results: list[EpisodeResult]) -> list[dict]:
        return [{k: v for k, v in r.to_dict().items() if k not in TIMING_FIELDS} for r in results]  # NaN: None

    results_json = save_results(first, tmp_path / "results.json", {"suite": "tiny"})
    loaded, meta = load_results(results_json)
    assert stripped(loaded) == stripped(first) and meta == {"suite": "tiny"}
    assert all("seed" in record for record in json.loads(results_json.read_text())["episodes"])
    summary = write_outputs(first, tmp_path, {"suite": "tiny"}, reference="none")
    track = summary["tracks"][0]
    assert [(row["predictor"], row["drop_rate"]) for row in track["rows"]] == [
        (p, d) for p in predictors for d in [*drops, "all"]
    ]
    assert [row["name"] for row in track["paired"]] == ["oracle"] and track["paired"][0]["pairs"] == 4
    text = (tmp_path / "report.md").read_text()
    assert "clearance.png" in text and "| none | 0.5 | 2 |" in text and "MET" not in text
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert set(on_disk["tracks"][0]["rows"][0]["collision_rate"]) == {"mean", "ci95", "n", "clusters"}
    assert (tmp_path / "clearance.png").stat().st_size > 0 and (tmp_path / "rates_vs_drop_rate.png").exists()


def test_seed_jitter_and_drop_rate_make_the_episode_scenario(data_root: Path) -> None:
    base = load_scenario(SCENARIOS_DIR / "crossing.yaml")
    jitter = Jitter(time_offset_s=0.5, position_m=0.2, heading_rad=0.1)
    one, same, other = (episode_scenario(base, seed, 0.3, jitter) for seed in (1, 1, 2))
    assert one == same and one != other
    assert one.sensor.drop_rate == 0.3 and one.sensor.mean_burst_frames == base.sensor.mean_burst_frames
    for person, original in zip(one.people, base.people, strict=True):
        assert abs(person.time_offset_s - original.time_offset_s) <= 0.5
        assert abs(person.placement.x - original.placement.x) <= 0.2
    assert episode_scenario(base, 5) == base
    with pytest.raises(ScenarioError, match="drop_rate"):
        episode_scenario(base, 0, 0.9)  # beyond what the sensor's burst length allows


class _Steps:
    """A recorder that keeps what run_episode hands it."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def begin(self, scenario: object) -> None:
        self.calls.append(("begin", scenario))

    def record(self, step: int, observation: dict, info: dict, plan: object) -> None:
        self.calls.append(("record", step, plan is None))

    def end(self, result: object) -> None:
        self.calls.append(("end", result))


def test_episode_records_its_sensor_planner_and_social_metrics_and_feeds_a_recorder(data_root: Path) -> None:
    recorder = _Steps()
    result = run_episode("standing_person", "oracle", 1, sensor="ring-360", time_limit_s=12.0, recorder=recorder)
    assert (result.sensor, result.planner) == ("ring-360", "sampling")
    assert run_episode("standing_person", "none", 1, time_limit_s=1.0).sensor == "scenario"
    (begin, scenario), *steps, (end, last) = recorder.calls
    assert begin == "begin" and scenario.sensor.fov_deg == 360.0 and end == "end" and last is result
    assert steps == [("record", k, k == result.steps) for k in range(result.steps + 1)]
    assert result.success and result.collision_fault == "none" and math.isnan(result.contact_speed_mps)
    assert result.shortest_path_m == pytest.approx(7.0 - 0.3, abs=0.15)  # the straight way, less the tolerance
    assert 0.0 < result.spl <= 1.0 and result.spl == pytest.approx(result.shortest_path_m / result.path_length_m)
    near = result.time_within_0_5m_robot_s + result.time_within_0_5m_person_s
    assert near == pytest.approx(result.intrusion_time_s)
    assert result.time_within_1_2m_robot_s + result.time_within_1_2m_person_s >= near
    assert result.min_ttc_s > 0.0 and result.path_irregularity_rad_per_m >= 0.0
    record = result.to_dict()
    assert EpisodeResult.from_dict(record).to_dict() == record


def test_every_suite_scenario_loads_and_unknown_suites_are_refused(data_root: Path) -> None:
    for name in ("standard", "tiny"):
        for entry in load_suite(name).scenarios:
            scenario = load_scenario(entry.scenario)
            assert scenario.people, entry.scenario
    with pytest.raises(ScenarioError, match="no suite named 'nope'"):
        load_suite("nope")


def test_run_command_writes_the_episode(data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["run", "standing_person", "--predictor", "constant_velocity", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "episode.json").read_text())
    assert record["predictor"] == "constant_velocity" and record["scenario"] == "standing_person"
    assert "min_clearance_m" in capsys.readouterr().out

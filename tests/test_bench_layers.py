"""The env and data benchmarks live in uptor_sim.bench and run through the thin CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uptor_sim.bench.env import bench_scenario, mean_interval, median_interval, toward_goal, vector_backends
from uptor_sim.cli import main
from uptor_sim.sim.scenario import load_scenario


def test_bench_scenarios_are_valid_and_the_policy_heads_for_the_goal() -> None:
    for people in (1, 5, 10):
        assert len(load_scenario(bench_scenario(people)).people) == people
    ahead = toward_goal({"goal": [4.0, 0.0]})
    behind_left = toward_goal({"goal": [-1.0, 1.0]})
    assert ahead[0] == pytest.approx(0.6) and ahead[1] == 0.0
    assert behind_left[0] == 0.0 and behind_left[1] == 1.0


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_bench_env_writes_its_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "env", "--steps", "10", "--warmup", "1", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "bench_env.json").read_text())
    assert [r["people"] for r in report["results"]] == [1, 5, 10]
    assert all(r["steps"] == 10 and r["steps_per_s"] > 0 for r in report["results"])
    random = report["random"]
    assert random["steps"] == 10 and random["cold_reset_ms"] > 0
    low, high = random["steps_per_s_with_resets"]["ci95"]
    assert random["steps_per_s_with_resets"]["n"] == 5 and low <= random["steps_per_s_with_resets"]["mean"] <= high
    assert set(random["vector_steps_per_s"]) == set(vector_backends())
    assert all(rates["1"] > 0 and rates["2"] > 0 for rates in random["vector_steps_per_s"].values())
    out = capsys.readouterr().out
    assert "steps/s with resets, one process" in out and "gymnasium-async steps/s" in out


def test_intervals_of_repeated_timings() -> None:
    summary = mean_interval([10.0, 12.0, 11.0])
    assert summary["mean"] == pytest.approx(11.0) and summary["n"] == 3
    assert summary["ci95"] == pytest.approx([11.0 - 4.303 / np.sqrt(3), 11.0 + 4.303 / np.sqrt(3)])
    assert mean_interval([5.0])["ci95"] == [None, None]
    median = median_interval([1.0, 2.0, 3.0, 100.0])
    assert median["median"] == 2.5 and 1.0 <= median["ci95"][0] <= 2.5 <= median["ci95"][1] <= 100.0

"""The env and data benchmarks live in uptor_sim.bench and run through the thin CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uptor_sim.bench.env import bench_scenario, toward_goal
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
    assert main(["bench", "env", "--steps", "5", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "bench_env.json").read_text())
    assert [r["people"] for r in report["results"]] == [1, 5, 10]
    assert all(r["steps"] == 5 and r["steps_per_s"] > 0 for r in report["results"])
    assert report["random"]["steps"] == 5 and report["random"]["vector_steps_per_s"] > 0
    assert "steps/s" in capsys.readouterr().out

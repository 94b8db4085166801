"""train-planner end to end: a tiny PPO run in two processes writes its policy, card, logs and curve, resumes,
and is scored by the closed-loop benchmark beside the built-in planners.

The test trains 256 steps; ``docs/planners.md`` has the 4096-step command of the issue and its timings (17 s of
training on the 2-core machine at a load of 2.5, over 3 minutes under a load of 10).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uptor_sim.cli import main
from uptor_sim.control.policy import load_policy, read_metadata
from uptor_sim.errors import UptorSimError
from uptor_sim.rl.train import TrainConfig, make_train_env, train_planner

pytestmark = [pytest.mark.data, pytest.mark.slow]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The short run a fresh clone trains: 4096 steps in 2 env processes."""
    out = tmp_path_factory.mktemp("planner") / "ppo-tiny"
    code = main(
        ["train-planner", "--timesteps", "4096", "--envs", "2", "--out", str(out), "--seed", "3",
         "--joints", "pelvis,head", "--people", "2", "--frames", "2",
         "--eval-every", "2048", "--eval-episodes", "1", "--checkpoint-every", "2048"]
    )  # fmt: skip
    assert code == 0
    return out


def test_a_run_writes_policy_card_logs_checkpoints_and_curve(trained: Path) -> None:
    metadata = read_metadata(trained / "policy.zip")
    assert metadata["algo"] == "ppo" and metadata["timesteps"] == 4096 and metadata["seed"] == 3
    assert metadata["encoder"]["joints"] == ["pelvis", "head"] and metadata["encoder"]["forecast"] is None
    assert "train-planner --algo ppo --timesteps 4096 --envs 2" in metadata["command"]
    card = (trained / "card.md").read_text()
    assert "Env steps: 4096 of 4096" in card and "learning_curve.png" in card
    assert f"- Code: commit {metadata['commit']}; data: the locomotion clips of the catalog's train split" in card
    assert (trained / "learning_curve.png").stat().st_size > 1000
    rows = (trained / "eval.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,wall_s,episodes,goal_rate") and [r.split(",")[0] for r in rows[1:]] == [
        "2048",
        "4096",
    ]
    assert (trained / "logs" / "from-0" / "progress.csv").is_file()
    assert sorted(p.name for p in (trained / "checkpoints").glob("*.zip")) == ["step-2048.zip", "step-4096.zip"]
    assert load_policy(trained / "checkpoints" / "step-2048.zip").metadata["timesteps"] == 2048


def test_resume_continues_from_the_latest_checkpoint_with_the_same_settings(trained: Path) -> None:
    stored = TrainConfig.model_validate(json.loads((trained / "train_config.json").read_text()))
    with pytest.raises(UptorSimError, match="holds a training run already"):
        train_planner(stored, trained, progress=False)
    with pytest.raises(UptorSimError, match="different settings \\(seed\\)"):
        train_planner(stored.model_copy(update={"seed": 4}), trained, resume=True, progress=False)
    policy = train_planner(stored.model_copy(update={"timesteps": 5120}), trained, resume=True, progress=False)
    assert read_metadata(policy)["timesteps"] == 5120
    assert (trained / "logs" / "from-4096" / "progress.csv").is_file()
    assert (trained / "eval.csv").read_text().splitlines()[-1].startswith("5120,")


def test_the_benchmark_scores_a_trained_policy_beside_the_built_in_planners(trained: Path, tmp_path: Path) -> None:
    out = tmp_path / "bench"
    code = main(
        ["bench", "closed-loop", "--suite", "tiny", "--planners", f"straight,tiny={trained / 'policy.zip'}",
         "--predictors", "none", "--sensors", "scenario", "--drop-rates", "0", "--seeds", "1", "--workers", "1",
         "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    records = [json.loads(line)["record"] for line in (out / "results.jsonl").read_text().splitlines()]
    assert sorted(r["planner"] for r in records) == ["straight", "straight", "tiny", "tiny"]
    assert "planner `tiny`" in (out / "report.md").read_text()


def test_bad_settings_fail_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train-planner", "--joints", "pelvis,tail", "--out", str(tmp_path / "x")]) == 2
    assert "unknown nav17 joints" in capsys.readouterr().err
    assert main(["train-planner", "--forecast", "no_such_predictor", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


@pytest.mark.parametrize(("forecast", "future_steps"), [("none", 0), ("constant_velocity", 0), ("oracle", 20)])
def test_training_envs_carry_the_true_future_only_for_an_oracle_forecast(forecast: str, future_steps: int) -> None:
    _, info = make_train_env(TrainConfig(forecast=forecast)).reset(seed=0)
    assert info["people_future"].shape[1] == future_steps

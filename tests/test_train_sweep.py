"""``uptor-sim sweep train``: every run of a sweep file trained as a task, streamed to results.jsonl, resumable."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uptor_sim.bench.records import RESULTS_JSONL, read_records
from uptor_sim.bench.train_sweep import load_train_sweep
from uptor_sim.cli import main
from uptor_sim.errors import ConfigError
from uptor_sim.forecast.predictor import load_checkpoint


@pytest.mark.data
def test_a_training_sweep_trains_every_run_once_and_resumes(
    data_root: Path, train_sweep_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["sweep", "train", str(train_sweep_file), "--out", str(out)]) == 0
    rows = read_records(out / RESULTS_JSONL)
    assert [row["key"] for row in rows] == ["seed0", "seed1"]
    assert [row["settings"]["seed"] for row in rows] == [0, 1] and rows[0]["settings"]["sources"] == ["cmu"]
    best = load_checkpoint(out / "runs" / "seed1" / "best.pt")
    assert best.meta["settings"]["seed"] == 1 and all(c.startswith("cmu:") for c in best.meta["train_clips"])
    log = [json.loads(line) for line in (out / "runs" / "seed0" / "log.jsonl").read_text().splitlines()]
    assert [record["steps"] for record in log] == [2]
    assert rows[0]["record"]["best_val_score"] != rows[1]["record"]["best_val_score"]  # the seeds differ
    assert "| seed0 | 1 | 0 |" in capsys.readouterr().out

    assert main(["sweep", "train", str(train_sweep_file), "--out", str(out)]) == 2  # records there: not replaced
    assert "--resume" in capsys.readouterr().err
    assert main(["sweep", "train", str(train_sweep_file), "--out", str(out), "--resume"]) == 0
    assert len(read_records(out / RESULTS_JSONL)) == 2  # nothing trained again
    summary = json.loads((out / "results.json").read_text())
    assert [run["name"] for run in summary["runs"]] == ["seed0", "seed1"]


def test_a_sweep_file_is_checked_before_any_work(tmp_path: Path) -> None:
    path = tmp_path / "sweep.yaml"
    path.write_text("base: {epochs: 1, learning_rate: 0.1}\n")
    with pytest.raises(ConfigError, match="learning_rate"):
        load_train_sweep(path, tmp_path / "out")
    path.write_text("base: {epochs: 1}\ngrid: {seed: 3}\n")
    with pytest.raises(ConfigError, match="non-empty lists"):
        load_train_sweep(path, tmp_path / "out")
    path.write_text("grid: {seed: [0, 1], lr: [0.001, 0.0005]}\n")
    runs = load_train_sweep(path, tmp_path / "out")
    assert [run.name for run in runs] == ["seed0-lr0.001", "seed0-lr0.0005", "seed1-lr0.001", "seed1-lr0.0005"]
    assert runs[3].config.lr == 0.0005 and runs[3].out_dir == str(tmp_path / "out" / "runs" / "seed1-lr0.0005")

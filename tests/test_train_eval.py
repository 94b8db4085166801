"""A few training steps on real clips, resume, and ``uptor-sim evaluate`` on real test files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from uptor_sim.cli import main
from uptor_sim.errors import ConfigError
from uptor_sim.forecast.dataset import load_phased
from uptor_sim.forecast.predictor import load_checkpoint
from uptor_sim.forecast.train import TrainSettings, train

pytestmark = pytest.mark.data

TRAIN_IDS = ("cmu:07_01", "bandai:dataset-2_walk_active_001")
VAL_IDS = ("bandai:dataset-1_walk_sad_002",)


@pytest.fixture(scope="module")
def trained(data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    from uptor_sim.motion.sources import catalog

    entries = {e.clip_id: e for e in catalog("all", locomotion_only=True, root=data_root)}
    train_clips = load_phased([entries[i] for i in TRAIN_IDS], "nav-2s")
    val_clips = load_phased([entries[i] for i in VAL_IDS], "nav-2s")
    out = tmp_path_factory.mktemp("run")
    settings = TrainSettings(epochs=2, batch_size=8, max_steps_per_epoch=2, warmup_steps=1, seed=1)
    first = train(settings, out, progress=False, train_clips=train_clips, val_clips=val_clips)
    assert [r["epoch"] for r in first.log] == [0, 1]
    resumed = train(
        TrainSettings(**{**settings.__dict__, "epochs": 3}),
        out,
        resume=True,
        progress=False,
        train_clips=train_clips,
        val_clips=val_clips,
    )
    return out, resumed.log


def test_a_batch_larger_than_the_training_windows_is_refused(data_root: Path, tmp_path: Path) -> None:
    from uptor_sim.motion.sources import catalog

    entries = {e.clip_id: e for e in catalog("all", locomotion_only=True, root=data_root)}
    train_clips = load_phased([entries[i] for i in TRAIN_IDS], "nav-2s")
    val_clips = load_phased([entries[VAL_IDS[0]]], "nav-2s")
    settings = TrainSettings(epochs=1, batch_size=100_000, warmup_steps=1, seed=1)
    with pytest.raises(ConfigError, match=r"batch_size: 100000 is more than the [0-9]+ training windows"):
        train(settings, tmp_path / "run", progress=False, train_clips=train_clips, val_clips=val_clips)
    assert not (tmp_path / "run" / "last.pt").exists()


def test_training_writes_resumable_checkpoints(trained: tuple[Path, list[dict]]) -> None:
    out, log = trained
    assert [r["epoch"] for r in log] == [0, 1, 2] and all(r["steps"] == 2 for r in log)
    assert len((out / "log.jsonl").read_text().splitlines()) == 3
    best = load_checkpoint(out / "best.pt", expected_protocol="nav-2s", expected_skeleton="nav17")
    assert best.train_state is None and best.meta["train_clips"] == sorted(TRAIN_IDS)
    payload = torch.load(out / "best.pt", map_location="cpu", weights_only=True)
    assert payload["training"] == {"train_clips": sorted(TRAIN_IDS), "val_clips": sorted(VAL_IDS)}
    calibration = best.meta["spread_calibration"]  # factors on the spread head, fitted on validation windows
    assert set(calibration) == {"0.5", "0.9"} and len(calibration["0.9"]) == 20
    assert all(0 < a < b for a, b in zip(calibration["0.5"], calibration["0.9"], strict=True))
    last = load_checkpoint(out / "last.pt")
    assert last.train_state is not None and last.train_state["epoch"] == 2
    assert np.isfinite([r["val_score"] for r in log]).all()


def test_evaluate_command_on_real_files(
    trained: tuple[Path, list[dict]], data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = trained
    files = [data_root / "cmu/bvh/09/09_12.bvh", data_root / "cmu/bvh/05/05_01.bvh"]
    args = ["evaluate", "--checkpoint", str(out / "best.pt"), "--protocol", "nav-2s", "--clips", *map(str, files)]
    predictors = f"uptor,uptor_interp,constant_velocity,zero_velocity,uptor_last={out / 'last.pt'}"
    code = main([*args, "--predictors", predictors, "--drop-rate", "0.3", "--stride", "5", "--out", str(tmp_path)])
    assert code == 0
    text = capsys.readouterr().out
    assert "ratios to the baselines" in text and "robustness" in text and "mpjpe_global" in text
    assert "target" not in text and "met" not in text.split()  # measured ratios, no pass/fail
    assert "inside the predicted 50 % and 90 % regions" in text
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics["results"]) == {"clean", "drop_0.3"}
    overall = metrics["results"]["drop_0.3"]["uptor"]["by_activity"]["overall"]
    assert set(overall) == {"1.0s", "2.0s"} and overall["2.0s"]["ade_tr"] > 0
    assert len(metrics["results"]["clean"]["zero_velocity"]["per_step"]["tr"]) == 20
    saved = np.load(tmp_path / "predictions.npz")
    windows = metrics["windows"]
    assert saved["observed"].shape == (windows, 10, 17, 3) and saved["future"].shape == (windows, 20, 17, 3)
    assert (
        saved["observed_valid"].shape == (windows, 10) and (~saved["observed_valid"]).sum(1).tolist() == [3] * windows
    )
    for name in ("uptor", "uptor_interp", "constant_velocity", "zero_velocity", "uptor_last"):
        assert saved[f"pred_{name}"].shape == (windows, 20, 17, 3)
        radius = saved[f"radius90_{name}"]
        assert radius.shape == (windows, 20, 17) and radius.min() > 0 and np.all(radius >= saved[f"radius50_{name}"])
        coverage = metrics["results"]["clean"][name]["coverage"]
        assert len(coverage["0.9"]) == 20 and all(0.0 <= c <= 1.0 for c in coverage["0.5"] + coverage["0.9"])
    assert metrics["ratios"]["uptor"]["ade_tr/constant_velocity@2.0s"] > 0
    assert set(metrics["results"]["clean"]["uptor"]["by_source"]) == {"cmu"}  # errors per data source too
    assert list(saved["joint_names"][:2]) == ["pelvis", "r_hip"] and saved["window_clip"].shape == (windows,)
    # The motion transformation makes UPTor's errors the same for moved inputs (Table 3 rows agree).
    rob = metrics["robustness"]
    assert rob["both"]["uptor"]["ade_tr"] == pytest.approx(rob["original"]["uptor"]["ade_tr"], rel=1e-3)


def test_evaluate_a_single_predictor(
    trained: tuple[Path, list[dict]], data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = trained
    files = [str(data_root / "cmu/bvh/05/05_01.bvh")]
    args = ["evaluate", "--checkpoint", str(out / "best.pt"), "--clips", *files, "--predictors", "uptor"]
    assert main([*args, "--stride", "10", "--no-robustness"]) == 0
    text = capsys.readouterr().out
    assert "ratios to the baselines" not in text and "uptor" in text  # nothing to compare with, no crash


def test_evaluate_leaves_out_clips_the_checkpoint_trained_on(
    trained: tuple[Path, list[dict]], data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = trained
    files = [str(data_root / "cmu/bvh/07/07_01.bvh"), str(data_root / "cmu/bvh/05/05_01.bvh")]
    args = ["evaluate", "--checkpoint", str(out / "best.pt"), "--clips", *files, "--stride", "10", "--no-robustness"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    assert "1 clips left out (trained on)" in capsys.readouterr().out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["clips"] == ["cmu:05_01"] and metrics["excluded_trained_clips"] == 1


def test_evaluation_clips_of_the_splits_and_folds(data_root: Path) -> None:
    from uptor_sim.forecast.evaluate import evaluation_clips
    from uptor_sim.forecast.protocols import get_protocol
    from uptor_sim.motion.sources import split_of

    protocol = get_protocol("cmu-paper")
    people = {c.clip_id[4:6] for c in evaluation_clips(protocol, "subjects")}
    assert people == {"02", "05", "08"}
    assert {c.clip_id[4:6] for c in evaluation_clips(protocol, "subjects", fold=2)} == {"07"}
    trials = evaluation_clips(protocol, "trials")
    assert trials and all(split_of(c.clip_id, "trials") == "test" == c.split for c in trials)
    assert {split_of(c.clip_id) for c in trials} == {"train"}  # new trials of people seen in training

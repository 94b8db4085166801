"""Checkpoints with wrong field types or non-finite weights, and non-finite forecasts, raise CheckpointError."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from uptor_sim.errors import CheckpointError
from uptor_sim.forecast.predictor import History, UPTorPredictor, load_checkpoint, load_predictor, save_checkpoint
from uptor_sim.forecast.uptor import UPTor, UPTorConfig
from uptor_sim.skeletons import get_skeleton

TINY = UPTorConfig(
    joint_dim=4, num_heads=2, num_encoder_layers=1, num_decoder_layers=1, ff_dim=16, gat_heads=2, dropout=0.0
)


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "good.pt"
    return save_checkpoint(path, UPTor(TINY, get_skeleton("nav17")), TINY, "nav-2s", "nav17")


def _variant(good: Path, tmp_path: Path, **fields: object) -> Path:
    payload = torch.load(good, weights_only=True)
    payload.update(fields)
    path = tmp_path / "variant.pt"
    torch.save(payload, path)
    return path


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("state_dict", [1, 2, 3], "a dict of parameter names to tensors"),
        ("state_dict", {"output.weight": [0.0]}, "a dict of parameter names to tensors"),
        ("joint_names", 17, "a list of joint names"),
        ("joint_names", [1, 2], "a list of joint names"),
        ("config", "compact", "a dict of model settings"),
        ("skeleton", 17, "a skeleton name"),
        ("protocol", None, "a protocol name"),
        ("motion_transform", "yes", "true or false"),
        ("meta", [], "a dict"),
    ],
)
def test_wrong_field_types_name_the_field(good: Path, tmp_path: Path, field: str, value: object, expected: str) -> None:
    path = _variant(good, tmp_path, **{field: value})
    with pytest.raises(CheckpointError, match=f"field '{field}': expected {expected}"):
        load_checkpoint(path)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused(good: Path, tmp_path: Path, bad: float) -> None:
    state = torch.load(good, weights_only=True)["state_dict"]
    name = next(k for k, v in state.items() if v.is_floating_point())
    state[name] = state[name].clone().fill_(bad)
    with pytest.raises(CheckpointError, match=f"weights '{name}' are not finite"):
        load_predictor(_variant(good, tmp_path, state_dict=state))


def test_a_non_finite_forecast_is_refused(good: Path) -> None:
    predictor = UPTorPredictor(load_checkpoint(good))
    with torch.no_grad():  # weights gone bad after loading: only the forecast check can catch it
        for parameter in predictor.model.parameters():
            parameter.fill_(float("nan"))
    times = 5.0 + np.arange(10) / 10.0
    history = History(
        keypoints=np.random.default_rng(0).normal(size=(1, 10, 17, 3)).astype(np.float32),
        timestamps=times[None],
        valid=np.ones((1, 10), dtype=bool),
    )
    with pytest.raises(CheckpointError, match="forecast is not finite"):
        predictor.predict(history, 2.0)


@pytest.mark.data
def test_the_cli_reports_a_nan_checkpoint_in_one_line(good: Path, tmp_path: Path, data_root: Path, capsys) -> None:
    from uptor_sim.cli import main

    state = {
        k: v.clone().fill_(float("nan")) if v.is_floating_point() else v
        for k, v in torch.load(good)["state_dict"].items()
    }
    path = _variant(good, tmp_path, state_dict=state)
    clip = data_root / "cmu" / "bvh" / "09" / "09_12.bvh"
    argv = ["evaluate", "--checkpoint", str(path), "--clips", str(clip), "--predictors", "uptor", "--stride", "50"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "are not finite" in err

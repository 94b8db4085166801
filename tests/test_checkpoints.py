"""The shipped checkpoints: they load, stay small, carry a calibrated spread and trained on training clips only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from uptor_sim.forecast.predictor import load_checkpoint
from uptor_sim.motion.sources import split_of

FOLDER = Path(__file__).resolve().parents[1] / "assets" / "checkpoints"
SHIPPED = {
    "uptor_nav2s_compact.pt": ("nav-2s", "nav17"),
    "uptor_cmupaper_compact.pt": ("cmu-paper", "nav17"),
    "uptor_cmupaper31_compact.pt": ("cmu-paper31", "cmu31"),
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_checkpoint_is_small_calibrated_and_trained_on_train_clips(name: str) -> None:
    path = FOLDER / name
    protocol, skeleton = SHIPPED[name]
    assert path.stat().st_size < 20e6
    checkpoint = load_checkpoint(path, expected_protocol=protocol, expected_skeleton=skeleton)
    assert checkpoint.config.spread_head and checkpoint.config.velocity_base
    calibration = checkpoint.meta["spread_calibration"]
    steps = checkpoint.protocol.predicted
    assert len(calibration["0.9"]) == steps and np.all(np.asarray(calibration["0.9"]) > calibration["0.5"])
    payload = torch.load(path, map_location="cpu", weights_only=True)
    train = payload["training"]["train_clips"]
    assert train == sorted(train) == checkpoint.meta["train_clips"] and train
    assert {split_of(c, "subjects") for c in train} == {"train"} == {split_of(c, "trials") for c in train}
    assert {split_of(c, "subjects") for c in payload["training"]["val_clips"]} == {"val"}

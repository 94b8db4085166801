"""The predictor interface: History validation, baselines, UPTor from checkpoints, gaps, empty histories."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from uptor_sim.errors import CheckpointError, DataFormatError
from uptor_sim.forecast.predictor import (
    DEFAULT_CHECKPOINT,
    ConstantVelocityPredictor,
    Forecast,
    History,
    Predictor,
    UPTorPredictor,
    ZeroVelocityPredictor,
    history_to_grid,
    interpolate_gaps,
    load_checkpoint,
    load_predictor,
    save_checkpoint,
)
from uptor_sim.forecast.protocols import get_protocol
from uptor_sim.forecast.uptor import UPTor, UPTorConfig
from uptor_sim.motion.clip import yaw_matrix
from uptor_sim.skeletons import get_skeleton

NAV17 = get_skeleton("nav17")
TINY = UPTorConfig(
    joint_dim=4, num_heads=2, num_encoder_layers=1, num_decoder_layers=1, ff_dim=16, gat_heads=2, dropout=0.0
)


def _history(people: int = 3, frames: int = 10, rate_hz: float = 10.0, seed: int = 0) -> History:
    """People walking straight at different speeds and headings, a pose with some noise."""
    rng = np.random.default_rng(seed)
    times = 100.0 + np.arange(frames) / rate_hz
    heading = rng.uniform(-np.pi, np.pi, people)
    velocity = 1.3 * np.stack([np.cos(heading), np.sin(heading), np.zeros(people)], 1)
    pose = rng.normal(scale=0.3, size=(people, 1, 17, 3)) + np.array([0.0, 0.0, 1.0])
    keypoints = pose + velocity[:, None, None] * (times - times[0])[None, :, None, None]
    return History(
        keypoints=keypoints.astype(np.float32),
        timestamps=np.broadcast_to(times, (people, frames)).copy(),
        valid=np.ones((people, frames), dtype=bool),
    )


@pytest.fixture(scope="module")
def checkpoint_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = UPTor(TINY, NAV17)
    torch.nn.init.normal_(model.output.weight, std=0.05)  # a non-trivial forecast (the init is zero velocity)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    return save_checkpoint(path, model, TINY, "nav-2s", "nav17", {"note": "test"})


def test_history_validates_shapes_dtypes_and_values() -> None:
    good = _history()
    with pytest.raises(DataFormatError, match="'keypoints'"):
        History(good.keypoints[..., :2], good.timestamps, good.valid)
    with pytest.raises(DataFormatError, match="'keypoints'"):
        History(good.keypoints.astype(np.int32), good.timestamps, good.valid)
    with pytest.raises(DataFormatError, match="'timestamps'"):
        History(good.keypoints, good.timestamps.astype(np.float32), good.valid)
    with pytest.raises(DataFormatError, match="strictly increasing"):
        History(good.keypoints, good.timestamps[:, ::-1].copy(), good.valid)
    with pytest.raises(DataFormatError, match="'valid'"):
        History(good.keypoints, good.timestamps, good.valid.astype(np.int8))
    nan = good.keypoints.copy()
    nan[0, 0, 0, 0] = np.nan
    with pytest.raises(DataFormatError, match="non-finite"):
        History(nan, good.timestamps, good.valid)
    per_joint = History(good.keypoints, good.timestamps, np.ones(good.keypoints.shape[:3], dtype=bool))
    assert per_joint.frame_valid.shape == (3, 10)


def test_baseline_predictors_start_at_the_latest_timestamp() -> None:
    history = _history()
    for predictor in (load_predictor("zero_velocity"), load_predictor("constant_velocity")):
        assert isinstance(predictor, Predictor)
        forecast = predictor.predict(history, horizon_s=2.0)
        assert forecast.keypoints.shape == (3, 20, 17, 3) and forecast.keypoints.dtype == np.float32
        np.testing.assert_allclose(forecast.timestamps, history.now_s[:, None] + np.arange(1, 21) / 10.0)
    cv = ConstantVelocityPredictor().predict(history, 1.0)
    expected = (
        history.keypoints[:, -1:]
        + (history.keypoints[:, -1:] - history.keypoints[:, -2:-1]) * np.arange(1, 11)[None, :, None, None]
    )
    np.testing.assert_allclose(cv.keypoints, expected, atol=1e-4)
    assert ZeroVelocityPredictor(rate_hz=5.0).predict(history, 1.0).timestamps.shape == (3, 5)


def test_history_to_grid_reads_any_rate() -> None:
    protocol = get_protocol("nav-2s")
    fast = _history(frames=40, rate_hz=30.0)  # 30 Hz: every third frame is on the 10 Hz grid
    keypoints, valid, times = history_to_grid(fast, protocol)
    assert valid.all()
    np.testing.assert_array_equal(keypoints, fast.keypoints[:, 40 - 1 - 3 * np.arange(9, -1, -1)])
    np.testing.assert_allclose(times[:, -1], fast.now_s)
    slow = _history(frames=6, rate_hz=5.0)  # 5 Hz: every other slot has no frame
    _, valid, _ = history_to_grid(slow, protocol)
    np.testing.assert_array_equal(valid[0].all(axis=1), np.arange(10) % 2 == 1)  # per joint: [N, T_in, J]


def test_interpolate_gaps_recovers_linear_motion() -> None:
    times = np.array([[0.0, 0.1, 0.25, 0.3, 0.5]])
    values = (times[..., None] * [2.0, -1.0, 0.5]).astype(np.float32)
    valid = np.array([[False, True, False, True, False]])
    filled = interpolate_gaps(values * valid[..., None], valid, times)
    np.testing.assert_allclose(filled[0, 1:4], values[0, 1:4], atol=1e-6)
    np.testing.assert_allclose(filled[0, 0], values[0, 0], atol=1e-6)  # extrapolated before the first valid frame
    np.testing.assert_allclose(filled[0, 4], values[0, 4], atol=1e-6)  # extrapolated after the last


def test_uptor_predictor_batched_gappy_and_empty(checkpoint_path: Path) -> None:
    predictor = load_predictor(checkpoint_path)
    assert isinstance(predictor, UPTorPredictor)
    history = _history(people=4)
    valid = history.valid.copy()
    valid[1, [2, 3, 7, 9]] = False  # gaps, the last frame among them
    valid[2] = False  # nothing seen at all
    gappy = History(history.keypoints * valid[..., None, None], history.timestamps, valid)
    forecast = predictor.predict(gappy, horizon_s=2.0)
    assert forecast.keypoints.shape == (4, 20, 17, 3) and np.all(np.isfinite(forecast.keypoints))
    np.testing.assert_array_equal(forecast.defined, [True, True, False, True])
    assert np.all(forecast.keypoints[2] == 0.0)
    np.testing.assert_allclose(forecast.timestamps[1], gappy.now_s[1] + np.arange(1, 21) / 10.0)
    alone = predictor.predict(History(gappy.keypoints[3:], gappy.timestamps[3:], gappy.valid[3:]), 2.0)
    np.testing.assert_allclose(alone.keypoints[0], forecast.keypoints[3], atol=1e-5)  # batching changes nothing
    interp = load_predictor(checkpoint_path, gap_mode="interpolate").predict(gappy, 2.0)
    assert np.all(np.isfinite(interp.keypoints)) and not np.allclose(interp.keypoints[1], forecast.keypoints[1])
    with pytest.raises(ValueError, match="exceeds"):
        predictor.predict(history, horizon_s=3.0)


def test_uptor_predictor_is_invariant_to_rigid_motion(checkpoint_path: Path) -> None:
    predictor = load_predictor(checkpoint_path)
    history = _history(people=2, seed=4)
    base = predictor.predict(history, 2.0).keypoints
    rot = yaw_matrix(1.1).astype(np.float32)
    shift = np.array([7.0, -4.0, 0.0], dtype=np.float32)
    moved = History(history.keypoints @ rot.T + shift, history.timestamps, history.valid)
    np.testing.assert_allclose(predictor.predict(moved, 2.0).keypoints, base @ rot.T + shift, atol=1e-4)
    assert np.abs(base - ZeroVelocityPredictor().predict(history, 2.0).keypoints).max() > 1e-3


def test_checkpoint_round_trip_and_mismatches(checkpoint_path: Path, tmp_path: Path) -> None:
    ckpt = load_checkpoint(checkpoint_path, expected_skeleton="nav17", expected_protocol="nav-2s")
    assert ckpt.config == TINY and ckpt.protocol.name == "nav-2s" and ckpt.meta == {"note": "test"}
    history = _history()
    a = UPTorPredictor(ckpt).predict(history, 2.0).keypoints
    half = save_checkpoint(tmp_path / "half.pt", ckpt.model, TINY, "nav-2s", "nav17", half=True)
    assert half.stat().st_size < checkpoint_path.stat().st_size
    np.testing.assert_allclose(load_predictor(half).predict(history, 2.0).keypoints, a, atol=5e-3)
    with pytest.raises(CheckpointError, match="skeleton mismatch"):
        load_checkpoint(checkpoint_path, expected_skeleton="cmu31")
    with pytest.raises(CheckpointError, match="protocol mismatch"):
        load_checkpoint(checkpoint_path, expected_protocol="cmu-paper")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(checkpoint_path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(corrupt)
    other = tmp_path / "other.pt"
    torch.save({"format": "something else"}, other)
    with pytest.raises(CheckpointError, match="'format'"):
        load_checkpoint(other)
    payload = torch.load(checkpoint_path, weights_only=True)
    payload["joint_names"] = list(reversed(payload["joint_names"]))
    torch.save(payload, tmp_path / "renamed.pt")
    with pytest.raises(CheckpointError, match="joint_names"):
        load_checkpoint(tmp_path / "renamed.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.skipif(not DEFAULT_CHECKPOINT.is_file(), reason="the shipped checkpoint is not built yet")
def test_default_checkpoint_loads_and_predicts() -> None:
    predictor = load_predictor("default")
    forecast = predictor.predict(_history(), 2.0)
    assert forecast.keypoints.shape == (3, 20, 17, 3) and forecast.defined.all()


def test_forecasts_carry_a_spread_never_zero() -> None:
    history = _history()
    for predictor in (ConstantVelocityPredictor(), ZeroVelocityPredictor()):
        forecast = predictor.predict(history, 2.0)
        assert forecast.radius90.shape == (3, 20, 17) and forecast.radius90.dtype == np.float32
        assert np.all(forecast.radius90 > forecast.radius50) and forecast.radius50.min() > 0.0
    still = ZeroVelocityPredictor().predict(history, 2.0).radius90
    assert np.all(still[:, -1] > ConstantVelocityPredictor().predict(history, 2.0).radius90[:, -1])
    bare = Forecast(
        np.zeros((2, 5, 17, 3), np.float32), 1.0 + np.arange(1, 6)[None].repeat(2, 0) / 10, np.ones(2, bool)
    )
    assert bare.radius90.shape == (2, 5, 17) and bare.radius90.min() > 0.0  # the documented default
    with pytest.raises(DataFormatError, match="radius90"):
        Forecast(bare.keypoints, bare.timestamps, bare.defined, NAV17, np.ones((2, 5), np.float32))


def test_uptor_radius_is_the_calibrated_spread_head(tmp_path: Path) -> None:
    config = UPTorConfig(**{**TINY.to_dict(), "spread_head": True})
    torch.manual_seed(0)
    model = UPTor(config, NAV17)
    factors = {"0.5": [1.0] * 20, "0.9": [2.0 + 0.1 * k for k in range(20)]}
    path = save_checkpoint(tmp_path / "spread.pt", model, config, "nav-2s", "nav17", {"spread_calibration": factors})
    forecast = load_predictor(path).predict(_history(), 2.0)
    np.testing.assert_allclose(forecast.radius50, 0.1, rtol=1e-4)  # the head starts at 10 cm
    np.testing.assert_allclose(forecast.radius90[0, :, 0], 0.1 * np.array(factors["0.9"]), rtol=1e-4)


def test_uptor_reads_per_joint_validity(checkpoint_path: Path) -> None:
    history = _history(people=2)
    valid = np.ones((2, 10, 17), dtype=bool)
    valid[0, -1, 13] = False  # a wrist missing from the newest frame
    keypoints = history.keypoints * valid[..., None]
    partial = History(keypoints, history.timestamps, valid)
    forecast = load_predictor(checkpoint_path).predict(partial, 2.0)
    assert np.isfinite(forecast.keypoints).all() and forecast.defined.all()
    _, grid_valid, _ = history_to_grid(partial, get_protocol("nav-2s"))
    assert grid_valid.shape == (2, 10, 17) and not grid_valid[0, -1, 13] and grid_valid[0, -1, 12]


def test_an_untrained_velocity_base_model_is_the_constant_velocity_baseline(tmp_path: Path) -> None:
    config = UPTorConfig(**{**TINY.to_dict(), "velocity_base": True})
    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "cv.pt", UPTor(config, NAV17), config, "nav-2s", "nav17")
    history = _history(people=4)
    learned = load_predictor(path).predict(history, 2.0).keypoints
    baseline = ConstantVelocityPredictor().predict(history, 2.0).keypoints
    np.testing.assert_allclose(learned, baseline, atol=1e-3)  # the zero-initialised read-out adds nothing yet

"""The numpy sensor effects shared by training and the simulator's sensor."""

from __future__ import annotations

import numpy as np
import pytest

from uptor_sim.perception import SensorParams, capture_slots, joint_dropout, markov_drops, range_noise


def _mean_run(missing: np.ndarray) -> float:
    starts = missing & ~np.pad(missing, ((0, 0), (1, 0)))[:, :-1]
    return missing.sum() / max(starts.sum(), 1)


def test_markov_drops_hit_the_rate_in_bursts() -> None:
    rng = np.random.default_rng(0)
    windows = 4000
    bursty = markov_drops(rng, np.full(windows, 0.25), np.full(windows, 6.0), 40)
    single = markov_drops(rng, np.full(windows, 0.25), np.full(windows, 1.0), 40)
    assert bursty.mean() == pytest.approx(0.25, abs=0.03) and single.mean() == pytest.approx(0.25, abs=0.03)
    assert _mean_run(bursty) > 4.0 and _mean_run(single) < 1.6
    assert not markov_drops(rng, np.zeros(10), np.full(10, 3.0), 40).any()


def test_capture_slots_follow_the_sensor_rate() -> None:
    rng = np.random.default_rng(1)
    fast, filled_fast = capture_slots(rng, np.full(500, 15.0), np.full(500, 0.004), 0.1, 10)
    assert filled_fast.all() and np.all(np.abs(fast) <= 0.05 + 1e-9) and np.abs(fast).max() > 0.02
    assert np.all(fast[:, -1] == 0.0)  # the grid ends at the newest capture
    _, filled_slow = capture_slots(rng, np.full(500, 5.0), np.zeros(500), 0.1, 10)
    assert filled_slow.mean() == pytest.approx(0.5, abs=0.02)  # 5 Hz fills every other 10 Hz slot
    exact, filled = capture_slots(rng, np.full(5, 10.0), np.zeros(5), 0.1, 10)
    assert filled.all() and np.allclose(exact, 0.0)


def test_noise_grows_with_distance_and_dropout_hits_its_share() -> None:
    rng = np.random.default_rng(2)
    noise = range_noise(rng, (2, 2000, 17, 3), np.array([1.0, 6.0]), np.full(2, 0.03), np.full(2, 0.01))
    assert noise[0].std() == pytest.approx(0.04, rel=0.05) and noise[1].std() == pytest.approx(0.09, rel=0.05)
    missing = joint_dropout(rng, np.array([0.0, 0.15]), (2, 500, 17))
    assert not missing[0].any() and missing[1].mean() == pytest.approx(0.15, abs=0.01)


def test_params_read_a_sensor_config_dump() -> None:
    params = SensorParams.from_mapping(
        {"rate_hz": 15.0, "noise_sigma_m": 0.03, "fov_deg": 100.0, "range_m": 1000.0, "mount": {"height_m": 1.0}}
    )
    assert params.rate_hz == 15.0 and params.noise_sigma_m == 0.03 and params.range_m == 12.0
    assert params.to_dict()["joint_dropout"] == 0.0

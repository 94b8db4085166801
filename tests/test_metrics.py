"""Forecast metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from uptor_sim.forecast.metrics import METRIC_NAMES, step_errors, window_metrics
from uptor_sim.motion.clip import yaw_matrix


def _pair() -> tuple[np.ndarray, np.ndarray]:
    """Three joints (root first), two future steps; target at rest, prediction displaced by hand."""
    target = np.zeros((2, 3, 3))
    target[:, 1] = [1.0, 0.0, 0.0]
    target[:, 2] = [0.0, 1.0, 0.0]
    pred = target.copy()
    pred[0] += [0.3, 0.4, 0.0]  # step 0: whole body shifted by 0.5 m: root error 0.5, pose error 0
    pred[1, 1] += [0.0, 0.0, 1.0]  # step 1: joint 1 lifted by 1 m: root error 0, pose error (1 + 0) / 2
    return pred, target


def test_step_errors_match_hand_computed_values() -> None:
    pred, target = _pair()
    errors = step_errors(pred, target, root=0)
    np.testing.assert_allclose(errors["tr"], [0.5, 0.0])
    np.testing.assert_allclose(errors["pose"], [0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(errors["global"], [0.5, 1.0 / 3.0])
    np.testing.assert_allclose(errors["po_vec"], [0.0, 1.0], atol=1e-12)


def test_window_metrics_average_steps_or_take_the_last() -> None:
    pred, target = _pair()
    m = window_metrics(pred, target, root=0)
    assert set(m) == set(METRIC_NAMES)
    expected = {
        "ade_tr": 0.25,
        "fde_tr": 0.0,
        "mpjpe_pose": 0.25,
        "fpjpe_pose": 0.5,
        "mpjpe_global": (0.5 + 1.0 / 3.0) / 2.0,
        "ade_po_vec": 0.5,
        "fde_po_vec": 1.0,
    }
    for name, value in expected.items():
        assert m[name] == pytest.approx(value), name
    first = window_metrics(pred, target, root=0, steps=1)
    assert first["fde_tr"] == pytest.approx(0.5) and first["mpjpe_pose"] == pytest.approx(0.0, abs=1e-12)


def test_po_vec_is_the_norm_of_the_whole_pose_vector() -> None:
    target = np.zeros((1, 3, 3))
    pred = target.copy()
    pred[0, 1] = [0.3, 0.0, 0.0]
    pred[0, 2] = [0.0, 0.4, 0.0]
    errors = step_errors(pred, target, root=0)
    assert errors["po_vec"][0] == pytest.approx(0.5)  # sqrt(0.3^2 + 0.4^2), not the mean 0.35
    assert errors["pose"][0] == pytest.approx(0.35)


def test_batched_and_invariant_to_a_shared_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    pred, target = rng.normal(size=(2, 4, 5, 6, 3))
    batched = window_metrics(pred, target, root=2)
    assert all(v.shape == (4,) for v in batched.values())
    single = window_metrics(pred[1], target[1], root=2)
    for name in METRIC_NAMES:
        assert batched[name][1] == pytest.approx(single[name])
    rot = yaw_matrix(0.7)
    moved = window_metrics(pred @ rot.T + [3.0, -2.0, 1.0], target @ rot.T + [3.0, -2.0, 1.0], root=2)
    for name in METRIC_NAMES:
        np.testing.assert_allclose(moved[name], batched[name], rtol=1e-9)


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match="share a shape"):
        step_errors(np.zeros((2, 3, 3)), np.zeros((2, 4, 3)))

"""Shared fixtures: the real data root (required in CI, skipped locally when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import uptor_sim  # noqa: F401  (first, so that it picks MuJoCo's offscreen GL backend before anything imports mujoco)


@pytest.fixture(scope="session")
def data_root() -> Path:
    """The folder ``UPTOR_SIM_DATA`` points at; a missing folder fails under ``UPTOR_SIM_REQUIRE_DATA=1`` (CI)."""
    root = os.environ.get("UPTOR_SIM_DATA", "")
    path = Path(root) if root else None
    if path is None or not (path / "cmu").is_dir():
        message = f"real data not found: UPTOR_SIM_DATA={root!r} has no cmu/ folder"
        if os.environ.get("UPTOR_SIM_REQUIRE_DATA") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep the clip cache of every test inside the test's temporary folder tree."""
    monkeypatch.setenv("UPTOR_SIM_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


TRAIN_SWEEP = """\
# two seeds of a few training steps on the CMU clips (tests/test_train_sweep.py, tests/test_ray_backend.py);
# stride 1: the subject split trains on 21 CMU windows of 3 s, enough for two batches of 8
base: {sources: [cmu], epochs: 1, batch_size: 8, max_steps_per_epoch: 2, warmup_steps: 1, stride: 1,
       val_stride: 50, sensors: none, still_share: 0.0}
grid: {seed: [0, 1]}
"""


@pytest.fixture
def train_sweep_file(tmp_path: Path) -> Path:
    """A training sweep file of two tiny runs (seeds 0 and 1)."""
    path = tmp_path / "sweep.yaml"
    path.write_text(TRAIN_SWEEP)
    return path

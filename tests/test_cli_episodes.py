"""The demo without data, and single-episode commands: run with --rerun and --plot, and the recorded replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uptor_sim.cli import main


def test_demo_without_data_names_the_variable_and_fetch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("UPTOR_SIM_DATA", str(tmp_path / "missing"))
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 2
    out = capsys.readouterr().out
    assert "UPTOR_SIM_DATA" in out and "uptor-sim data fetch cmu" in out
    assert not (tmp_path / "demo").exists()


@pytest.mark.data
def test_run_writes_recording_and_plot(data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import matplotlib.image

    rrd, png = tmp_path / "episode.rrd", tmp_path / "episode.png"
    args = ["run", "standing_person", "--predictor", "oracle", "--rerun", str(rrd), "--plot", str(png)]
    assert main(args) == 0
    assert "collision" in capsys.readouterr().out
    assert rrd.stat().st_size > 10_000
    image = matplotlib.image.imread(png)
    assert image.shape[:2] == (800, 800) and image[..., :3].std() > 0.01


@pytest.mark.data
def test_recorded_replay_is_the_benchmark_episode(data_root: Path) -> None:
    from uptor_sim.bench.closed_loop import Jitter, run_episode
    from uptor_sim.cli.closed_loop import replay_episode

    jitter = Jitter(time_offset_s=0.5, position_m=0.2, heading_rad=0.1)
    result = run_episode("standing_person", "constant_velocity", 3, 0.2, jitter=jitter, time_limit_s=6.0)
    trace, scenario = replay_episode("standing_person", "constant_velocity", 3, 0.2, None,
                                     jitter=jitter, time_limit_s=6.0)  # fmt: skip
    assert scenario.time_limit_s == 6.0
    assert len(trace.times_s) == result.steps + 1  # the replay also logs the state after the last step
    path_m = np.linalg.norm(np.diff(trace.robot_pose[:, :2], axis=0), axis=1).sum()
    assert path_m == pytest.approx(result.path_length_m, abs=1e-6)

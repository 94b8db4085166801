"""The demo without data, and single-episode commands: run with --rerun and --plot, and the recorded replay."""

from __future__ import annotations

from pathlib import Path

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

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


def _exit_code(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """The command's exit code (argparse's refusals included) and its stderr, which must hold no traceback."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "taken"
    path.write_text("not a folder")
    return path


BENCH = ["bench", "closed-loop", "--suite", "tiny", "--predictors", "none"]
BAD_EPISODE_ARGUMENTS = {
    "--seeds 0": ([*BENCH, "--seeds", "0"], "--seeds: expected a whole number >= 1, found 0"),
    "--seeds -3": ([*BENCH, "--seeds", "-3"], "--seeds: expected a whole number >= 1, found -3"),
    "--drop-rates ''": ([*BENCH, "--drop-rates", ""], "--drop-rates: expected one or more"),
    "--drop-rates 0,nan": ([*BENCH, "--drop-rates", "0,nan"], "--drop-rates: expected a finite number"),
    "--drop-rates 1.5": ([*BENCH, "--drop-rates", "1.5"], "--drop-rates: expected a fraction from 0 to 1"),
    "--drop-rates 0,0": ([*BENCH, "--drop-rates", "0,0"], "--drop-rates: expected distinct"),
    "--predictors ''": ([*BENCH, "--predictors", ""], "--predictors: expected one or more"),
    "--sensors ,": ([*BENCH, "--sensors", ","], "--sensors: expected one or more"),
    "--workers 0": ([*BENCH, "--workers", "0"], "--workers: expected a whole number >= 1, found 0"),
    "--rerun-episodes -1": ([*BENCH, "--rerun-episodes", "-1"], "--rerun-episodes: expected a whole number >= 0"),
    "run --seed -1": (["run", "crossing", "--seed", "-1"], "--seed: expected a whole number >= 0"),
    "run --drop-rate 2": (["run", "crossing", "--drop-rate", "2"], "--drop-rate: expected a fraction"),
}


@pytest.mark.parametrize("case", sorted(BAD_EPISODE_ARGUMENTS))
def test_bad_sweep_and_episode_arguments_exit_2_with_one_line(case: str, capsys: pytest.CaptureFixture[str]) -> None:
    argv, message = BAD_EPISODE_ARGUMENTS[case]
    code, err = _exit_code(argv, capsys)
    assert code == 2 and message in err, err


def test_existing_files_and_folders_in_the_wrong_place_exit_2(
    a_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cases = {
        "bench --out FILE": ([*BENCH, "--out", str(a_file)], "found an existing file"),
        "run --out FILE": (["run", "crossing", "--out", str(a_file)], "found an existing file"),
        "run --plot DIR": (["run", "crossing", "--plot", str(tmp_path)], "expected a file name ending in .png"),
        "run --rerun DIR": (["run", "crossing", "--rerun", str(tmp_path)], "expected a file name ending in .rrd"),
        "run --plot x.txt": (["run", "crossing", "--plot", str(tmp_path / "x.txt")], "ending in .png"),
    }
    for case, (argv, message) in cases.items():
        code, err = _exit_code(argv, capsys)
        last = err.strip().splitlines()[-1]
        assert code == 2 and "error:" in last and message in last, (case, err)
    assert a_file.read_text() == "not a folder"


@pytest.mark.data
def test_bench_refuses_a_folder_with_records_unknown_names_and_an_unknown_suite_entry(
    data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text('{"key": "k", "settings": {}, "record": {}}\n')
    code, err = _exit_code([*BENCH, "--out", str(out)], capsys)
    assert code == 2 and "already holds 1 finished episodes: pass --resume" in err
    for option, name in (("--sensors", "no-such-sensor"), ("--planners", "no-such-planner")):
        code, err = _exit_code([*BENCH, option, name, "--out", str(tmp_path / name)], capsys)
        assert code == 2 and name in err, err
        assert not (tmp_path / name / "results.jsonl").exists()
    code, err = _exit_code(["run", "doorway", "--suite", "tiny"], capsys)
    assert code == 2 and "suite 'tiny' has no scenario 'doorway'" in err


@pytest.mark.data
def test_run_with_suite_and_seed_reproduces_that_benchmark_episode(
    data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from uptor_sim.bench.closed_loop import TIMING_FIELDS
    from uptor_sim.bench.sweep import run_suite

    (bench,) = [
        r
        for r in run_suite("tiny", ["constant_velocity"], [0.2], [1], out_dir=tmp_path / "sweep", progress=False)
        if r.scenario == "crossing"
    ]
    argv = ["run", "crossing", "--suite", "tiny", "--seed", "1", "--drop-rate", "0.2", "--out", str(tmp_path / "one")]
    assert main(argv) == 0
    single = json.loads((tmp_path / "one" / "episode.json").read_text())
    expected = {k: v for k, v in bench.to_dict().items() if k not in TIMING_FIELDS}
    assert {k: v for k, v in single.items() if k not in TIMING_FIELDS} == expected


@pytest.mark.data
def test_run_with_rerun_and_plot_runs_the_episode_once(
    data_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import uptor_sim.bench.closed_loop as closed_loop

    calls = []
    real = closed_loop.run_episode
    monkeypatch.setattr(closed_loop, "run_episode", lambda *a, **k: calls.append(1) or real(*a, **k))
    rrd, png = tmp_path / "episode.rrd", tmp_path / "episode.png"
    assert (
        main(["run", "crossing", "--suite", "tiny", "--predictor", "none", "--rerun", str(rrd), "--plot", str(png)])
        == 0
    )
    assert len(calls) == 1 and rrd.stat().st_size > 10_000 and png.stat().st_size > 10_000


@pytest.mark.data
def test_bench_records_the_closest_calls_and_reports_per_sensor_track(
    data_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from uptor_sim.bench.closed_loop import load_suite

    suites = tmp_path / "suites.yaml"
    scenarios = [{"scenario": entry.scenario, "time_limit_s": 2.0} for entry in load_suite("tiny").scenarios]
    suites.write_text(json.dumps({"short": {"scenarios": scenarios}}))
    out = tmp_path / "out"
    options = "--predictors none --sensors perfect,full-view --drop-rates 0 --seeds 1 --workers 1 --rerun-episodes 1"
    assert (
        main(
            [
                "bench",
                "closed-loop",
                "--suite",
                "short",
                "--suites-file",
                str(suites),
                *options.split(),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    (recording,) = (out / "episodes").glob("*.rrd")
    assert recording.stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert [track["sensor"] for track in summary["tracks"]] == ["perfect", "full-view"]
    report = (out / "report.md").read_text()
    assert "## Sensor `perfect`, planner `sampling`" in report and "## Sensor `full-view`" in report
    assert "resume" not in capsys.readouterr().err

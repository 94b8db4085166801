"""Bad command-line input ends in one error line and exit code 2 (Ctrl-C: 130), never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from uptor_sim import cli
from uptor_sim.errors import CheckpointError, ScenarioError

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "crossing.yaml")


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse refuses the arguments
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


@pytest.fixture
def a_file(tmp_path: Path) -> str:
    path = tmp_path / "taken"
    path.write_text("not a folder")
    return str(path)


BAD_ARGUMENTS = {
    "render --time-s nan": ["render", SCENARIO, "--out", "x.png", "--time-s", "nan"],
    "render --time-s -1": ["render", SCENARIO, "--out", "x.png", "--time-s", "-1"],
    "render --width 0": ["render", SCENARIO, "--out", "x.png", "--width", "0"],
    "render --height -5": ["render", SCENARIO, "--out", "x.png", "--height", "-5"],
    "render --out x.txt": ["render", SCENARIO, "--out", "x.txt"],
    "evaluate --stride 0": ["evaluate", "--stride", "0"],
    "evaluate --threads 0": ["evaluate", "--threads", "0"],
    "evaluate --drop-rate nan": ["evaluate", "--drop-rate", "nan"],
    "evaluate --rerun x.txt": ["evaluate", "--rerun", "x.txt"],
    "train --batch-size 0": ["train", "--out", "runs/x", "--batch-size", "0"],
    "train --epochs 0": ["train", "--out", "runs/x", "--epochs", "0"],
    "train --lr inf": ["train", "--out", "runs/x", "--lr", "inf"],
    "train --threads 0": ["train", "--out", "runs/x", "--threads", "0"],
    "bench env --steps 0": ["bench", "env", "--steps", "0"],
    "bench data --repeat 0": ["bench", "data", "--repeat", "0"],
    "bench forecast --threads 0": ["bench", "forecast", "--threads", "0"],
    "bench forecast --seconds nan": ["bench", "forecast", "--seconds", "nan"],
    "evaluate --seed -1": ["evaluate", "--seed", "-1"],
    "train --seed -3": ["train", "--out", "runs/x", "--seed", "-3"],
    "render --seed -1": ["render", SCENARIO, "--out", "x.png", "--seed", "-1"],
    "bench env --seed -1": ["bench", "env", "--seed", "-1"],
    "data info --units-m 0": ["data", "info", SCENARIO, "--units-m", "0"],
    "data info --units-m nan": ["data", "info", SCENARIO, "--units-m", "nan"],
}


@pytest.mark.parametrize("argv", BAD_ARGUMENTS.values(), ids=BAD_ARGUMENTS.keys())
def test_bad_numbers_and_names_are_refused_before_any_work(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    code, err = _run(argv, capsys)
    assert code == 2
    assert "error: argument" in err and "expected" in err


OUT_OPTIONS = {
    "evaluate --out": ["evaluate", "--out"],
    "train --out": ["train", "--out"],
    "bench env --out": ["bench", "env", "--out"],
    "bench data --out": ["bench", "data", "--out"],
    "bench forecast --out": ["bench", "forecast", "--out"],
    "export-darko OUT": ["data", "export-darko", SCENARIO],
}


@pytest.mark.parametrize("argv", OUT_OPTIONS.values(), ids=OUT_OPTIONS.keys())
def test_an_existing_file_as_output_folder_is_refused(argv: list[str], a_file: str, capsys) -> None:
    code, err = _run([*argv, a_file], capsys)
    assert code == 2
    assert "found an existing file" in err


def test_render_refuses_a_folder_as_its_png(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "shot.png"
    folder.mkdir()
    code, err = _run(["render", SCENARIO, "--out", str(folder)], capsys)
    assert code == 2 and "found a folder" in err


@pytest.mark.parametrize(
    ("error", "code", "line"),
    [
        (ScenarioError("a.yaml: robot.goal: inside obstacle 0\n  second line"), 2, "a.yaml: robot.goal: inside"),
        (CheckpointError("b.pt: state_dict: expected a dict"), 2, "b.pt: state_dict: expected a dict"),
        (KeyboardInterrupt(), 130, "uptor-sim: interrupted"),
    ],
)
def test_main_turns_errors_into_one_line(monkeypatch, capsys, error: BaseException, code: int, line: str) -> None:
    def fail(args: object) -> int:
        raise error

    monkeypatch.setattr("uptor_sim.cli.data._list", fail)  # read by register() when main builds the parser
    assert cli.main(["data", "list"]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and line in err


def test_command_modules_are_listed_explicitly() -> None:
    on_disk = {p.stem for p in Path(cli.__file__).parent.glob("*.py")} - {"__init__", "__main__", "args"}
    assert set(cli.COMMAND_MODULES) == on_disk


@pytest.mark.data
def test_evaluate_with_one_predictor_prints_its_tables(data_root: Path, tmp_path: Path, capsys) -> None:
    """One predictor means no baseline to compare with: the report has no targets table, and no crash."""
    clip = data_root / "cmu" / "bvh" / "09" / "09_12.bvh"  # long enough for nav-2s windows
    argv = ["evaluate", "--clips", str(clip), "--predictors", "zero_velocity", "--no-robustness", "--stride", "8"]
    assert cli.main([*argv, "--out", str(tmp_path / "eval")]) == 0
    out = capsys.readouterr().out
    assert "zero_velocity" in out and "targets" not in out


def test_the_cli_runs_as_a_module() -> None:
    """``python -m uptor_sim.cli`` is the same command line: a bad option is one line and exit 2."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "uptor_sim.cli", "bench", "closed-loop", "--seeds", "-3"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and "--seeds" in done.stderr and "Traceback" not in done.stderr

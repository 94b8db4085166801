"""ETH/UCY tracks: splitting rows into per-pedestrian tracks, the published folds, and bad lines."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from uptor_sim.errors import DataFormatError, DataNotFoundError
from uptor_sim.motion.eth_ucy import FOLDS, SPLITS, load_fold, load_tracks

# Rows out of order, pedestrian 3 with a gap (frames 20 and 30 missing), tabs and spaces mixed.
_ROWS = "10\t3\t1.0\t0.0\n0 7 5.0 5.0\n0\t3\t0.0\t0.0\n40 3 2.5 0.0\n\n10 7 5.0 5.5\n"


def test_rows_are_sorted_and_cut_into_tracks(tmp_path: Path) -> None:
    path = tmp_path / "crowds_zara01_train.txt"
    path.write_text(_ROWS)
    tracks = load_tracks(path)
    assert [t.pedestrian_id for t in tracks] == [3, 7]
    first = tracks[0]
    np.testing.assert_array_equal(first.timestamps, [0.0, 0.4, 1.6])  # frame / 25: the gap stays a gap
    np.testing.assert_array_equal(first.positions, [[0.0, 0.0], [1.0, 0.0], [2.5, 0.0]])
    assert first.positions.dtype == np.float32 and first.timestamps.dtype == np.float64
    np.testing.assert_allclose(first.speed(), [2.5, 1.25])
    assert (first.scene, first.source, first.num_points, first.duration_s) == ("crowds_zara01", str(path), 3, 1.6)


def test_biwi_eth_frames_count_at_15_per_second(tmp_path: Path) -> None:
    (tmp_path / "biwi_eth.txt").write_text(_ROWS)
    assert load_tracks(tmp_path / "biwi_eth.txt")[0].timestamps[1] == pytest.approx(10 / 15)
    assert load_tracks(tmp_path / "biwi_eth.txt", frames_per_s=25.0)[0].timestamps[1] == pytest.approx(0.4)


def test_a_folder_loads_every_file(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text(_ROWS)
    (tmp_path / "b.txt").write_text("0 1 0 0\n10 1 0 1\n")
    tracks = load_tracks(tmp_path)
    assert [(Path(t.source).name, t.pedestrian_id) for t in tracks] == [("a.txt", 3), ("a.txt", 7), ("b.txt", 1)]
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataNotFoundError, match=r"no \*\.txt track files"):
        load_tracks(tmp_path / "empty")
    with pytest.raises(DataNotFoundError, match="no such file or folder"):
        load_tracks(tmp_path / "missing.txt")


@pytest.mark.parametrize(
    ("text", "line", "pattern"),
    [
        ("0 1 0 0\n10 1 0\n", 2, "expected 4 columns (frame, pedestrian_id, x, y), found 3"),
        ("0 1 0 0\n\n10 1 0 x\n", 3, "expected numbers, found '10 1 0 x'"),
        ("0 1 0 0\n10 1 0 inf\n", 2, "non-finite value"),
        ("0 1 0 0\n10.5 1 0 0\n", 2, "expected a non-negative integer frame"),
        ("0 1 0 0\n10 1 0 0\n0 2 1 1\n10 1 3 3\n", 4, "pedestrian 1 appears twice in frame 10 (also line 2)"),
    ],
    ids=["columns", "non-numeric", "non-finite", "fractional-frame", "duplicate"],
)
def test_bad_lines_name_file_and_line(tmp_path: Path, text: str, line: int, pattern: str) -> None:
    path = tmp_path / "scene.txt"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=re.escape(f"{path}:{line}: {pattern}")):
        load_tracks(path)


def test_empty_file_and_warn_mode(tmp_path: Path) -> None:
    path = tmp_path / "scene.txt"
    path.write_text("\n\n")
    with pytest.raises(DataFormatError, match=re.escape(f"{path}: no data lines")):
        load_tracks(path)
    path.write_text("0 1 0 0\n10 1 1 0 7\n20 1 2 0\n")
    with pytest.warns(UserWarning, match=re.escape(f"{path}: dropped 1 malformed line(s) 2: expected 4 columns")):
        (track,) = load_tracks(path, on_bad_line="warn")
    np.testing.assert_array_equal(track.timestamps, [0.0, 0.8])


# --- the real folds -----------------------------------------------------------------------------------


@pytest.mark.data
@pytest.mark.parametrize("fold", FOLDS)
def test_every_fold_loads_with_plausible_speeds(data_root: Path, fold: str) -> None:
    for split in SPLITS:
        if (fold, split) == ("eth", "test"):
            with pytest.warns(UserWarning, match="biwi_eth.txt: dropped 1 malformed line"):
                tracks = load_fold(data_root, fold, split)
        else:
            tracks = load_fold(data_root, fold, split)
        assert len(tracks) > 100, (fold, split)
        assert all(np.all(np.diff(t.timestamps) > 0) for t in tracks)
        mean_speeds = [float(np.mean(t.speed())) for t in tracks if t.num_points > 1]
        assert 0.3 < np.median(mean_speeds) < 2.0, (fold, split, np.median(mean_speeds))
        assert {Path(t.source).parent.name for t in tracks} == {split}


@pytest.mark.data
def test_the_published_eth_test_file_has_one_malformed_line(data_root: Path) -> None:
    path = data_root / "eth_ucy" / "eth" / "test" / "biwi_eth.txt"
    with pytest.raises(DataFormatError, match=re.escape(f"{path}:151: expected 4 columns")):
        load_tracks(path)


def test_missing_fold_or_bad_split(tmp_path: Path) -> None:
    (tmp_path / "eth_ucy" / "hotel" / "test").mkdir(parents=True)
    with pytest.raises(DataNotFoundError, match=re.escape("folds present under") + ".*hotel"):
        load_fold(tmp_path, "zara9", "test")
    with pytest.raises(ValueError, match="split must be one of train, val, test"):
        load_fold(tmp_path, "hotel", "validation")

"""ETH/UCY pedestrian tracks: per-pedestrian 2D trajectories with timestamps.

The files (``frame pedestrian_id x y`` per line, tab or space separated, metres on the ground
plane) are annotated every 0.4 s (2.5 Hz). Their frame numbers step by 10, and for the UCY scenes
and ETH's hotel ten frames are 0.4 s (``t = frame / 25``). ETH's ``biwi_eth`` scene is the
exception: its frame numbers are those of the original ``seq_eth`` annotation, made every 6th frame
at 0.4 s, so a frame is 1/15 s there, and taking it as 1/25 s makes its pedestrians walk at
2.5 m/s instead of 1.5 m/s. :data:`SCENE_FRAMES_PER_S` holds these rates; ``frames_per_s=25.0``
gives the uniform 0.4 s steps that step-based benchmarks assume. Missing frames inside a track stay
missing: the timestamps say where the gaps are.

The common leave-one-scene-out split lives in ``eth_ucy/<fold>/{train,val,test}/*.txt``. Its
published ``eth/test/biwi_eth.txt`` has one malformed line (151, five columns); :func:`load_tracks`
refuses such a file by default, and :func:`load_fold` drops such lines with a warning naming them.
"""

from __future__ import annotations

import io
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from uptor_sim.errors import DataFormatError, DataNotFoundError

__all__ = ["FOLDS", "FRAMES_PER_S", "SCENE_FRAMES_PER_S", "SPLITS", "Track", "load_fold", "load_tracks"]

FRAMES_PER_S = 25.0
"""Frame numbers per second of the UCY scenes and ETH's hotel (annotations every 10th frame: 2.5 Hz)."""
SCENE_FRAMES_PER_S = {"biwi_eth": 15.0}
"""Scenes whose frame numbers count at another rate (``seq_eth``: 6 frames per 0.4 s annotation step)."""
FOLDS = ("eth", "hotel", "univ", "zara1", "zara2")
SPLITS = ("train", "val", "test")
OnBadLine = Literal["raise", "warn"]


@dataclass(frozen=True, eq=False)
class Track:
    """One pedestrian's path: ``positions [N, 2]`` (float32, metres) at ``timestamps [N]`` (float64, seconds)."""

    pedestrian_id: int
    timestamps: np.ndarray
    positions: np.ndarray
    source: str
    scene: str

    @property
    def num_points(self) -> int:
        """Number of samples N."""
        return int(self.timestamps.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first sample to the last, in seconds."""
        return float(self.timestamps[-1] - self.timestamps[0])

    def speed(self) -> np.ndarray:
        """``[N - 1]`` speed in m/s between consecutive samples (over their actual time apart, gaps included)."""
        steps = np.diff(self.positions.astype(np.float64), axis=0)
        return np.linalg.norm(steps, axis=1) / np.diff(self.timestamps)


def _scene(path: Path) -> str:
    """The scene a file records: its name without a ``_train``/``_val``/``_test`` suffix."""
    return re.sub(r"_(train|val|test)$", "", path.stem)


def _bad_lines(lines: list[str], data: list[int]) -> list[tuple[int, str]]:
    """Every malformed data line as (line number, reason): not 4 columns, not numbers, or not finite."""
    bad = []
    for index in data:
        fields = lines[index].split()
        if len(fields) != 4:
            bad.append((index + 1, f"expected 4 columns (frame, pedestrian_id, x, y), found {len(fields)}"))
            continue
        try:
            finite = np.isfinite([float(f) for f in fields]).all()
        except ValueError:
            bad.append((index + 1, f"expected numbers, found {lines[index].strip()[:60]!r}"))
            continue
        if not finite:
            bad.append((index + 1, f"non-finite value in {lines[index].strip()[:60]!r}"))
    return bad


def _read_rows(path: Path, on_bad_line: OnBadLine) -> tuple[np.ndarray, np.ndarray]:
    """``[N, 4]`` rows (frame, id, x, y) and their line numbers; malformed lines raise or are dropped with a warning."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataNotFoundError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: cannot read as text ({exc})") from None
    lines = text.splitlines()
    data = [i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")]
    if not data:
        raise DataFormatError(f"{path}: no data lines (expected 'frame pedestrian_id x y' per line)")
    try:
        rows = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2, comments="#")
        if rows.shape == (len(data), 4) and np.isfinite(rows).all():
            return rows, np.asarray(data) + 1
    except ValueError:
        pass
    bad = _bad_lines(lines, data)
    if on_bad_line == "raise" or not bad:
        number, reason = bad[0] if bad else (data[0] + 1, "cannot parse the file's numbers")
        raise DataFormatError(
            f"{path}:{number}: {reason} ({len(bad)} malformed line(s); on_bad_line='warn' drops them)"
        )
    listed = ", ".join(str(n) for n, _ in bad[:5]) + (" ..." if len(bad) > 5 else "")
    warnings.warn(f"{path}: dropped {len(bad)} malformed line(s) {listed}: {bad[0][1]}", UserWarning, stacklevel=3)
    dropped = {n - 1 for n, _ in bad}
    kept = [i for i in data if i not in dropped]
    if not kept:
        raise DataFormatError(f"{path}: no well-formed data lines")
    return np.array([lines[i].split() for i in kept], dtype=np.float64), np.asarray(kept) + 1


def _tracks_from_rows(
    path: Path, rows: np.ndarray, line_numbers: np.ndarray, frames_per_s: float | None
) -> list[Track]:
    """Sort rows by (pedestrian, frame) and cut them into one track per pedestrian."""
    frame, pedestrian = rows[:, 0], rows[:, 1]
    not_integer = (frame != np.round(frame)) | (pedestrian != np.round(pedestrian)) | (frame < 0)
    if not_integer.any():
        row = int(np.argmax(not_integer))
        raise DataFormatError(
            f"{path}:{line_numbers[row]}: expected a non-negative integer frame and an integer "
            f"pedestrian id, found {frame[row]} and {pedestrian[row]}"
        )
    order = np.lexsort((frame, pedestrian))
    rows, line_numbers = rows[order], line_numbers[order]
    new_track = np.r_[True, np.diff(rows[:, 1]) != 0]
    repeated = ~new_track[1:] & (np.diff(rows[:, 0]) == 0)
    if repeated.any():
        row = int(np.argmax(repeated)) + 1
        raise DataFormatError(
            f"{path}:{line_numbers[row]}: pedestrian {int(rows[row, 1])} appears twice in frame "
            f"{int(rows[row, 0])} (also line {line_numbers[row - 1]})"
        )
    scene = _scene(path)
    rate = frames_per_s if frames_per_s is not None else SCENE_FRAMES_PER_S.get(scene, FRAMES_PER_S)
    pieces = np.split(rows, np.flatnonzero(new_track)[1:])
    return [
        Track(
            pedestrian_id=int(piece[0, 1]),
            timestamps=piece[:, 0] / rate,
            positions=piece[:, 2:4].astype(np.float32),
            source=str(path),
            scene=scene,
        )
        for piece in pieces
    ]


def load_tracks(
    path_or_folder: str | Path, *, frames_per_s: float | None = None, on_bad_line: OnBadLine = "raise"
) -> list[Track]:
    """Every pedestrian track of one ETH/UCY file, or of every ``*.txt`` in a folder (sorted by file, then id).

    ``frames_per_s`` (frame numbers per second) defaults to the scene's rate, see :data:`SCENE_FRAMES_PER_S`.
    """
    path = Path(path_or_folder)
    if on_bad_line not in ("raise", "warn"):
        raise ValueError(f"on_bad_line must be 'raise' or 'warn', got {on_bad_line!r}")
    if path.is_dir():
        files = sorted(path.glob("*.txt"))
        if not files:
            raise DataNotFoundError(f"{path}: no *.txt track files in this folder")
    elif path.is_file():
        files = [path]
    else:
        raise DataNotFoundError(f"{path}: no such file or folder")
    tracks: list[Track] = []
    for file in files:
        rows, line_numbers = _read_rows(file, on_bad_line)
        tracks.extend(_tracks_from_rows(file, rows, line_numbers, frames_per_s))
    return tracks


def load_fold(
    root: str | Path, fold: str, split: str, *, frames_per_s: float | None = None, on_bad_line: OnBadLine = "warn"
) -> list[Track]:
    """The tracks of one split of one leave-one-scene-out fold: ``<root>/eth_ucy/<fold>/<split>/*.txt``.

    ``root`` is the data root (or the ``eth_ucy`` folder itself). Malformed lines are dropped with a
    warning by default, since the published split has one (see the module docstring).
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    root = Path(root)
    base = root / "eth_ucy" if (root / "eth_ucy").is_dir() else root
    folder = base / fold / split
    if not folder.is_dir():
        present = sorted(p.name for p in base.iterdir() if (p / split).is_dir()) if base.is_dir() else []
        raise DataNotFoundError(f"{folder}: no such fold folder; folds present under {base}: {present or 'none'}")
    return load_tracks(folder, frames_per_s=frames_per_s, on_bad_line=on_bad_line)

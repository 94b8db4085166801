"""A sweep's records on disk: ``results.jsonl``, one JSON object per finished episode, flushed as it finishes.

Each line is ``{"key": ..., "settings": ..., "record": ...}``: the task's key, what the task depended on
(its settings, with the SHA-256 of its scenario and checkpoint files) and the episode's record. Resuming
reads the lines back and checks each one's settings against the task of the same key. Files derived from
the records (``results.json``, ``summary.json``, ``report.md``) are written atomically: a reader sees the
old file or the new one, never half of one.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from uptor_sim.bench.closed_loop import EpisodeResult
from uptor_sim.errors import DataFormatError, SweepError

if TYPE_CHECKING:
    from uptor_sim.bench.sweep import EpisodeTask

__all__ = ["RESULTS_JSONL", "RecordLog", "check_out_dir", "existing_records", "read_records", "write_atomic"]

RESULTS_JSONL = "results.jsonl"


def check_out_dir(out_dir: str | Path) -> Path:
    """``out_dir``, created if missing, after checking it is a folder this process can write into."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise SweepError(f"--out {out_dir}: expected a folder, found an existing file")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as exc:
        raise SweepError(f"--out {out_dir}: cannot write there ({exc.strerror or exc})") from None
    return out_dir


def write_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file beside it and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """The lines of a ``results.jsonl``; a last line cut short (the writer was killed mid-line) is left out."""
    path = Path(path)
    if not path.is_file():
        return []
    complete = path.read_text(encoding="utf-8").split("\n")[:-1]  # after the last newline: an unfinished line
    rows = []
    for number, line in enumerate(complete, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DataFormatError(f"{path}, line {number}: not a JSON object ({exc.msg})") from None
        if not isinstance(row, dict) or not {"key", "settings", "record"} <= set(row):
            raise DataFormatError(f"{path}, line {number}: expected an object with key, settings and record")
        rows.append(row)
    return rows


class RecordLog:
    """``OUT/results.jsonl``: checked before any work, appended and fsynced once per finished episode."""

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = check_out_dir(out_dir)
        self.path = self.out_dir / RESULTS_JSONL
        self._file: IO[str] | None = None

    @contextlib.contextmanager
    def appending(self) -> Iterator[RecordLog]:
        """Keep the file open for appending; a line cut short by an earlier kill is cut off first."""
        self._drop_partial_line()
        with self.path.open("a", encoding="utf-8") as file:
            self._file = file
            try:
                yield self
            finally:
                self._file = None

    def _drop_partial_line(self) -> None:
        if not self.path.is_file():
            return
        data = self.path.read_bytes()
        keep = data.rfind(b"\n") + 1
        if keep < len(data):
            with self.path.open("r+b") as file:
                file.truncate(keep)

    def append(self, task: EpisodeTask, result: EpisodeResult) -> None:
        """One line for one finished episode, on disk before this returns."""
        if self._file is None:
            raise SweepError(f"{self.path}: append outside RecordLog.appending()")
        row = {"key": task.key, "settings": task.settings(), "record": result.to_dict()}
        self._file.write(json.dumps(row, allow_nan=False) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)


def existing_records(
    log: RecordLog,
    tasks: Sequence[EpisodeTask],
    *,
    resume: bool,
    parse: Callable[[dict[str, Any]], Any] = EpisodeResult.from_dict,
) -> dict[str, Any]:
    """The records already in ``log`` that stand for ``tasks``, by key (``parse`` reads one: an episode's).

    Without ``resume`` a log that holds records is refused, so that nothing finished is lost. On resume every
    stored record must be one of ``tasks`` with the same settings.
    """
    rows = read_records(log.path)
    if rows and not resume:
        raise SweepError(
            f"{log.path} already holds {len(rows)} finished episodes: pass --resume to continue that sweep, "
            "or choose another --out"
        )
    wanted = {task.key: task for task in tasks}
    done: dict[str, Any] = {}
    for row in rows:
        task = wanted.get(row["key"])
        if task is None:
            raise SweepError(
                f"{log.path} holds episode {row['key']}, which this sweep does not run: resume with the settings "
                "that sweep used, or choose another --out"
            )
        _check_settings(log.path, row["key"], row["settings"], task.settings())
        done.setdefault(row["key"], parse(row["record"]))
    return done


def _check_settings(path: Path, key: str, stored: Mapping[str, Any], wanted: Mapping[str, Any]) -> None:
    """Refuse a stored record whose task settings differ from this sweep's, naming the first difference."""
    for name in sorted(set(stored) | set(wanted)):
        if stored.get(name) != wanted.get(name):
            raise SweepError(
                f"{path}: episode {key} was run with {name} = {stored.get(name)!r}, this sweep has "
                f"{wanted.get(name)!r}: resume with the same settings, or choose another --out"
            )

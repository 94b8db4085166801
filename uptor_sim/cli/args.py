"""Argument types shared by the command modules: checked numbers and output paths, refused before any work.

Each is an ``argparse`` ``type=``: a bad value ends the command at once with argparse's usage line,
one error line naming the option, what was expected and what was found, and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "file_with_suffix",
    "finite_float",
    "fraction",
    "non_negative_float",
    "non_negative_int",
    "output_folder",
    "positive_float",
    "positive_int",
]


def _int_at_least(text: str, low: int) -> int:
    """An integer >= ``low``, or an argparse error that shows what was found."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, found {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, found {value}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (counts of steps, threads, windows, pixels)."""
    return _int_at_least(text, 1)


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds)."""
    return _int_at_least(text, 0)


def finite_float(text: str) -> float:
    """A finite number (no nan or inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, found {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (times, rates)."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, found {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (learning rates, budgets)."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, found {text!r}")
    return value


def fraction(text: str) -> float:
    """A fraction in [0, 1] (drop rates)."""
    value = finite_float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction from 0 to 1, found {text!r}")
    return value


def _writable_parent(path: Path) -> None:
    """The nearest existing ancestor of ``path`` must be a folder this process can write into."""
    parent = next(p for p in path.absolute().parents if p.exists())
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: cannot create it, {parent} is not a writable folder")


def output_folder(text: str) -> Path:
    """A folder to write into: existing, or creatable; an existing file is refused."""
    path = Path(text).expanduser()
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: expected a folder for the outputs, found an existing file")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{path}: the folder is not writable")
    else:
        _writable_parent(path)
    return path


def file_with_suffix(*suffixes: str) -> Callable[[str], Path]:
    """A type for a file to write whose name ends in one of ``suffixes`` (e.g. ``.png``); a folder is refused."""

    def parse(text: str) -> Path:
        path = Path(text).expanduser()
        if path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{path}: expected a file name ending in {' or '.join(suffixes)}")
        if path.is_dir():
            raise argparse.ArgumentTypeError(f"{path}: expected a file, found a folder")
        _writable_parent(path)
        return path

    parse.__name__ = f"{'/'.join(suffixes)} file"
    return parse

"""The project's exception hierarchy: every bad input raises one of these."""

from __future__ import annotations


class UptorSimError(Exception):
    """Base class of every error raised on purpose by uptor_sim."""


class DataFormatError(UptorSimError, ValueError):
    """A data file or array is malformed; the message names the file, the line or key, and what was wrong."""


class ScenarioError(UptorSimError, ValueError):
    """A scenario file or object is invalid; the message names the field path and the problem."""


class CheckpointError(UptorSimError, ValueError):
    """A model checkpoint is corrupt or does not match the requested skeleton or protocol."""


class DataNotFoundError(UptorSimError, FileNotFoundError):
    """The data root or a file inside it is missing; the message says how to point at or fetch the data."""


class SweepError(UptorSimError, ValueError):
    """A benchmark sweep cannot run or resume as asked: its output folder, its stored records, its tasks."""


class ConfigError(UptorSimError, ValueError):
    """An argument or setting is of the wrong type or outside its range; the message names it and what it takes."""


class ActionError(UptorSimError, ValueError):
    """An environment action is not a finite real vector of the action space's shape."""

"""Files shipped with the package: the robot model, the checkpoints and the scenario library.

The repository keeps them in its top-level ``assets/`` and ``scenarios/`` folders; the wheel ships
them inside the package as ``uptor_sim/_data/assets`` and ``uptor_sim/_data/scenarios`` (mapped in
by ``pyproject.toml``). Both are found from :func:`importlib.resources.files` of the package: inside
it in a wheel, beside it in an editable install. Every other module asks here for these files; a
missing folder (a broken installation) raises :class:`DataNotFoundError`, a missing file is the caller's to report.
"""

from __future__ import annotations

import functools
import importlib.resources
from pathlib import Path

from uptor_sim.errors import DataNotFoundError

__all__ = ["asset_path", "checkpoint_path", "scenario_path", "scenarios_dir", "suites_file"]


@functools.cache
def _folder(name: str) -> Path:
    """``assets`` or ``scenarios``: inside the installed package (a wheel), else beside it (an editable checkout)."""
    package = importlib.resources.files("uptor_sim")
    shipped = package.joinpath("_data", name)
    if shipped.is_dir():
        return Path(str(shipped))
    checkout = Path(str(package)).parent / name
    if checkout.is_dir():
        return checkout
    raise DataNotFoundError(
        f"the package data folder {name!r} is missing from this installation ({shipped}); reinstall"
    )


def asset_path(relative: str) -> Path:
    """A shipped asset by its path under ``assets/``, e.g. ``asset_path("robots/diffdrive.xml")``."""
    return _folder("assets") / relative


def checkpoint_path(name: str) -> Path:
    """A shipped checkpoint by file name, e.g. ``checkpoint_path("uptor_nav2s_compact.pt")``."""
    return _folder("assets") / "checkpoints" / name


def scenarios_dir() -> Path:
    """The folder of the shipped scenario library (``scenarios/*.yaml`` and ``suites.yaml``)."""
    return _folder("scenarios")


def scenario_path(name: str) -> Path:
    """A shipped scenario by name (``"crossing"`` or ``"crossing.yaml"``)."""
    return scenarios_dir() / (name if name.endswith(".yaml") else f"{name}.yaml")


def suites_file() -> Path:
    """The shipped suites file, ``suites.yaml``."""
    return scenarios_dir() / "suites.yaml"

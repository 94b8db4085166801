"""Shipped files are found through uptor_sim.resources, and the build configuration ships all of them."""

from __future__ import annotations

from pathlib import Path

import tomllib

import uptor_sim
from uptor_sim import resources
from uptor_sim.forecast.predictor import DEFAULT_CHECKPOINT
from uptor_sim.sim.robot import FOOTPRINT_RADIUS_M, ROBOT_HEIGHT_M, ROBOT_MJCF

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def test_shipped_files_resolve_to_existing_files() -> None:
    assert resources.asset_path("robots/diffdrive.xml") == ROBOT_MJCF and ROBOT_MJCF.is_file()
    assert resources.checkpoint_path("uptor_nav2s_compact.pt") == DEFAULT_CHECKPOINT and DEFAULT_CHECKPOINT.is_file()
    assert resources.suites_file().is_file()
    assert resources.scenario_path("crossing") == resources.scenario_path("crossing.yaml")
    assert resources.scenario_path("crossing").is_file()


def test_every_package_of_the_source_tree_is_listed_for_the_wheel() -> None:
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "uptor_sim").rglob("__init__.py")}
    assert on_disk == {p for p in listed if not p.startswith("uptor_sim._data")}
    mapped = PYPROJECT["tool"]["setuptools"]["package-dir"]
    assert mapped == {"uptor_sim._data.assets": "assets", "uptor_sim._data.scenarios": "scenarios"}


def test_package_data_patterns_cover_every_shipped_file() -> None:
    """Each file under assets/ and scenarios/ matches a package-data pattern of its folder's package."""
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]
    for top in ("assets", "scenarios"):
        for path in (REPO / top).rglob("*"):
            if path.is_file():
                package = ".".join(("uptor_sim._data", top, *path.parent.relative_to(REPO / top).parts))
                assert any(path.match(pattern) for pattern in patterns.get(package, [])), path


def test_version_lives_in_one_place() -> None:
    assert "version" not in PYPROJECT["project"]
    assert PYPROJECT["project"]["dynamic"] == ["version"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "uptor_sim.__version__"}
    assert uptor_sim.__version__.count(".") == 2


def test_robot_size_is_read_from_its_mjcf() -> None:
    assert (FOOTPRINT_RADIUS_M, ROBOT_HEIGHT_M) == (0.35, 0.35)  # chassis size="0.35 0.15" pos="0 0 0.2"

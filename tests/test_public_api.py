"""Every name the package lists as public resolves, and importing the package stays light."""

from __future__ import annotations

import subprocess
import sys

import uptor_sim


def test_every_public_name_resolves() -> None:
    missing = [name for name in uptor_sim.__all__ if getattr(uptor_sim, name, None) is None]
    assert missing == []


def test_import_does_not_load_torch_or_mujoco() -> None:
    code = "import sys, uptor_sim; print('torch' in sys.modules, 'mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_environment_is_registered_on_import() -> None:
    import gymnasium

    assert "uptor_sim/HumanNav-v0" in gymnasium.registry

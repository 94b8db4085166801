"""The clip cache never fails a load: damaged entries are parsed again, threads never share a temporary file,
and an unwritable cache folder is skipped."""

from __future__ import annotations

import shutil
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from uptor_sim import load_clip
from uptor_sim.motion.io import cache_dir

pytestmark = pytest.mark.data


@pytest.fixture
def source(data_root: Path, tmp_path: Path) -> Path:
    path = tmp_path / f"{tmp_path.name}_07_03.bvh"  # a stem of its own in the session-wide cache
    shutil.copy(data_root / "cmu/bvh/07/07_03.bvh", path)
    return path


def _entry(source: Path) -> Path:
    (entry,) = (cache_dir() / "clips").glob(f"{source.stem}-*.npz")
    return entry


def _empty(data: bytes) -> bytes:
    return b""


def _truncated(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _bit_flipped(data: bytes) -> bytes:
    middle = len(data) // 2  # inside the joints array: only the zip CRC can tell
    return data[:middle] + bytes([data[middle] ^ 0x10]) + data[middle + 1 :]


@pytest.mark.parametrize("damage", [_empty, _truncated, _bit_flipped], ids=["empty", "truncated", "bit-flipped"])
def test_a_damaged_entry_is_parsed_again_and_replaced(source: Path, damage) -> None:
    clip = load_clip(source)
    entry = _entry(source)
    entry.write_bytes(damage(entry.read_bytes()))
    for _ in range(2):  # the load that finds the damage, then one from the rewritten entry
        again = load_clip(source)
        np.testing.assert_array_equal(again.joints, clip.joints)
    assert load_clip(_entry(source)).num_frames == clip.num_frames  # the entry is whole again


def test_threads_populating_the_cache_never_collide(source: Path, tmp_path: Path) -> None:
    copies = [shutil.copy(source, tmp_path / f"{tmp_path.name}_{k}.bvh") for k in range(3)]
    with ThreadPoolExecutor(max_workers=8) as pool:
        clips = list(pool.map(lambda k: load_clip(copies[k % 3]), range(48)))
    assert {c.num_frames for c in clips} == {clips[0].num_frames}
    assert not list((cache_dir() / "clips").glob("*.tmp.npz"))  # no temporary file left behind


def test_an_unwritable_cache_folder_is_skipped(source: Path, tmp_path: Path, monkeypatch) -> None:
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("the cache folder cannot be created below a file")
    monkeypatch.setenv("UPTOR_SIM_CACHE", str(blocker / "cache"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clip = load_clip(source)
    assert clip.num_frames > 0
    assert any("clip cache not written" in str(w.message) for w in caught)

"""`load_clip` dispatch and the npz cache."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from uptor_sim import DataFormatError, DataNotFoundError, load_clip
from uptor_sim.motion.io import cache_dir, load_clip_npz, save_clip_npz

pytestmark = pytest.mark.data


def test_cache_gives_identical_clip_and_is_used(data_root: Path, tmp_path: Path) -> None:
    source = tmp_path / "cache_probe_07_01.bvh"
    shutil.copy(data_root / "cmu/bvh/07/07_01.bvh", source)
    first = load_clip(source)
    entries = list((cache_dir() / "clips").glob("cache_probe_07_01-*.npz"))
    assert len(entries) == 1
    second = load_clip(source)
    np.testing.assert_array_equal(first.joints, second.joints)
    np.testing.assert_array_equal(first.timestamps, second.timestamps)
    assert second.skeleton is first.skeleton and second.meta == first.meta
    # an edited file is parsed again, not served stale from the cache
    text = source.read_text().replace("8.8721 15.7511 -31.7081 3.7012", "9.8721 15.7511 -31.7081 3.7012", 1)
    source.write_text(text)
    os.utime(source, ns=(source.stat().st_atime_ns, source.stat().st_mtime_ns + 10**9))
    edited = load_clip(source)
    assert not np.array_equal(edited.joints, first.joints)


def test_options_are_part_of_the_cache_key(data_root: Path) -> None:
    path = data_root / "cmu/bvh/07/07_01.bvh"
    assert load_clip(path).num_frames + 1 == load_clip(path, drop_tpose=False).num_frames


def test_corrupt_cache_entry_is_replaced(data_root: Path) -> None:
    path = data_root / "cmu/bvh/07/07_02.bvh"
    clip = load_clip(path)
    for entry in (cache_dir() / "clips").glob("07_02-*.npz"):
        entry.write_bytes(b"not an npz")
    again = load_clip(path)
    np.testing.assert_array_equal(clip.joints, again.joints)


def test_npz_roundtrip_and_errors(data_root: Path, tmp_path: Path) -> None:
    clip = load_clip(data_root / "bandai/dataset-1_walk_normal_001.bvh")
    saved = save_clip_npz(clip, tmp_path / "clip.npz")
    back = load_clip(saved)
    np.testing.assert_array_equal(back.joints, clip.joints)
    assert back.skeleton.name == "bandai21"
    (tmp_path / "bad.npz").write_bytes(b"\x00" * 10)
    with pytest.raises(DataFormatError, match=r"bad\.npz: not a saved clip"):
        load_clip_npz(tmp_path / "bad.npz")
    with pytest.raises(DataNotFoundError, match="no such file"):
        load_clip(tmp_path / "missing.bvh")
    (tmp_path / "clip.xyz").write_text("1 2 3")
    with pytest.raises(DataFormatError, match=r"clip.xyz: unknown motion format '.xyz'"):
        load_clip(tmp_path / "clip.xyz")

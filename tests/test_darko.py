"""DARKO trial files: reading the published layout, exact round trips of any clip, and bad input."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from uptor_sim.errors import DataFormatError, DataNotFoundError
from uptor_sim.motion.clip import ClipMeta, MotionClip
from uptor_sim.motion.darko import REQUIRED_KEYS, load_darko, read_darko_yaml, save_darko
from uptor_sim.motion.io import load_clip
from uptor_sim.skeletons import get_skeleton

# A small skeleton in the published layout (no ``skeleton_name`` key, so it registers as "darko5").
_NAMES = ["pelvis", "spine", "head", "l_foot", "r_foot"]
_EDGES = [[0, 1], [1, 2], [0, 3], [0, 4]]


def _spec(**changes: object) -> dict:
    spec = {
        "_NMAJOR_JOINTS": len(_NAMES), "joint_names": _NAMES, "joint_edges": _EDGES,
        "bone_joint1_idx": [a for a, _ in _EDGES], "bone_joint2_idx": [b for _, b in _EDGES],
        "source_seq_len": 15, "target_seq_len": 30,
    }  # fmt: skip
    spec.update(changes)
    return spec


def _trial(rng: np.random.Generator, frames: int = 40) -> np.ndarray:
    """``[T, 2 + 3J]``: 16 Hz timestamps with jitter, a few interpolated frames, joints in metres."""
    times = np.cumsum(rng.uniform(0.05, 0.075, frames))
    flags = (rng.random(frames) < 0.2).astype(np.float64)
    joints = rng.normal(0.0, 0.5, (frames, 3 * len(_NAMES))) + np.tile([1.0, 2.0, 0.9], len(_NAMES))
    return np.concatenate([times[:, None], flags[:, None], joints], axis=1)


def _write(
    folder: Path, array: np.ndarray, *, split: str = "Train", trial: str = "11", spec: dict | None = None
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "darko.yaml").write_text(yaml.safe_dump(spec if spec is not None else _spec()))
    (folder / split).mkdir(exist_ok=True)
    np.save(folder / split / f"{trial}.npy", array)
    return folder / split / f"{trial}.npy"


def test_reads_the_published_layout(tmp_path: Path) -> None:
    array = _trial(np.random.default_rng(0))
    clip = load_darko(_write(tmp_path / "darko", array))
    assert clip.skeleton.name == "darko5" and clip.skeleton.names == tuple(_NAMES)
    assert clip.skeleton.parents == (-1, 0, 1, 0, 0)
    np.testing.assert_array_equal(clip.timestamps, array[:, 0])
    np.testing.assert_array_equal(clip.valid, array[:, 1] == 0)
    np.testing.assert_array_equal(clip.joints, array[:, 2:].reshape(-1, 5, 3).astype(np.float32))
    assert (clip.meta.source, clip.meta.trial) == ("darko", "11")


@pytest.mark.parametrize("split", ["Train", "Test", "train", "test"])
def test_yaml_is_found_in_the_parent_of_either_split_casing(tmp_path: Path, split: str) -> None:
    path = _write(tmp_path, _trial(np.random.default_rng(1)), split=split)
    assert load_darko(path).num_frames == 40


def test_yaml_beside_the_trial_or_given_explicitly(tmp_path: Path) -> None:
    array = _trial(np.random.default_rng(2))
    np.save(tmp_path / "7.npy", array)
    (tmp_path / "darko.yaml").write_text(yaml.safe_dump(_spec()))
    assert load_darko(tmp_path / "7.npy").num_frames == 40
    elsewhere = tmp_path / "meta" / "darko.yaml"
    elsewhere.parent.mkdir()
    (tmp_path / "darko.yaml").rename(elsewhere)
    with pytest.raises(DataNotFoundError, match=r"no darko\.yaml beside it"):
        load_darko(tmp_path / "7.npy")
    assert load_darko(tmp_path / "7.npy", yaml_path=elsewhere).num_frames == 40


def _assert_round_trip(clip: MotionClip, folder: Path, **options: str) -> MotionClip:
    path = save_darko(clip, folder, **options)
    back = load_darko(path)
    assert back.skeleton == clip.skeleton
    assert back.joints.dtype == np.float32 and np.array_equal(back.joints, clip.joints)
    assert np.array_equal(back.timestamps, clip.timestamps)
    assert np.array_equal(back.valid, clip.frame_valid)
    return back


def test_round_trip_of_a_synthetic_clip_with_per_joint_validity(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    valid = rng.random((25, 17)) > 0.05
    clip = MotionClip(
        joints=rng.normal(size=(25, 17, 3)).astype(np.float32),
        timestamps=np.sort(rng.uniform(0, 3, 25)) + np.arange(25) * 1e-3,
        skeleton=get_skeleton("nav17"),
        valid=valid,
        meta=ClipMeta(source="sim"),
    )
    path = tmp_path / "out" / "Test" / "3.npy"
    assert save_darko(clip, tmp_path / "out", trial="3", split="Test") == path
    back = _assert_round_trip(clip, tmp_path / "out", trial="3", split="Test")
    assert not back.valid.all() and np.array_equal(back.valid, valid.all(axis=1))
    array = np.load(path)
    assert array.shape == (25, 2 + 3 * 17) and set(np.unique(array[:, 1])) <= {0.0, 1.0}
    spec = read_darko_yaml(tmp_path / "out" / "darko.yaml")
    assert spec["_NMAJOR_JOINTS"] == 17 and spec["joint_names"][0] == "pelvis"
    assert (spec["source_seq_len"], spec["target_seq_len"]) == (15, 30)
    assert list(zip(spec["bone_joint1_idx"], spec["bone_joint2_idx"], strict=True)) == list(clip.skeleton.edges)


@pytest.mark.data
def test_round_trip_of_a_real_cmu_clip_and_its_nav17_view(data_root: Path, tmp_path: Path) -> None:
    clip = load_clip(data_root / "cmu" / "bvh" / "07" / "07_01.bvh", cache=False)
    valid = np.ones(clip.num_frames, dtype=bool)
    valid[10:14] = False
    clip = clip.replace(valid=valid)
    back = _assert_round_trip(clip, tmp_path / "cmu31", trial="701")
    assert back.skeleton.name == "cmu31"
    _assert_round_trip(clip.to_skeleton("nav17"), tmp_path / "nav17", trial="701")
    assert load_clip(tmp_path / "cmu31" / "Train" / "701.npy", cache=False).num_frames == clip.num_frames


def test_a_folder_holds_one_skeleton(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    nav = MotionClip(rng.normal(size=(5, 17, 3)), np.arange(5) / 16, get_skeleton("nav17"))
    save_darko(nav, tmp_path, trial="1")
    save_darko(nav, tmp_path, trial="2", split="Test")
    other = MotionClip(rng.normal(size=(5, 31, 3)), np.arange(5) / 16, get_skeleton("cmu31"))
    with pytest.raises(DataFormatError, match="describes another skeleton"):
        save_darko(other, tmp_path, trial="3")
    with pytest.raises(ValueError, match="split"):
        save_darko(nav, tmp_path, split="Val")
    with pytest.raises(ValueError, match="trial"):
        save_darko(nav, tmp_path, trial="../escape")


# --- bad input --------------------------------------------------------------------------------------


def _expect(tmp_path: Path, array: np.ndarray, pattern: str, spec: dict | None = None) -> None:
    path = _write(tmp_path, array, spec=spec)
    where = str(tmp_path / "darko.yaml") if spec is not None else str(path)
    with pytest.raises(DataFormatError, match=re.escape(where) + ".*" + re.escape(pattern)):
        load_darko(path)


def test_wrong_array_shapes(tmp_path: Path) -> None:
    array = _trial(np.random.default_rng(5))
    _expect(tmp_path, array[:, 0], "expected a 2-D array [T, 17]")
    _expect(tmp_path, array[None], "found shape (1, 40, 17)")
    _expect(tmp_path, array[:, :-1], "expected 17 columns (timestamp, interpolated flag, 3 x 5 joints")
    _expect(tmp_path, array[:0], "T >= 1")
    _expect(tmp_path, np.full((3, 17), "a"), "expected a numeric array")


def test_bad_flags_timestamps_and_values(tmp_path: Path) -> None:
    array = _trial(np.random.default_rng(6))
    flags = array.copy()
    flags[7, 1] = 0.5
    _expect(tmp_path, flags, "row 7, column 1 (interpolated flag): expected 0 or 1, found 0.5")
    times = array.copy()
    times[12, 0] = times[11, 0]
    _expect(tmp_path, times, "row 12, column 0 (timestamp): expected strictly increasing")
    nan = array.copy()
    nan[3, 9] = np.nan
    _expect(tmp_path, nan, "row 3, column 9: non-finite value")


@pytest.mark.parametrize("key", REQUIRED_KEYS)
def test_missing_yaml_keys(tmp_path: Path, key: str) -> None:
    spec = _spec()
    del spec[key]
    _expect(tmp_path, _trial(np.random.default_rng(7)), f"missing key(s) {key!r}", spec=spec)


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"_NMAJOR_JOINTS": "5"}, "key '_NMAJOR_JOINTS': expected an integer >= 1"),
        ({"_NMAJOR_JOINTS": 6}, "key 'joint_names': expected 6 names (_NMAJOR_JOINTS)"),
        ({"bone_joint2_idx": [1, 2, 3, 9]}, "key 'bone_joint2_idx': joint index out of range 0..4"),
        ({"bone_joint1_idx": [0, 1]}, "expected equal lengths, found 2 and 4"),
        ({"target_seq_len": 0}, "key 'target_seq_len': expected an integer >= 1"),
        ({"joint_edges": [[0, 1], [1, 2]]}, "key 'joint_edges': joint 'l_foot' is not connected to the root"),
    ],
)
def test_inconsistent_yaml(tmp_path: Path, changes: dict, pattern: str) -> None:
    _expect(tmp_path, _trial(np.random.default_rng(8)), pattern, spec=_spec(**changes))


def test_unreadable_files(tmp_path: Path) -> None:
    path = _write(tmp_path, _trial(np.random.default_rng(9)))
    path.write_bytes(b"not a numpy file")
    with pytest.raises(DataFormatError, match=re.escape(str(path)) + r".*not a readable \.npy"):
        load_darko(path)
    (tmp_path / "darko.yaml").write_text("- just\n- a list\n")
    with pytest.raises(DataFormatError, match="expected a mapping"):
        load_darko(path)

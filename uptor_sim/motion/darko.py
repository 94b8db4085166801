"""DARKO trial files: reader and writer of the layout the UPTor paper's data set is published in.

One ``.npy`` per trial, shape ``[T, 2 + 3*J]``: column 0 the timestamp in seconds, column 1 a flag
that is 1 where the frame was interpolated (missing in the sensor stream), then the J joints as
x, y, z in metres, z up. Trials sit in ``Train/`` and ``Test/`` (or ``train/``, ``test/``) beside a
``darko.yaml`` that names the joints (``_NMAJOR_JOINTS``, ``joint_names``, ``joint_edges``,
``bone_joint1_idx``, ``bone_joint2_idx``, ``source_seq_len``, ``target_seq_len``). The writer adds
an optional ``skeleton_name`` key so that any clip round-trips onto its own skeleton.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.errors import DataFormatError, DataNotFoundError
from uptor_sim.motion.clip import ClipMeta, MotionClip
from uptor_sim.skeletons import Skeleton, skeleton_from_darko_yaml

__all__ = ["DARKO_YAML", "REQUIRED_KEYS", "SPLITS", "find_darko_yaml", "load_darko", "read_darko_yaml", "save_darko"]

DARKO_YAML = "darko.yaml"
SPLITS = ("Train", "Test", "train", "test")
REQUIRED_KEYS = (
    "_NMAJOR_JOINTS",
    "joint_names",
    "joint_edges",
    "bone_joint1_idx",
    "bone_joint2_idx",
    "source_seq_len",
    "target_seq_len",
)


def find_darko_yaml(npy_path: str | Path) -> Path:
    """The ``darko.yaml`` beside a trial file or in its parent folder (trials live in ``Train/``, ``Test/``)."""
    npy_path = Path(npy_path)
    candidates = (npy_path.parent / DARKO_YAML, npy_path.parent.parent / DARKO_YAML)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise DataNotFoundError(f"{npy_path}: no {DARKO_YAML} beside it or in {npy_path.parent.parent}; pass yaml_path=")


def _int_key(path: Path, spec: dict[str, Any], key: str, minimum: int) -> int:
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise DataFormatError(f"{path}: key {key!r}: expected an integer >= {minimum}, found {value!r}")
    return value


def _index_list(path: Path, spec: dict[str, Any], key: str, num_joints: int) -> list[int]:
    value = spec[key]
    if not isinstance(value, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise DataFormatError(f"{path}: key {key!r}: expected a list of joint indices, found {value!r:.80}")
    if any(not 0 <= v < num_joints for v in value):
        raise DataFormatError(f"{path}: key {key!r}: joint index out of range 0..{num_joints - 1} in {value}")
    return value


def read_darko_yaml(path: str | Path) -> dict[str, Any]:
    """The checked contents of a ``darko.yaml``: every required key, joint count and index in range."""
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataNotFoundError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise DataFormatError(f"{path}: cannot read YAML ({exc})") from exc
    if not isinstance(spec, dict):
        raise DataFormatError(f"{path}: expected a mapping at the top level, found {type(spec).__name__}")
    missing = [key for key in REQUIRED_KEYS if key not in spec]
    if missing:
        raise DataFormatError(f"{path}: missing key(s) {', '.join(map(repr, missing))}")
    num_joints = _int_key(path, spec, "_NMAJOR_JOINTS", 1)
    names = spec["joint_names"]
    if not isinstance(names, list) or len(names) != num_joints or not all(isinstance(n, str) for n in names):
        raise DataFormatError(
            f"{path}: key 'joint_names': expected {num_joints} names (_NMAJOR_JOINTS), found {names!r:.80}"
        )
    first, second = (_index_list(path, spec, key, num_joints) for key in ("bone_joint1_idx", "bone_joint2_idx"))
    if len(first) != len(second):
        raise DataFormatError(
            f"{path}: keys 'bone_joint1_idx', 'bone_joint2_idx': expected equal lengths, found {len(first)} "
            f"and {len(second)}"
        )
    for key in ("source_seq_len", "target_seq_len"):
        _int_key(path, spec, key, 1)
    if not isinstance(spec.get("skeleton_name", ""), str):
        raise DataFormatError(f"{path}: key 'skeleton_name': expected a string, found {spec['skeleton_name']!r}")
    return spec


def _load_array(path: Path) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DataNotFoundError(f"{path}: no such file") from None
    except (OSError, ValueError, EOFError) as exc:
        raise DataFormatError(f"{path}: not a readable .npy array ({exc})") from None
    if not isinstance(array, np.ndarray) or not (
        np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)
    ):
        raise DataFormatError(f"{path}: expected a numeric array, found {getattr(array, 'dtype', type(array))}")
    return array


def _check_array(path: Path, array: np.ndarray, num_joints: int) -> None:
    """Shape ``[T, 2 + 3J]``, finite values, 0/1 flags in column 1, strictly increasing column 0."""
    columns = 2 + 3 * num_joints
    if array.ndim != 2 or array.shape[0] < 1:
        raise DataFormatError(f"{path}: expected a 2-D array [T, {columns}] with T >= 1, found shape {array.shape}")
    if array.shape[1] != columns:
        raise DataFormatError(
            f"{path}: expected {columns} columns (timestamp, interpolated flag, 3 x {num_joints} joints from "
            f"_NMAJOR_JOINTS), found {array.shape[1]}"
        )
    bad = ~np.isfinite(array)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataFormatError(f"{path}: row {row}, column {col}: non-finite value {array[row, col]}")
    flags = array[:, 1]
    not_flag = (flags != 0) & (flags != 1)
    if not_flag.any():
        row = int(np.argmax(not_flag))
        raise DataFormatError(f"{path}: row {row}, column 1 (interpolated flag): expected 0 or 1, found {flags[row]}")
    steps = np.diff(array[:, 0])
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 1
        raise DataFormatError(
            f"{path}: row {row}, column 0 (timestamp): expected strictly increasing seconds, found "
            f"{array[row - 1, 0]} then {array[row, 0]}"
        )


def load_darko(npy_path: str | Path, yaml_path: str | Path | None = None) -> MotionClip:
    """Read one DARKO trial; interpolated frames are marked invalid. ``yaml_path`` defaults to the nearby yaml."""
    npy_path = Path(npy_path)
    yaml_path = Path(yaml_path) if yaml_path is not None else find_darko_yaml(npy_path)
    spec = read_darko_yaml(yaml_path)
    num_joints = int(spec["_NMAJOR_JOINTS"])
    array = _load_array(npy_path)
    _check_array(npy_path, array, num_joints)
    skeleton = skeleton_from_darko_yaml(yaml_path, name=spec.get("skeleton_name") or f"darko{num_joints}")
    joints = array[:, 2:].reshape(array.shape[0], num_joints, 3).astype(np.float32)
    meta = ClipMeta(source="darko", trial=npy_path.stem, path=str(npy_path))
    return MotionClip(
        joints=joints, timestamps=array[:, 0].astype(np.float64), skeleton=skeleton, valid=array[:, 1] == 0, meta=meta
    )


def _yaml_spec(skeleton: Skeleton, source_seq_len: int, target_seq_len: int) -> dict[str, Any]:
    edges = [[int(p), int(c)] for p, c in skeleton.edges]
    return {
        "_NMAJOR_JOINTS": skeleton.num_joints,
        "joint_names": list(skeleton.names),
        "joint_edges": edges,
        "bone_joint1_idx": [p for p, _ in edges],
        "bone_joint2_idx": [c for _, c in edges],
        "source_seq_len": int(source_seq_len),
        "target_seq_len": int(target_seq_len),
        "skeleton_name": skeleton.name,
    }


def save_darko(
    clip: MotionClip,
    folder: str | Path,
    *,
    trial: str = "trial",
    split: str = "Train",
    source_seq_len: int = 15,
    target_seq_len: int = 30,
) -> Path:
    """Write ``clip`` as ``folder/<split>/<trial>.npy`` plus ``folder/darko.yaml``; returns the ``.npy`` path.

    Frames that are not fully valid get the interpolated flag. An existing ``darko.yaml`` must describe
    the same skeleton (one folder holds one skeleton); the published reader expects integer trial names.
    """
    import yaml

    folder = Path(folder)
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    if not trial or Path(trial).name != trial or trial in (".", ".."):
        raise ValueError(f"trial must be a plain file name, got {trial!r}")
    skeleton = clip.skeleton
    if skeleton.root != 0:
        raise DataFormatError(
            f"skeleton {skeleton.name!r}: root is joint {skeleton.root}; the DARKO layout roots the tree at joint 0"
        )
    spec = _yaml_spec(skeleton, source_seq_len, target_seq_len)
    yaml_path = folder / DARKO_YAML
    if yaml_path.is_file():
        known = read_darko_yaml(yaml_path)
        same = [known[k] for k in ("joint_names", "joint_edges")] == [spec[k] for k in ("joint_names", "joint_edges")]
        if not same:
            raise DataFormatError(f"{yaml_path}: describes another skeleton than {skeleton.name!r}; use a new folder")
    else:
        folder.mkdir(parents=True, exist_ok=True)
        yaml_path.write_text(yaml.safe_dump(spec, sort_keys=False, default_flow_style=None), encoding="utf-8")
    flags = (~clip.frame_valid).astype(np.float64)[:, None]
    joints = clip.joints.astype(np.float64).reshape(clip.num_frames, -1)
    array = np.concatenate([clip.timestamps[:, None], flags, joints], axis=1)
    target = folder / split / f"{trial}.npy"
    target.parent.mkdir(parents=True, exist_ok=True)
    np.save(target, array)
    return target

"""The BVH reader on real CMU and Bandai files, against a per-frame reference FK, and on bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uptor_sim import DataFormatError, load_clip
from uptor_sim.motion.bvh import CMU_UNIT_M, Y_UP_TO_Z_UP, forward_kinematics, load_bvh, parse_bvh

pytestmark = pytest.mark.data


def _euler(channels: tuple[str, ...], degrees: np.ndarray) -> np.ndarray:
    """Reference rotation: the product of elementary rotations in channel order (one frame)."""
    rot = np.eye(3)
    for name, angle in zip(channels, np.deg2rad(degrees), strict=True):
        c, s = np.cos(angle), np.sin(angle)
        axis = "XYZ".index(name[0])
        elementary = {
            0: [[1, 0, 0], [0, c, -s], [0, s, c]],
            1: [[c, 0, s], [0, 1, 0], [-s, 0, c]],
            2: [[c, -s, 0], [s, c, 0], [0, 0, 1]],
        }[axis]
        rot = rot @ np.asarray(elementary)
    return rot


def _reference_fk(path: Path, frame: int) -> np.ndarray:
    """Textbook FK for one frame, node by node, with position channels replacing the OFFSET's axes."""
    motion = parse_bvh(path)
    values = motion.values[frame]
    rot, pos, col = [], [], 0
    for node in motion.joints:
        offset = np.asarray(node.offset, dtype=float)
        rot_channels = tuple(c for c in node.channels if c.endswith("rotation"))
        rot_values = []
        for name in node.channels:
            if name.endswith("position"):
                offset["XYZ".index(name[0])] = values[col]
            else:
                rot_values.append(values[col])
            col += 1
        local = _euler(rot_channels, np.asarray(rot_values))
        if node.parent < 0:
            rot.append(local)
            pos.append(offset)
        else:
            rot.append(rot[node.parent] @ local)
            pos.append(pos[node.parent] + rot[node.parent] @ offset)
    return np.asarray(pos)


@pytest.mark.parametrize("relative", ["cmu/bvh/07/07_01.bvh", "bandai/dataset-1_walk_normal_001.bvh",
                                      "cmu/asf_amc/16_15.bvh"])  # fmt: skip
def test_vectorised_fk_matches_reference(data_root: Path, relative: str) -> None:
    path = data_root / relative
    positions = forward_kinematics(parse_bvh(path))
    for frame in (0, 7, 100):
        np.testing.assert_allclose(positions[frame], _reference_fk(path, frame), atol=1e-9)


def test_all_cmu_bvh_load_with_plausible_scale(data_root: Path) -> None:
    files = sorted((data_root / "cmu" / "bvh").glob("*/*.bvh"))
    assert len(files) == 98
    total = 0
    for path in files:
        clip = load_bvh(path)
        total += clip.num_frames + 1  # + the dropped T-pose
        assert clip.skeleton.name == "cmu31"
        assert clip.rate_hz == pytest.approx(120.0)
        assert clip.joints.dtype == np.float32 and clip.timestamps[0] == 0.0
        lengths = clip.bone_lengths()
        assert np.ptp(lengths, axis=0).max() < 1e-3, path
    assert total == 121_380


def test_all_bandai_bvh_load(data_root: Path) -> None:
    files = sorted((data_root / "bandai").glob("*.bvh"))
    assert len(files) > 100
    for path in files:
        clip = load_bvh(path)
        assert clip.skeleton.name == "bandai21"
        assert clip.rate_hz == pytest.approx(30.0)
        assert np.ptp(clip.bone_lengths(), axis=0).max() < 1e-3, path


def test_cmu_tpose_dropped_and_units(data_root: Path) -> None:
    path = data_root / "cmu/bvh/07/07_01.bvh"
    raw = parse_bvh(path)
    clip = load_bvh(path)
    assert clip.num_frames == raw.values.shape[0] - 1
    kept = load_bvh(path, drop_tpose=False)
    np.testing.assert_allclose(kept.joints[1:], clip.joints, atol=1e-6)
    root_raw = raw.values[1, :3] @ Y_UP_TO_Z_UP.T * CMU_UNIT_M
    np.testing.assert_allclose(clip.joints[0, 0], root_raw, atol=1e-6)


def test_standing_pelvis_height_and_speeds(data_root: Path) -> None:
    walk = load_bvh(data_root / "cmu/bvh/07/07_01.bvh")
    assert 0.8 <= np.median(walk.root_trajectory()[:, 2]) <= 1.2
    walks = [load_bvh(p) for p in sorted((data_root / "cmu/bvh/08").glob("08_0[1-9].bvh"))]
    assert all(0.8 <= c.speed().mean() <= 1.9 for c in walks)
    assert 0.8 <= walk.speed().mean() <= 1.9


def test_bandai_bone_offsets_not_doubled(data_root: Path) -> None:
    clip = load_bvh(data_root / "bandai/dataset-1_walk_normal_001.bvh")
    femur = clip.bone_lengths()[0, clip.skeleton.edges.index((clip.skeleton.index("UpperLeg_L"),
                                                               clip.skeleton.index("LowerLeg_L")))]  # fmt: skip
    assert 0.3 < femur < 0.55
    assert 0.8 <= np.median(clip.root_trajectory()[:, 2]) <= 1.2


def test_unknown_source_needs_units(data_root: Path) -> None:
    path = data_root / "cmu/asf_amc/16_15.bvh"
    with pytest.raises(DataFormatError, match=r"units_m=.*cm"):
        load_bvh(path)
    with pytest.raises(DataFormatError, match="tall"):
        load_bvh(path, units_m=1.0)
    clip = load_bvh(path, units_m=0.01)
    assert clip.skeleton.num_joints == 29 and clip.num_frames == 471


# --- bad input ---------------------------------------------------------------------------------


def _cmu_text(data_root: Path) -> str:
    return (data_root / "cmu/bvh/07/07_01.bvh").read_text()


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda t: "", "empty file"),
        (lambda t: t[: t.index("MOTION") - 200], "MOTION"),
        (lambda t: t[: len(t) // 2], r"expected 96 values per frame, found \d+ \(truncated"),
        (lambda t: t[: t.rindex("\n", 0, len(t) // 2)], r"declares 317 frames, found"),
        (lambda t: t.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 4 Zrotation Yrotation Xrotation", 1),
         "CHANNELS: declared 4"),
        (lambda t: t.replace("Frames: 317", "Frames: 400"), "declares 400 frames"),
        (lambda t: t.replace("Frames: 317", "Frames: many"), "Frames: expected a int"),
        (lambda t: t.replace("-21.1091", "abc", 1), r"bad.bvh:189: motion data: expected a number, found 'abc'"),
        (lambda t: t.replace("OFFSET 2.36836 -6.50702 0.00000", "OFFSET 2.36836 -6.50702"), "OFFSET: expected 3"),
        (lambda t: t.replace("Xrotation", "Wrotation", 1), "CHANNELS: expected distinct"),
    ],
)  # fmt: skip
def test_bad_bvh_raises_named_error(data_root: Path, tmp_path: Path, mutate, message: str) -> None:
    bad = tmp_path / "bad.bvh"
    bad.write_text(mutate(_cmu_text(data_root)))
    with pytest.raises(DataFormatError, match=message) as info:
        load_clip(bad, cache=False)
    assert str(bad) in str(info.value)


def test_row_with_missing_values_names_its_line(data_root: Path, tmp_path: Path) -> None:
    lines = _cmu_text(data_root).splitlines()
    row = lines.index("MOTION") + 10
    lines[row] = " ".join(lines[row].split()[:-3])
    bad = tmp_path / "short_row.bvh"
    bad.write_text("\n".join(lines))
    with pytest.raises(
        DataFormatError, match=rf"short_row.bvh:{row + 1}: motion data: expected 96 values per frame, found 93"
    ):
        load_bvh(bad)


@st.composite
def _mutations(draw: st.DrawFn) -> list[tuple[str, int, str]]:
    tokens = ["", "}", "{", "nan", "1e999", "x", "JOINT", "-", "..", "CHANNELS 2", "End Site", "MOTION", "Frames: 0"]
    kinds = ["delete", "duplicate", "replace", "truncate", "token"]
    ops = st.tuples(st.sampled_from(kinds), st.integers(0, 10**6), st.sampled_from(tokens))
    return draw(st.lists(ops, min_size=1, max_size=4))


def _apply(text: str, mutations: list[tuple[str, int, str]]) -> str:
    lines = text.splitlines()
    for op, position, token in mutations:
        if not lines:
            break
        i = position % len(lines)
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "replace":
            lines[i] = token
        elif op == "truncate":
            text = "\n".join(lines)
            lines = text[: position % max(len(text), 1)].splitlines()
        else:
            words = lines[i].split() or [""]
            words[position % len(words)] = token
            lines[i] = " ".join(words)
    return "\n".join(lines)


@settings(max_examples=80, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=_mutations())
def test_mutated_bvh_only_raises_data_format_error(data_root: Path, tmp_path: Path, mutations) -> None:
    text = _cmu_text(data_root)
    short = "\n".join(text.splitlines()[: text.splitlines().index("MOTION") + 3 + 30]).replace(
        "Frames: 317", "Frames: 30"
    )
    bad = tmp_path / "mutated.bvh"
    bad.write_text(_apply(short, mutations))
    try:
        load_bvh(bad, units_m=CMU_UNIT_M)
    except DataFormatError as exc:
        assert "mutated.bvh" in str(exc)

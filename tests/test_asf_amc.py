"""ASF/AMC reader: the CMU skeleton and motion, Acclaim semantics on small hand-made files, bad input."""

from __future__ import annotations

import re
from contextlib import AbstractContextManager
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uptor_sim.errors import DataFormatError
from uptor_sim.motion.asf_amc import INCH_M, load_amc, load_asf
from uptor_sim.motion.bvh import load_bvh
from uptor_sim.motion.clip import MotionClip

# --- the real CMU files ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cmu_dir(data_root: Path) -> Path:
    return data_root / "cmu" / "asf_amc"


@pytest.fixture(scope="module")
def amc_clip(cmu_dir: Path) -> MotionClip:
    return load_amc(cmu_dir / "16_15.amc", cmu_dir / "16.asf")


@pytest.mark.data
def test_asf_parses_the_cmu_skeleton(cmu_dir: Path) -> None:
    asf = load_asf(cmu_dir / "16.asf")
    assert asf.name == "VICON"
    assert (asf.units_length, asf.angle_unit) == (0.45, "deg")
    assert asf.metres_per_unit == pytest.approx(0.056444, abs=1e-6)
    assert asf.root.order == ("TX", "TY", "TZ", "RX", "RY", "RZ") and asf.root.axis_order == "XYZ"
    assert len(asf.bones) == 30
    femur = asf.bone("lfemur")
    assert femur.parent == "lhipjoint" and femur.dof == ("rx", "ry", "rz") and femur.axis_order == "XYZ"
    np.testing.assert_allclose(femur.direction, [0.34202, -0.939693, 0.0])
    np.testing.assert_allclose(np.rad2deg(femur.axis_rad), [0.0, 0.0, 20.0])
    assert asf.bone("lfoot").dof == ("rx", "rz") and asf.bone("lhipjoint").dof == ()
    assert asf.skeleton().name == "cmu_asf31"


@pytest.mark.data
def test_amc_loads_as_cmu_asf31_in_metres_z_up(amc_clip: MotionClip) -> None:
    assert amc_clip.skeleton.name == "cmu_asf31"
    assert amc_clip.num_frames == 471 and amc_clip.rate_hz == pytest.approx(120.0)
    assert amc_clip.timestamps[0] == 0.0
    assert (amc_clip.meta.source, amc_clip.meta.subject, amc_clip.meta.trial) == ("cmu", "16", "16_15")
    # Root position of frame 1 ("root 1.22935 17.2598 -26.9208"): y up becomes z up, -z becomes y.
    np.testing.assert_allclose(amc_clip.joints[0, 0], np.array([1.22935, 26.9208, 17.2598]) * INCH_M / 0.45, 1e-5)
    pelvis_height = amc_clip.joints[:, 0, 2] - amc_clip.joints[:, :, 2].min(axis=1)
    assert 0.8 < np.median(pelvis_height) < 1.2
    lengths = amc_clip.bone_lengths()
    assert np.ptp(lengths, axis=0).max() < 1e-3
    assert 0.8 < amc_clip.speed().mean() < 1.9  # a walk


@pytest.mark.data
def test_amc_agrees_with_the_bvh_conversion_within_1cm(cmu_dir: Path, amc_clip: MotionClip) -> None:
    """Every joint the two files share, within 1 cm, on every frame the converter kept as it was.

    The converter that wrote ``16_15.bvh`` kept every 4th frame and interpolated the three between:
    on frames 0, 4, 8, ... all 29 shared joints agree to 0.01 mm, while on the others the limbs
    below a bone with an ``axis`` pre-rotation differ (by up to 42 cm on frames 1-3, where the AMC's
    left arm jumps from an all-zero pose that the BVH smooths over). The root, spine, neck, head,
    clavicles and the joints they carry are untouched there and agree on every frame.
    """
    bvh = load_bvh(cmu_dir / "16_15.bvh", units_m=0.01, drop_tpose=False)
    shared = [name for name in bvh.skeleton.names if name in amc_clip.skeleton]
    assert len(shared) == 29 and set(amc_clip.skeleton.names) - set(shared) == {"lhipjoint", "rhipjoint"}
    assert bvh.num_frames == amc_clip.num_frames
    ours = amc_clip.joints[:, [amc_clip.skeleton.index(n) for n in shared]]
    theirs = bvh.joints[:, [bvh.skeleton.index(n) for n in shared]]
    error_m = np.linalg.norm(ours - theirs, axis=-1)
    assert error_m[::4].max() < 0.01
    untouched = [shared.index(n) for n in shared if n in _ABOVE_THE_LIMBS]
    assert error_m[:, untouched].max() < 0.01
    assert np.median(error_m) < 0.01


_ABOVE_THE_LIMBS = (
    "root", "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head",
    "lclavicle", "rclavicle", "lhumerus", "rhumerus", "lfemur", "rfemur",
)  # fmt: skip


@pytest.mark.data
def test_units_override_scales_every_position(cmu_dir: Path, amc_clip: MotionClip) -> None:
    metres = load_amc(cmu_dir / "16_15.amc", units_m=0.01)  # the sibling 16.asf is found by the subject
    np.testing.assert_allclose(metres.joints, amc_clip.joints * (0.01 / (INCH_M / 0.45)), rtol=1e-5, atol=1e-6)


# --- Acclaim semantics on small hand-made files ------------------------------------------------------


def _asf(bones: str, *, root: str = "order TX TY TZ RX RY RZ\n axis XYZ", units: str = "length 1.0\n angle deg",
         hierarchy: str = "root a\n a b") -> str:  # fmt: skip
    return (f":version 1.10\n:name toy\n:units\n {units}\n:root\n {root}\n position 0 0 0\n orientation 0 0 0\n"
            f":bonedata\n{bones}:hierarchy\n begin\n {hierarchy}\n end\n")  # fmt: skip


def _bone(name: str, *, direction: str = "1 0 0", length: float = 1.0, axis: str = "0 0 0 XYZ", dof: str = "") -> str:
    dof_line = f"  dof {dof}\n" if dof else ""
    return f" begin\n  name {name}\n  direction {direction}\n  length {length}\n  axis {axis}\n{dof_line} end\n"


def _load(tmp_path: Path, asf_text: str, amc_text: str) -> MotionClip:
    (tmp_path / "toy.asf").write_text(asf_text)
    (tmp_path / "toy_1.amc").write_text(amc_text)
    return load_amc(tmp_path / "toy_1.amc", tmp_path / "toy.asf", units_m=1.0)


def _end_of_a(tmp_path: Path, dof: str, values: str, axis: str = "0 0 0 XYZ") -> np.ndarray:
    """World (z-up) position of the end of bone ``a`` (the joint ``b``) after one frame of ``values``."""
    asf = _asf(_bone("a", dof=dof, axis=axis) + _bone("b"))
    clip = _load(tmp_path, asf, f":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\na {values}\n")
    return clip.joints[0, clip.skeleton.index("b")]


def test_rotation_dofs_apply_in_dof_order(tmp_path: Path) -> None:
    # +x rotated 90 deg about z points along +y (y up), which is +z in the z-up world.
    np.testing.assert_allclose(_end_of_a(tmp_path, "rz", "90"), [0, 0, 1], atol=1e-6)
    # rx then rz: x is unmoved by rx, then goes to +y (world +z).
    np.testing.assert_allclose(_end_of_a(tmp_path, "rx rz", "90 90"), [0, 0, 1], atol=1e-6)
    # rz then rx: x goes to +y, then rx turns +y into +z (ASF), which is world -y.
    np.testing.assert_allclose(_end_of_a(tmp_path, "rz rx", "90 90"), [0, -1, 0], atol=1e-6)


def test_axis_prerotation_is_conjugated(tmp_path: Path) -> None:
    # axis 0 0 90: the bone's local x is ASF +y, so "rx 90" turns about +y: +x goes to -z (ASF), world +y.
    np.testing.assert_allclose(_end_of_a(tmp_path, "rx", "90", axis="0 0 90 XYZ"), [0, 1, 0], atol=1e-6)
    # The rest pose is the direction, whatever the axis.
    np.testing.assert_allclose(_end_of_a(tmp_path, "rx", "0", axis="10 20 30 ZYX"), [1, 0, 0], atol=1e-6)


def test_translation_and_length_dofs(tmp_path: Path) -> None:
    np.testing.assert_allclose(_end_of_a(tmp_path, "l", "0.5"), [1.5, 0, 0], atol=1e-6)
    np.testing.assert_allclose(_end_of_a(tmp_path, "ty", "2"), [1, 0, 2], atol=1e-6)


def test_root_order_axis_radians_units_and_custom_skeleton(tmp_path: Path) -> None:
    asf = _asf(_bone("a") + _bone("b"), root="order RY TX TY TZ\n axis XYZ", units="length 0.5\n angle rad")
    (tmp_path / "toy.asf").write_text(asf)
    (tmp_path / "toy_1.amc").write_text(f":RADIANS\n1\nroot {np.pi / 2} 1 2 3\n2\nroot 0 1 2 4\n")
    clip = load_amc(tmp_path / "toy_1.amc", tmp_path / "toy.asf", rate_hz=10.0)
    assert clip.skeleton.name == "toy" and clip.skeleton.names == ("root", "a", "b")
    np.testing.assert_allclose(clip.timestamps, [0.0, 0.1])
    unit = INCH_M / 0.5
    np.testing.assert_allclose(clip.joints[:, 0], np.array([[1, -3, 2], [1, -4, 2]]) * unit, atol=1e-7)
    # Joint a sits on the root; bone a ends at joint b. RY 90 deg (given in radians) turns +x into -z
    # (ASF), which is world +y.
    np.testing.assert_allclose(clip.joints[:, 1], clip.joints[:, 0])
    np.testing.assert_allclose(clip.joints[0, 2] - clip.joints[0, 1], [0, 1 * unit, 0], atol=1e-7)
    np.testing.assert_allclose(clip.joints[1, 2] - clip.joints[1, 1], [1 * unit, 0, 0], atol=1e-7)


def test_bones_may_come_in_any_order_within_a_frame(tmp_path: Path) -> None:
    asf = _asf(_bone("a", dof="rz") + _bone("b", dof="rz"))
    clip = _load(tmp_path, asf, "1\nroot 0 0 0 0 0 0\na 90\nb 0\n2\nb 0\nroot 0 0 0 0 0 0\na 90\n")
    np.testing.assert_allclose(clip.joints[0], clip.joints[1])


# --- bad input: each error names the file and the line --------------------------------------------


def _raises_at(path: Path, line: int, pattern: str) -> AbstractContextManager:
    """Expect a DataFormatError whose message starts with ``<path>:<line>:`` and contains ``pattern``."""
    return pytest.raises(DataFormatError, match=re.escape(f"{path}:{line}: ") + ".*" + re.escape(pattern))


def _toy_files(tmp_path: Path) -> tuple[str, str]:
    asf = _asf(_bone("a", dof="rx ry") + _bone("b"))
    amc = ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2\n2\nroot 0 0 0 0 0 0\na 3 4\n"
    (tmp_path / "toy.asf").write_text(asf)
    return asf, amc


@pytest.mark.parametrize(
    ("amc", "line", "pattern"),
    [
        (":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2\n2\nroot 0 0 0 0 0 0\n", 6, "expected 2 bone lines"),
        (":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2\n2\nroot 0 0 0 0 0 0\na 3", 8, "expected 2 values"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\na 1 x2\n", 4, "expected a number, found 'x2'"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\na 1 nan\n", 4, "non-finite"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2\nc 3\n", 5, "unknown bone 'c'"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2 3\n", 4, "bone 'a': expected 2 values, found 3"),
        (":DEGREES\n1\nroot 0 0 0 0 0\na 1 2\n", 3, "bone 'root': expected 6 values, found 5"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\n", 2, "no line for a"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2\n3\nroot 0 0 0 0 0 0\na 1 2\n", 5, "expected frame 2, found 3"),
        (":DEGREES\n1\nroot 0 0 0 0 0 0\na 1 2\n2\nroot 0 0 0 0 0 0\nroot 0 0 0 0 0 0\n", 6, "frame 1 has 'a'"),
        (":SECONDS\n1\nroot 0 0 0 0 0 0\na 1 2\n", 1, "expected one of :FULLY-SPECIFIED"),
        (":DEGREES\n", 1, "no frames"),
        ("", 1, "empty file"),
    ],
    ids=["truncated-frame", "truncated-line", "non-numeric", "nan", "unknown-bone", "value-count", "root-count",
         "missing-bone", "frame-numbers", "duplicate-bone", "header", "no-frames", "empty"],
)  # fmt: skip
def test_bad_amc_names_file_and_line(tmp_path: Path, amc: str, line: int, pattern: str) -> None:
    _toy_files(tmp_path)
    (tmp_path / "toy_1.amc").write_text(amc)
    with _raises_at(tmp_path / "toy_1.amc", line, pattern):
        load_amc(tmp_path / "toy_1.amc", tmp_path / "toy.asf")


@pytest.mark.parametrize(
    ("edit", "line", "pattern"),
    [
        (lambda t: t.replace(":root", ":rooot"), 6, "unknown section ':rooot'"),
        (lambda t: t[: t.index(":hierarchy")], 24, "missing section ':hierarchy'"),
        (lambda t: t[: t.index(":bonedata")], 10, "missing section ':bonedata'"),
        (lambda t: t.replace(" order TX TY TZ RX RY RZ\n", ""), 6, ":root: missing 'order'"),
        (lambda t: t.replace("direction 1 0 0", "direction 1 0", 1), 14, "'direction': expected 3 finite numbers"),
        (lambda t: t.replace("length 1.0\n  axis", "length one\n  axis", 1), 15, "'length': expected 1 numbers"),
        (lambda t: t.replace("dof rx ry", "dof rx rw"), 17, "'dof': expected distinct values"),
        (lambda t: t.replace("axis 0 0 0 XYZ", "axis 0 0 0 XYX", 1), 16, "expected an axis order"),
        (lambda t: t.replace("  name b\n", ""), 19, "bone block without 'name'"),
        (lambda t: t.replace(" a b\n", ""), 25, "bones without a parent: b"),
        (lambda t: t.replace(" a b\n", " a b\n b a\n"), 29, "bone 'a' has two parents"),
        (lambda t: t.replace(" end\n", "", 1), 18, "'begin' inside a bone block"),
        (lambda t: "", 1, "missing section ':root' (reached an empty file)"),
    ],
    ids=["unknown-section", "no-hierarchy", "no-bonedata", "no-order", "direction", "length", "dof", "axis-order",
         "no-name", "orphan", "two-parents", "no-end", "empty"],
)  # fmt: skip
def test_bad_asf_names_file_and_line(tmp_path: Path, edit, line: int, pattern: str) -> None:
    asf, _ = _toy_files(tmp_path)
    (tmp_path / "toy.asf").write_text(edit(asf))
    with _raises_at(tmp_path / "toy.asf", line, pattern):
        load_asf(tmp_path / "toy.asf")


# --- property: mutated real files raise DataFormatError or load, never anything else ----------------

_GARBAGE = ("x", "1e999", "nan", "--", ":", "root", "begin", "end", "lfemur", "#", "(", "9999999999", "٣", "²", ";")


@pytest.fixture(scope="module")
def real_texts(data_root: Path) -> tuple[str, str]:
    folder = data_root / "cmu" / "asf_amc"
    amc_lines = (folder / "16_15.amc").read_text().splitlines(keepends=True)
    frames = [i for i, line in enumerate(amc_lines) if line.strip().isdigit()]
    return (folder / "16.asf").read_text(), "".join(amc_lines[: frames[40]])  # header and 40 frames


@st.composite
def _mutated(draw: st.DrawFn, text: str) -> str:
    lines = text.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(("delete", "duplicate", "replace", "truncate", "garbage", "number")))
        i = draw(st.integers(0, max(len(lines) - 1, 0)))
        if not lines:
            break
        if kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "replace":
            lines[i] = lines[draw(st.integers(0, len(lines) - 1))]
        elif kind == "truncate":
            joined = "".join(lines)
            lines = joined[: draw(st.integers(0, len(joined)))].splitlines(keepends=True)
        else:
            tokens = lines[i].split()
            at = draw(st.integers(0, len(tokens)))
            token = draw(st.sampled_from(_GARBAGE))
            if kind == "number" and tokens:
                tokens[min(at, len(tokens) - 1)] = token
            else:
                tokens.insert(at, token)
            lines[i] = " ".join(tokens) + "\n"
    return "".join(lines)


@pytest.mark.data
@settings(max_examples=60, deadline=2000, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_files_raise_only_data_format_errors(real_texts: tuple[str, str], tmp_path_factory, data) -> None:
    asf_text, amc_text = real_texts
    which = data.draw(st.sampled_from(("asf", "amc", "both")))
    if which in ("asf", "both"):
        asf_text = data.draw(_mutated(asf_text))
    if which in ("amc", "both"):
        amc_text = data.draw(_mutated(amc_text))
    folder = tmp_path_factory.mktemp("mutated")
    (folder / "16.asf").write_text(asf_text)
    (folder / "16_15.amc").write_text(amc_text)
    try:
        clip = load_amc(folder / "16_15.amc", folder / "16.asf")
    except DataFormatError as exc:
        assert str(folder) in str(exc)
    else:
        assert clip.num_frames >= 1 and np.isfinite(clip.joints).all()

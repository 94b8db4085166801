"""ASF/AMC reader (the Acclaim format of the CMU database): skeleton, motion and vectorised FK.

Semantics (the Acclaim format's, as CMU's files use them):

- ``:units length L`` means one ASF length unit is ``1/L`` inch (CMU's 0.45 gives 0.056444 m);
  ``angle deg|rad`` is the unit of the ASF's angles, ``:DEGREES``/``:RADIANS`` that of the AMC's.
- A bone's ``axis a b c XYZ`` defines its local frame ``C`` (rotations applied in the given order,
  so ``XYZ`` is ``C = Rz(c) Ry(b) Rx(a)``). An AMC line gives the bone's ``dof`` values in ``dof``
  order; the rotations, applied in that order, make ``M``, and the bone's transform relative to its
  parent is ``L = C M C^-1``. ``direction * length`` is the bone vector in the rest pose, in world
  coordinates, so a bone's end is its start plus ``G @ (direction * length)`` with ``G`` the product
  of the ``L`` from the root down. Translation dofs ``tx ty tz`` move the end in the bone's rotated
  local frame and ``l`` lengthens the bone.
- The root takes ``order`` (e.g. ``TX TY TZ RX RY RZ``) values per frame; its rest ``position`` is
  replaced axis by axis by the translation values, and its ``orientation`` (in ``axis`` order) plays
  the part of ``C``.

The output clip places joint ``X`` at the start of bone ``X`` (where it attaches to its parent), the
convention of BVH files converted from ASF, and the root joint at the root position; metres, z up.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uptor_sim.errors import DataFormatError, DataNotFoundError
from uptor_sim.motion.bvh import Y_UP_TO_Z_UP
from uptor_sim.motion.clip import ClipMeta, MotionClip
from uptor_sim.skeletons import Skeleton, get_skeleton

__all__ = ["AsfBone", "AsfRoot", "AsfSkeleton", "load_amc", "load_asf"]

INCH_M = 0.0254
_AXES = {"x": 0, "y": 1, "z": 2}
_BONE_DOFS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_ROOT_DOFS = ("TX", "TY", "TZ", "RX", "RY", "RZ")
_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata", ":hierarchy", ":skin")
_AMC_KEYWORDS = (":FULLY-SPECIFIED", ":DEGREES", ":RADIANS")


@dataclass(frozen=True, eq=False)
class AsfBone:
    """One ASF bone: rest direction (world axes), length (ASF units), local axis frame, dofs and parent."""

    name: str
    parent: str
    direction: np.ndarray
    length: float
    axis_rad: np.ndarray
    axis_order: str
    dof: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class AsfRoot:
    """The ASF root: the AMC value order, the orientation's axis order, rest position and orientation."""

    order: tuple[str, ...]
    axis_order: str
    position: np.ndarray
    orientation_rad: np.ndarray


@dataclass(frozen=True, eq=False)
class AsfSkeleton:
    """A parsed ASF file: units, root and bones (in file order, each knowing its parent)."""

    name: str
    units_length: float
    angle_unit: str
    root: AsfRoot
    bones: tuple[AsfBone, ...]
    path: str

    @property
    def metres_per_unit(self) -> float:
        """Metres per ASF length unit: ``1/length`` inch."""
        return INCH_M / self.units_length

    def bone(self, name: str) -> AsfBone:
        """The bone called ``name``; raises ``KeyError`` naming the file if absent."""
        for bone in self.bones:
            if bone.name == name:
                return bone
        raise KeyError(f"{self.path}: no bone {name!r}")

    def skeleton(self) -> Skeleton:
        """The joint tree (root, then one joint per bone): ``cmu_asf31`` when the bones match it."""
        names = ("root", *(b.name for b in self.bones))
        parent_of = {b.name: b.parent for b in self.bones}
        cmu = get_skeleton("cmu_asf31")
        if set(names) == set(cmu.names) and all(
            parent_of[n] == cmu.names[p] for n, p in zip(cmu.names, cmu.parents, strict=True) if p >= 0
        ):
            return cmu
        index = {n: i for i, n in enumerate(names)}
        return Skeleton(self.name, names, (-1, *(index[b.parent] for b in self.bones)))


# --- ASF --------------------------------------------------------------------------------------------


def _error(path: Path, line: int | None, message: str) -> DataFormatError:
    return DataFormatError(f"{path}:{line}: {message}" if line is not None else f"{path}: {message}")


def _numbers(path: Path, line: int, key: str, tokens: list[str], count: int) -> np.ndarray:
    """Exactly ``count`` finite numbers from ``tokens``."""
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise _error(path, line, f"{key!r}: expected {count} numbers, found {' '.join(tokens)!r}") from None
    if values.size != count or not np.isfinite(values).all():
        raise _error(path, line, f"{key!r}: expected {count} finite numbers, found {' '.join(tokens)!r}")
    return values


def _axis_order(path: Path, line: int, key: str, token: str) -> str:
    """A rotation order such as ``XYZ``: each of X, Y, Z once."""
    if sorted(token.upper()) != ["X", "Y", "Z"]:
        raise _error(path, line, f"{key!r}: expected an axis order such as XYZ, found {token!r}")
    return token.upper()


def _split_sections(path: Path, lines: list[str]) -> dict[str, tuple[int, list[str], list[tuple[int, list[str]]]]]:
    """Group the ASF's lines by ``:section``: {name: (line, inline tokens, [(line, tokens), ...])}."""
    sections: dict[str, tuple[int, list[str], list[tuple[int, list[str]]]]] = {}
    current: list[tuple[int, list[str]]] | None = None
    for number, raw in enumerate(lines, start=1):
        tokens = raw.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if tokens[0].startswith(":"):
            key = tokens[0].lower()
            if key not in _SECTIONS:
                raise _error(path, number, f"unknown section {tokens[0]!r}; expected one of {', '.join(_SECTIONS)}")
            if key in sections:
                raise _error(path, number, f"section {key!r} appears twice (first at line {sections[key][0]})")
            current = []
            sections[key] = (number, tokens[1:], current)
        elif current is None:
            raise _error(path, number, f"expected a ':section' keyword, found {raw.strip()[:40]!r}")
        else:
            current.append((number, tokens))
    for key in (":root", ":bonedata", ":hierarchy"):
        if key not in sections:
            found = "an empty file" if not sections else "the end of the file"
            raise _error(path, max(len(lines), 1), f"missing section {key!r} (reached {found})")
    return sections


def _parse_units(path: Path, body: list[tuple[int, list[str]]]) -> tuple[float, str]:
    length, angle = 1.0, "deg"
    for number, tokens in body:
        key = tokens[0].lower()
        if key == "length":
            length = float(_numbers(path, number, "length", tokens[1:], 1)[0])
            if length <= 0:
                raise _error(path, number, f"'length': expected a positive unit multiplier, found {length}")
        elif key == "angle":
            if len(tokens) != 2 or tokens[1].lower()[:3] not in ("deg", "rad"):
                raise _error(path, number, f"'angle': expected 'deg' or 'rad', found {' '.join(tokens[1:])!r}")
            angle = tokens[1].lower()[:3]
        elif key != "mass":
            raise _error(path, number, f":units: expected mass, length or angle, found {tokens[0]!r}")
    return length, angle


def _parse_root(path: Path, start: int, body: list[tuple[int, list[str]]], angle_scale: float) -> AsfRoot:
    fields: dict[str, tuple[int, list[str]]] = {}
    for number, tokens in body:
        key = tokens[0].lower()
        if key not in ("order", "axis", "position", "orientation"):
            raise _error(path, number, f":root: expected order, axis, position or orientation, found {tokens[0]!r}")
        fields[key] = (number, tokens[1:])
    for key in ("order", "axis"):
        if key not in fields:
            raise _error(path, start, f":root: missing {key!r}")
    number, order = fields["order"]
    order = [t.upper() for t in order]
    if not order or len(set(order)) != len(order) or not set(order) <= set(_ROOT_DOFS):
        raise _error(path, number, f"'order': expected distinct values of {' '.join(_ROOT_DOFS)}, found {order}")
    number, axis = fields["axis"]
    if len(axis) != 1:
        raise _error(path, number, f"'axis': expected one axis order such as XYZ, found {' '.join(axis)!r}")
    position, orientation = np.zeros(3), np.zeros(3)
    if "position" in fields:
        position = _numbers(path, fields["position"][0], "position", fields["position"][1], 3)
    if "orientation" in fields:
        orientation = _numbers(path, fields["orientation"][0], "orientation", fields["orientation"][1], 3)
    return AsfRoot(tuple(order), _axis_order(path, number, "axis", axis[0]), position, orientation * angle_scale)


def _parse_bones(path: Path, body: list[tuple[int, list[str]]], angle_scale: float) -> list[dict]:
    """The ``begin ... end`` blocks of ``:bonedata`` as fields (with the block's ``line``), values checked."""
    blocks: list[dict] = []
    fields: dict | None = None
    in_limits = False
    for number, tokens in body:
        key = tokens[0].lower()
        if key == "begin":
            if fields is not None:
                raise _error(path, number, "'begin' inside a bone block (missing 'end')")
            fields, in_limits = {"line": number}, False
            continue
        if fields is None:
            raise _error(path, number, f":bonedata: expected 'begin', found {tokens[0]!r}")
        if key == "end":
            blocks.append(_check_bone(path, fields))
            fields = None
        elif key in ("id", "bodymass", "cofmass"):
            in_limits = False
        elif key == "name":
            if len(tokens) != 2:
                raise _error(path, number, f"'name': expected one bone name, found {' '.join(tokens[1:])!r}")
            fields["name"] = tokens[1]
        elif key == "direction":
            fields["direction"] = _numbers(path, number, "direction", tokens[1:], 3)
        elif key == "length":
            fields["length"] = float(_numbers(path, number, "length", tokens[1:], 1)[0])
        elif key == "axis":
            fields["axis"] = _numbers(path, number, "axis", tokens[1:4], 3) * angle_scale
            if len(tokens) != 5:
                raise _error(path, number, f"'axis': expected 3 angles and an order, found {' '.join(tokens[1:])!r}")
            fields["axis_order"] = _axis_order(path, number, "axis", tokens[4])
        elif key == "dof":
            dof = tuple(t.lower() for t in tokens[1:])
            if not dof or len(set(dof)) != len(dof) or not set(dof) <= set(_BONE_DOFS):
                raise _error(path, number, f"'dof': expected distinct values of {' '.join(_BONE_DOFS)}, found {dof}")
            fields["dof"] = dof
        elif key == "limits" or (in_limits and tokens[0].startswith("(")):
            in_limits = True
        else:
            raise _error(path, number, f"unexpected {tokens[0]!r} in a bone block")
    if fields is not None:
        raise _error(path, fields["line"], "bone block without 'end' (truncated file?)")
    return blocks


def _check_bone(path: Path, fields: dict) -> dict:
    for key in ("name", "direction", "length", "axis"):
        if key not in fields:
            raise _error(path, fields["line"], f"bone block without {key!r}")
    if fields["length"] < 0:
        raise _error(path, fields["line"], f"bone {fields['name']!r}: negative length {fields['length']}")
    if fields["name"] == "root":
        raise _error(path, fields["line"], "a bone may not be called 'root'")
    return fields


def _parse_hierarchy(path: Path, start: int, body: list[tuple[int, list[str]]], bones: set[str]) -> dict[str, str]:
    """``{child: parent}`` from the ``begin ... end`` block of ``:hierarchy``, checked to be one tree."""
    if not body or body[0][1] != ["begin"]:
        raise _error(path, body[0][0] if body else start, ":hierarchy: expected 'begin'")
    parent_of: dict[str, str] = {}
    closed = False
    for number, tokens in body[1:]:
        if closed:
            raise _error(path, number, f":hierarchy: unexpected {tokens[0]!r} after 'end'")
        if tokens == ["end"]:
            closed = True
            continue
        parent, children = tokens[0], tokens[1:]
        if parent != "root" and parent not in bones:
            raise _error(path, number, f":hierarchy: unknown bone {parent!r}")
        if not children:
            raise _error(path, number, f":hierarchy: {parent!r} is listed without children")
        for child in children:
            if child not in bones:
                raise _error(path, number, f":hierarchy: unknown bone {child!r}")
            if child in parent_of:
                raise _error(path, number, f":hierarchy: bone {child!r} has two parents")
            parent_of[child] = parent
    if not closed:
        raise _error(path, body[-1][0], ":hierarchy: missing 'end' (truncated file?)")
    orphans = sorted(bones - set(parent_of))
    if orphans:
        raise _error(path, start, f":hierarchy: bones without a parent: {', '.join(orphans)}")
    for bone in bones:
        seen = set()
        while bone != "root":
            if bone in seen:
                raise _error(path, start, f":hierarchy: cycle through bone {bone!r}")
            seen.add(bone)
            bone = parent_of[bone]
    return parent_of


def load_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF skeleton file, checking every section, value count and the hierarchy."""
    path = Path(path)
    text = _read_text(path)
    sections = _split_sections(path, text.splitlines())
    length, angle = _parse_units(path, sections[":units"][2]) if ":units" in sections else (1.0, "deg")
    angle_scale = np.pi / 180.0 if angle == "deg" else 1.0
    root = _parse_root(path, sections[":root"][0], sections[":root"][2], angle_scale)
    blocks = _parse_bones(path, sections[":bonedata"][2], angle_scale)
    names = [fields["name"] for fields in blocks]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise _error(path, sections[":bonedata"][0], f":bonedata: bone names defined twice: {', '.join(duplicates)}")
    if not blocks:
        raise _error(path, sections[":bonedata"][0], ":bonedata: no bones")
    parent_of = _parse_hierarchy(path, sections[":hierarchy"][0], sections[":hierarchy"][2], set(names))
    bones = tuple(
        AsfBone(
            name=f["name"],
            parent=parent_of[f["name"]],
            direction=f["direction"],
            length=f["length"],
            axis_rad=f["axis"],
            axis_order=f["axis_order"],
            dof=f.get("dof", ()),
        )
        for f in blocks
    )
    name_section = sections.get(":name")
    name = name_section[1][0] if name_section and name_section[1] else path.stem
    return AsfSkeleton(name, length, angle, root, bones, str(path))


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="strict")
    except FileNotFoundError:
        raise DataNotFoundError(f"{path}: no such file") from None
    except UnicodeDecodeError as exc:
        raise _error(path, None, f"not a text file ({exc.reason} at byte {exc.start})") from None


# --- AMC --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _AmcFrames:
    """The AMC's motion: ``values[name] [T, n]`` per bone (file angle units) and the frame numbers."""

    values: dict[str, np.ndarray]
    frame_numbers: np.ndarray
    degrees: bool | None


def _parse_amc(path: Path, text: str, dof_counts: dict[str, int]) -> _AmcFrames:
    """Split the AMC into frames by its frame-number lines and into bones by name, then parse in bulk."""
    lines = np.array(text.replace("\t", " ").splitlines(), dtype=str)
    if lines.size == 0:
        raise _error(path, 1, "empty file (expected AMC frames)")
    stripped = np.char.strip(lines)
    kept = np.flatnonzero((np.char.str_len(stripped) > 0) & ~np.char.startswith(stripped, "#"))
    body, line_no = stripped[kept], kept + 1
    is_frame = np.char.isdecimal(body)
    if not is_frame.any():
        raise _error(path, lines.size, "no frames (expected lines with a frame number, then one line per bone)")
    first = int(np.argmax(is_frame))
    degrees = _amc_header(path, body[:first], line_no[:first])
    body, line_no, is_frame = body[first:], line_no[first:], is_frame[first:]
    frames = np.flatnonzero(is_frame)
    numbers = _frame_numbers(path, body[frames], line_no[frames])
    sizes = np.diff(np.append(frames, body.size)) - 1
    if sizes[0] == 0 or np.any(sizes != sizes[0]):
        bad = 0 if sizes[0] == 0 else int(np.argmax(sizes != sizes[0]))
        raise _error(
            path,
            int(line_no[frames[bad]]),
            f"frame {numbers[bad]}: expected {max(sizes[0], 1)} bone "
            f"lines as in frame {numbers[0]}, found {sizes[bad]}",
        )
    num_frames, per_frame = frames.size, int(sizes[0])
    rows = body[~is_frame].reshape(num_frames, per_frame)
    rows_line = line_no[~is_frame].reshape(num_frames, per_frame)
    parts = np.char.partition(rows, " ")
    names, rest = parts[..., 0], parts[..., 2]
    order = np.argsort(names, axis=1, kind="stable")
    names, rest, rows_line = (np.take_along_axis(a, order, axis=1) for a in (names, rest, rows_line))
    _check_bone_names(path, names, rows_line, numbers, dof_counts)
    values = {
        str(name): _bone_values(path, str(name), rest[:, k], rows_line[:, k], dof_counts[str(name)])
        for k, name in enumerate(names[0])
    }
    return _AmcFrames(values, numbers, degrees)


def _amc_header(path: Path, lines: np.ndarray, line_no: np.ndarray) -> bool | None:
    """Check the keywords before the first frame; True for ``:DEGREES``, False for ``:RADIANS``, else None."""
    degrees = None
    for line, number in zip(lines, line_no, strict=True):
        keyword = str(line).upper()
        if keyword not in _AMC_KEYWORDS:
            raise _error(
                path,
                int(number),
                f"expected one of {', '.join(_AMC_KEYWORDS)} or a frame number, found {str(line)[:40]!r}",
            )
        if keyword != ":FULLY-SPECIFIED":
            degrees = keyword == ":DEGREES"
    return degrees


def _frame_numbers(path: Path, tokens: np.ndarray, line_no: np.ndarray) -> np.ndarray:
    """The frame numbers, checked to count up by one."""
    too_long = np.char.str_len(tokens) > 9
    if too_long.any():
        bad = int(np.argmax(too_long))
        raise _error(path, int(line_no[bad]), f"frame number {str(tokens[bad])[:20]!r}: too large")
    try:
        numbers = tokens.astype(np.int64)
    except ValueError:
        bad = next((i for i, t in enumerate(tokens.tolist()) if not t.isascii()), 0)
        raise _error(path, int(line_no[bad]), f"frame number {str(tokens[bad])!r}: not an ASCII integer") from None
    step = np.flatnonzero(np.diff(numbers) != 1)
    if step.size:
        bad = int(step[0]) + 1
        raise _error(path, int(line_no[bad]), f"expected frame {numbers[bad - 1] + 1}, found {numbers[bad]}")
    return numbers


def _check_bone_names(
    path: Path, names: np.ndarray, rows_line: np.ndarray, numbers: np.ndarray, dof_counts: dict[str, int]
) -> None:
    """Every frame lists the same bones, each once, all known to the ASF, with the root and every moving bone."""
    differs = np.any(names != names[0], axis=1)
    if differs.any():
        frame = int(np.argmax(differs))
        col = int(np.argmax(names[frame] != names[0]))
        raise _error(
            path,
            int(rows_line[frame, col]),
            f"frame {numbers[frame]}: bone {str(names[frame, col])!r} where frame {numbers[0]} has "
            f"{str(names[0, col])!r}",
        )
    first = [str(n) for n in names[0]]
    for k, name in enumerate(first):
        if name not in dof_counts:
            raise _error(path, int(rows_line[0, k]), f"unknown bone {name!r} (not in the ASF)")
        if k and name == first[k - 1]:
            raise _error(path, int(rows_line[0, k]), f"frame {numbers[0]}: bone {name!r} listed twice")
    missing = sorted(n for n, count in dof_counts.items() if count and n not in first)
    if missing:
        raise _error(path, int(rows_line[0, 0]) - 1, f"frame {numbers[0]}: no line for {', '.join(missing)}")


def _bone_values(path: Path, name: str, rest: np.ndarray, rows_line: np.ndarray, count: int) -> np.ndarray:
    """``[T, count]`` values of one bone from its ``T`` lines, all parsed in one numpy call."""
    tokens = np.array(" ; ".join([*rest.tolist(), ""]).split(), dtype=str)
    separators = np.flatnonzero(tokens == ";")
    expected = np.arange(1, rest.size + 1) * (count + 1) - 1
    if separators.size != expected.size or np.any(separators != expected):
        found = np.diff(np.append(-1, separators)) - 1
        bad = min(int(np.argmax(found != count)) if np.any(found != count) else separators.size, rest.size - 1)
        raise _error(
            path,
            int(rows_line[bad]),
            f"bone {name!r}: expected {count} values, found {found[bad] if bad < found.size else 'other'}",
        )
    numbers = tokens[tokens != ";"]
    try:
        values = numbers.astype(np.float64).reshape(rest.size, count)
    except ValueError:
        bad = next((i for i, t in enumerate(numbers.tolist()) if not _is_number(t)), 0)
        raise _error(
            path, int(rows_line[bad // count]), f"bone {name!r}: expected a number, found {str(numbers[bad])[:40]!r}"
        ) from None
    finite = np.isfinite(values).all(axis=1)
    if not finite.all():
        raise _error(path, int(rows_line[np.argmin(finite)]), f"bone {name!r}: non-finite value")
    return values


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


# --- forward kinematics -------------------------------------------------------------------------------


def _axis_rotation(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """``[T, 3, 3]`` right-handed rotations about ``axis`` (x, y or z) by ``angle_rad [T]``."""
    i = _AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    rotation = np.zeros((angle_rad.shape[0], 3, 3))
    rotation[:, i, i] = 1.0
    rotation[:, j, j], rotation[:, k, k] = c, c
    rotation[:, j, k], rotation[:, k, j] = -s, s
    return rotation


def _euler(angles_rad: np.ndarray, axes: str) -> np.ndarray:
    """``[T, 3, 3]`` rotation applying ``angles_rad[:, i]`` about ``axes[i]`` in order (first one innermost)."""
    rotation = np.broadcast_to(np.eye(3), (angles_rad.shape[0], 3, 3))
    for i, axis in enumerate(axes.lower()):
        rotation = _axis_rotation(axis, angles_rad[:, i]) @ rotation
    return rotation


def _rotation_dofs(dof: tuple[str, ...], values: np.ndarray, angle_scale: float) -> np.ndarray:
    """``[T, 3, 3]`` product of a bone's (or the root's) rotation dofs, applied in dof order."""
    cols = [i for i, d in enumerate(dof) if d.lower().startswith("r")]
    axes = "".join(dof[i][1] for i in cols)
    return _euler(values[:, cols] * angle_scale, axes)


def _dof_column(dof: tuple[str, ...], values: np.ndarray, name: str) -> np.ndarray:
    """``[T]`` values of dof ``name``, zeros when the bone lacks it."""
    return values[:, dof.index(name)] if name in dof else np.zeros(values.shape[0])


def _positions(asf: AsfSkeleton, frames: _AmcFrames, skeleton: Skeleton) -> np.ndarray:
    """``[T, J, 3]`` joint positions in ASF units and axes; one batched step per bone, none per frame."""
    num_frames = frames.frame_numbers.size
    degrees = frames.degrees if frames.degrees is not None else asf.angle_unit == "deg"
    angle_scale = np.pi / 180.0 if degrees else 1.0
    root_values = frames.values["root"]
    translation = np.repeat(asf.root.position[None], num_frames, axis=0)
    for k, dof in enumerate(asf.root.order):
        if dof.startswith("T"):
            translation[:, _AXES[dof[1].lower()]] = root_values[:, k]
    c_root = _euler(asf.root.orientation_rad[None], asf.root.axis_order)
    global_rot = {"root": c_root @ _rotation_dofs(asf.root.order, root_values, angle_scale) @ c_root.swapaxes(1, 2)}
    end = {"root": translation}
    joints = np.empty((num_frames, skeleton.num_joints, 3))
    for j in skeleton.topological_order:
        name = skeleton.names[j]
        if name == "root":
            joints[:, j] = translation
            continue
        bone = asf.bone(name)
        values = frames.values.get(name, np.zeros((num_frames, len(bone.dof))))
        c = _euler(bone.axis_rad[None], bone.axis_order)
        local = c @ _rotation_dofs(bone.dof, values, angle_scale) @ c.swapaxes(1, 2)
        global_rot[name] = global_rot[bone.parent] @ local
        shift = np.stack([_dof_column(bone.dof, values, f"t{axis}") for axis in "xyz"], axis=1) @ c[0].T
        vector = bone.direction * (bone.length + _dof_column(bone.dof, values, "l"))[:, None] + shift
        joints[:, j] = end[bone.parent]
        end[name] = end[bone.parent] + np.einsum("tij,tj->ti", global_rot[name], vector)
    return joints


def load_amc(
    path: str | Path,
    asf: AsfSkeleton | str | Path | None = None,
    *,
    units_m: float | None = None,
    rate_hz: float = 120.0,
) -> MotionClip:
    """Read an AMC motion (with its ASF; default: ``<subject>.asf`` or the only ``.asf`` beside it) into a clip.

    ``units_m`` (metres per ASF length unit) overrides the ASF's ``:units length``; frames are
    ``1 / rate_hz`` apart, the first at t = 0. Output: metres, z up, skeleton ``cmu_asf31`` for CMU files.
    """
    path = Path(path)
    if rate_hz <= 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    skeleton_asf = asf if isinstance(asf, AsfSkeleton) else load_asf(asf if asf is not None else _sibling_asf(path))
    dof_counts = {"root": len(skeleton_asf.root.order), **{b.name: len(b.dof) for b in skeleton_asf.bones}}
    frames = _parse_amc(path, _read_text(path), dof_counts)
    skeleton = skeleton_asf.skeleton()
    scale = skeleton_asf.metres_per_unit if units_m is None else float(units_m)
    joints = (_positions(skeleton_asf, frames, skeleton) @ Y_UP_TO_Z_UP.T) * scale
    match = re.fullmatch(r"(\d+)_(\d+)", path.stem)
    meta = ClipMeta(source="cmu", subject=match.group(1) if match else "", trial=path.stem, path=str(path))
    timestamps = np.arange(frames.frame_numbers.size) / rate_hz
    return MotionClip(joints=joints.astype(np.float32), timestamps=timestamps, skeleton=skeleton, meta=meta)


def _sibling_asf(path: Path) -> Path:
    """The ASF beside an AMC: ``<subject>.asf`` for ``<subject>_<trial>.amc``, else the folder's only ``.asf``."""
    named = path.with_name(f"{path.stem.partition('_')[0]}.asf")
    if named.is_file():
        return named
    candidates = sorted(path.parent.glob("*.asf"))
    if len(candidates) == 1:
        return candidates[0]
    raise DataNotFoundError(
        f"{path}: no ASF skeleton given and {len(candidates)} .asf files beside it; pass asf=<path to the .asf>"
    )

"""BVH reader: any channel count and order per joint, End Sites, any rotation order; vectorised FK.

The header is parsed line by line (it is small); the motion section, which is
nearly all of the file, goes through numpy's C parser in one call. Forward
kinematics runs over all frames at once, one batched step per tree depth.
Output is in metres, world z up (BVH files are y up: ``(x, y, z) -> (x, -z, y)``).
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from uptor_sim.errors import DataFormatError

if TYPE_CHECKING:
    from uptor_sim.motion.clip import MotionClip

__all__ = ["CMU_UNIT_M", "Y_UP_TO_Z_UP", "BvhJoint", "BvhMotion", "forward_kinematics", "load_bvh", "parse_bvh"]

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation taking y-up coordinates to z-up ones: ``(x, y, z) -> (x, -z, y)``."""

_AXES = {"X": 0, "Y": 1, "Z": 2}
_CHANNEL_KINDS = {f"{axis}{kind}" for axis in "XYZ" for kind in ("position", "rotation")}


@dataclass(frozen=True)
class BvhJoint:
    """One node of the BVH hierarchy (``end_site`` nodes carry no channels)."""

    name: str
    parent: int
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    end_site: bool = False


@dataclass(frozen=True)
class BvhMotion:
    """A parsed BVH file: its hierarchy, the channel values ``[T, C]`` and the frame interval."""

    path: Path
    joints: tuple[BvhJoint, ...]
    values: np.ndarray
    frame_time_s: float


def _fail(path: Path, line: int | None, message: str) -> DataFormatError:
    where = f"{path}:{line}" if line is not None else str(path)
    return DataFormatError(f"{where}: {message}")


def _numbers(path: Path, line_no: int, tokens: list[str], count: int, what: str) -> tuple[float, ...]:
    if len(tokens) != count:
        raise _fail(path, line_no, f"{what}: expected {count} numbers, found {len(tokens)} ({' '.join(tokens)!r})")
    try:
        values = tuple(float(t) for t in tokens)
    except ValueError:
        raise _fail(path, line_no, f"{what}: expected numbers, found {' '.join(tokens)!r}") from None
    if not all(np.isfinite(values)):
        raise _fail(path, line_no, f"{what}: non-finite value in {' '.join(tokens)!r}")
    return values


def _parse_hierarchy(path: Path, lines: list[str]) -> tuple[list[BvhJoint], int]:
    """Parse the HIERARCHY section; returns the joints and the index of the line after it."""
    joints: list[BvhJoint] = []
    stack: list[int] = []  # indices of the open joints
    pending: dict[str, object] | None = None  # the joint whose braces are open but not yet complete
    line_no = 0
    for line_no, raw in enumerate(lines, start=1):
        tokens = raw.split()
        if not tokens:
            continue
        key = tokens[0]
        if key == "HIERARCHY":
            continue
        if key == "MOTION":
            if stack or pending is not None:
                raise _fail(path, line_no, "MOTION before the hierarchy's braces were closed")
            if not joints:
                raise _fail(path, line_no, "no ROOT joint before MOTION")
            return joints, line_no
        if key in ("ROOT", "JOINT"):
            if (key == "ROOT") != (not joints) or len(tokens) != 2:
                raise _fail(path, line_no, f"unexpected {raw.strip()!r} (one ROOT first, then JOINT <name>)")
            if pending is not None:
                raise _fail(path, line_no, f"{key} before the previous joint's OFFSET and CHANNELS")
            pending = {"name": tokens[1], "end_site": False, "line": line_no}
        elif key == "End" and len(tokens) == 2 and tokens[1] == "Site":
            if pending is not None or not stack:
                raise _fail(path, line_no, "End Site outside a joint")
            pending = {"name": f"{joints[stack[-1]].name}_end", "end_site": True, "line": line_no, "channels": ()}
        elif key == "{":
            if pending is None or "open" in pending:
                raise _fail(path, line_no, "'{' without a joint")
            pending["open"] = True
        elif key == "}":
            if pending is not None:
                joints.append(_finish_joint(path, pending, stack))
                pending = None
                if joints[-1].end_site:
                    continue
                stack.append(len(joints) - 1)
            if not stack:
                raise _fail(path, line_no, "unbalanced '}'")
            stack.pop()
        elif key == "OFFSET":
            if pending is None or "open" not in pending:
                raise _fail(path, line_no, "OFFSET outside a joint")
            pending["offset"] = _numbers(path, line_no, tokens[1:], 3, "OFFSET")
            if pending["end_site"]:
                continue
        elif key == "CHANNELS":
            if pending is None or pending["end_site"] or "offset" not in pending:
                raise _fail(path, line_no, "CHANNELS must follow a joint's OFFSET")
            pending["channels"] = _channels(path, line_no, tokens)
            joints.append(_finish_joint(path, pending, stack))
            stack.append(len(joints) - 1)
            pending = None
        else:
            raise _fail(path, line_no, f"unexpected keyword {key!r} in HIERARCHY")
    raise _fail(path, line_no or None, "file ends before MOTION (truncated or not a BVH file)")


def _channels(path: Path, line_no: int, tokens: list[str]) -> tuple[str, ...]:
    try:
        count = int(tokens[1]) if len(tokens) > 1 else -1
    except ValueError:
        count = -1
    names = tuple(tokens[2:])
    if count < 0 or count != len(names):
        raise _fail(path, line_no, f"CHANNELS: declared {tokens[1] if len(tokens) > 1 else 'no'} count, "
                                   f"found {len(names)} channel names")  # fmt: skip
    unknown = [n for n in names if n not in _CHANNEL_KINDS]
    if unknown or len(set(names)) != len(names):
        raise _fail(path, line_no, f"CHANNELS: expected distinct X/Y/Z position/rotation names, found {names}")
    return names


def _finish_joint(path: Path, pending: dict[str, object], stack: list[int]) -> BvhJoint:
    if "offset" not in pending:
        raise _fail(path, int(pending["line"]), f"joint {pending['name']!r} has no OFFSET")  # type: ignore[arg-type]
    return BvhJoint(
        name=str(pending["name"]),
        parent=stack[-1] if stack else -1,
        offset=pending["offset"],  # type: ignore[arg-type]
        channels=tuple(pending.get("channels", ())),  # type: ignore[arg-type]
        end_site=bool(pending["end_site"]),
    )


def parse_bvh(path: str | Path, text: str | None = None) -> BvhMotion:
    """Parse a BVH file (or its ``text``) into hierarchy and channel values, checking every count."""
    path = Path(path)
    if text is None:
        try:
            text = path.read_text(encoding="utf-8", errors="strict")
        except UnicodeDecodeError as exc:
            raise _fail(path, None, f"not a text file ({exc.reason} at byte {exc.start})") from None
    if not text.strip():
        raise _fail(path, None, "empty file")
    motion_at = text.find("MOTION")
    if motion_at < 0:
        raise _fail(path, None, "no MOTION section (truncated or not a BVH file)")
    header_lines = text[:motion_at].splitlines()
    joints, _ = _parse_hierarchy(path, [*header_lines, "MOTION"])
    rest = text[motion_at:].split("\n", 3)
    first_line = len(header_lines) + 1
    if len(rest) < 3:
        raise _fail(path, first_line, "MOTION section without 'Frames:' and 'Frame Time:' lines")
    num_frames = _header_value(path, first_line + 1, rest[1], "Frames:", int)
    frame_time_s = _header_value(path, first_line + 2, rest[2], "Frame Time:", float)
    if num_frames < 1 or not (0 < frame_time_s < 10):
        raise _fail(path, first_line + 1, f"expected Frames >= 1 and 0 < Frame Time < 10 s, "
                                          f"found {num_frames} and {frame_time_s}")  # fmt: skip
    num_channels = sum(len(j.channels) for j in joints)
    values = _parse_values(path, rest[3] if len(rest) > 3 else "", first_line + 3, num_frames, num_channels)
    return BvhMotion(path=path, joints=tuple(joints), values=values, frame_time_s=frame_time_s)


def _header_value(path: Path, line_no: int, line: str, label: str, kind: type) -> float:
    if not line.strip().startswith(label):
        raise _fail(path, line_no, f"expected {label!r}, found {line.strip()[:40]!r}")
    token = line.strip()[len(label) :].strip()
    try:
        return kind(token)
    except ValueError:
        raise _fail(path, line_no, f"{label} expected a {kind.__name__}, found {token!r}") from None


def _parse_values(path: Path, body: str, first_line: int, num_frames: int, num_channels: int) -> np.ndarray:
    """The ``[T, C]`` channel values, with the line of any malformed row in the error."""
    if num_channels == 0:
        raise _fail(path, None, "the hierarchy declares no channels")
    rows = min(num_frames, body.count("\n") + 1)  # a huge Frames count must not size an allocation: the lines do
    try:
        values = np.loadtxt(io.StringIO(body), dtype=np.float64, ndmin=2, max_rows=rows + 1)
    except ValueError as exc:
        raise _row_error(path, exc, first_line, num_channels) from None
    if values.shape[0] != num_frames:
        raise _fail(path, first_line + values.shape[0], f"Frames: declares {num_frames} frames, found "
                                                         f"{values.shape[0]} (truncated or extra data)")  # fmt: skip
    if values.shape[1] != num_channels:
        raise _fail(path, first_line, f"motion data: expected {num_channels} values per frame (the hierarchy's "
                                      f"channels), found {values.shape[1]}")  # fmt: skip
    if not np.isfinite(values).all():
        row = int(np.argmax(~np.isfinite(values).all(axis=1)))
        raise _fail(path, first_line + row, "motion data: non-finite value")
    return values


def _row_error(path: Path, exc: ValueError, first_line: int, num_channels: int) -> DataFormatError:
    """Restate numpy's parse error with the file line, what was expected and what was found."""
    text = str(exc)
    row = re.search(r"row (\d+)", text)
    changed = re.search(r"changed from (\d+) to (\d+)", text)
    if changed and row:  # numpy counts this row from 1
        return _fail(path, first_line + int(row.group(1)) - 1,
                     f"motion data: expected {num_channels} values per frame, found {changed.group(2)} "
                     "(truncated file or malformed row)")  # fmt: skip
    value = re.search(r"could not convert string '([^']*)'", text)
    line = first_line + int(row.group(1)) if row else None  # numpy counts this row from 0
    if value:
        return _fail(path, line, f"motion data: expected a number, found {value.group(1)!r}")
    return _fail(path, line, f"motion data: {text.splitlines()[0][:200]}")


def _rotation_channels(motion: BvhMotion) -> tuple[np.ndarray, np.ndarray]:
    """Per node and rotation slot (in channel order): the value column (-1 for none) and the axis index."""
    nodes = motion.joints
    slots = max(1, max(sum(c.endswith("rotation") for c in j.channels) for j in nodes))
    columns = np.full((len(nodes), slots), -1)
    axes = np.zeros((len(nodes), slots), dtype=np.int64)
    col = 0
    for n, node in enumerate(nodes):
        slot = 0
        for name in node.channels:
            if name.endswith("rotation"):
                columns[n, slot], axes[n, slot] = col, _AXES[name[0]]
                slot += 1
            col += 1
    return columns, axes


def _rotate_columns(rot: np.ndarray, axis: int, cos: np.ndarray, sin: np.ndarray) -> None:
    """In place, ``rot <- rot @ R_axis(angle)`` for ``rot [n, 3, 3, T]``: only two columns change."""
    j, k = (axis + 1) % 3, (axis + 2) % 3
    col_j, col_k = rot[:, :, j].copy(), rot[:, :, k]
    rot[:, :, j] = cos * col_j + sin * col_k
    rot[:, :, k] = cos * col_k - sin * col_j


def _position_channels(motion: BvhMotion) -> np.ndarray:
    """``[N, 3]`` the value column of each node's position channel per axis (-1 for none)."""
    columns = np.full((len(motion.joints), 3), -1)
    col = 0
    for n, node in enumerate(motion.joints):
        for name in node.channels:
            if name.endswith("position"):
                columns[n, _AXES[name[0]]] = col
            col += 1
    return columns


def _local_translations(offsets: np.ndarray, columns: np.ndarray, values_t: np.ndarray) -> np.ndarray:
    """``[n, 3, T]`` (or ``[n, 3, 1]`` when no node moves): the OFFSET, each position channel replacing its axis."""
    if (columns < 0).all():
        return offsets[:, :, None]
    translation = np.repeat(offsets[:, :, None], values_t.shape[1], axis=2)
    node, axis = np.nonzero(columns >= 0)
    translation[node, axis] = values_t[columns[node, axis]]
    return translation


def forward_kinematics(
    motion: BvhMotion, *, end_sites: bool = True, dtype: type[np.floating] = np.float64
) -> np.ndarray:
    """Global positions ``[T, N, 3]`` of every node in the file's units and axes (End Sites 0 without ``end_sites``).

    One batched step per tree depth, with time as the contiguous last axis: a node's rotation is its
    parent's right-multiplied by the elementary rotations of its channels in order (two-column updates).
    Only the rotations some wanted child depends on are computed (a leaf's rotation moves only its End Site).
    ``dtype=np.float32`` computes in single precision: SIMD sines and cosines (about 20x faster) and half the
    memory traffic, for float32 clips (errors near 1e-6 relative: micrometres on a body); float64 is exact.
    """
    nodes_ = motion.joints
    parents = np.asarray([n.parent for n in nodes_])
    wanted = np.asarray([end_sites or not n.end_site for n in nodes_])
    depth = np.zeros(len(parents), dtype=np.int64)
    for n, p in enumerate(parents):
        depth[n] = depth[p] + 1 if p >= 0 else 0
    rotated = np.zeros(len(parents), dtype=bool)  # whose rotation a wanted child needs
    rotated[parents[(parents >= 0) & wanted]] = True
    values_t = np.ascontiguousarray(motion.values.T, dtype=dtype)
    columns, axes = _rotation_channels(motion)
    columns[~rotated] = -1
    columns[(columns >= 0) & ~values_t.any(axis=1)[np.maximum(columns, 0)]] = -1  # always 0 degrees: the identity
    offsets = np.asarray([n.offset for n in nodes_], dtype=dtype)
    moves = _position_channels(motion)
    num_nodes, num_frames = len(nodes_), values_t.shape[1]
    pos = np.zeros((num_nodes, 3, num_frames), dtype=dtype)
    in_level = np.zeros(num_nodes, dtype=np.int64)  # each node's index among the nodes of its depth
    for level in range(int(depth.max()) + 1):
        nodes = np.flatnonzero((depth == level) & wanted)
        if not nodes.size:
            break
        in_level[nodes] = np.arange(nodes.size)
        if level == 0:
            level_rot = np.broadcast_to(np.eye(3, dtype=dtype)[None, :, :, None], (nodes.size, 3, 3, num_frames)).copy()
            translation = _local_translations(offsets[nodes], moves[nodes], values_t)
            level_pos = np.broadcast_to(translation, (nodes.size, 3, num_frames)).copy()
        else:
            level_rot = level_rot[in_level[parents[nodes]]]  # the parents are the previous level's nodes
            translation = _local_translations(offsets[nodes], moves[nodes], values_t)
            level_pos = pos[parents[nodes]] + np.einsum("nikt,nkt->nit", level_rot, translation)
        for slot in range(columns.shape[1]):
            for axis in range(3):
                sel = np.flatnonzero((columns[nodes, slot] >= 0) & (axes[nodes, slot] == axis))
                if not sel.size:
                    continue
                angle = np.deg2rad(values_t[columns[nodes[sel], slot]].astype(dtype))[:, None]  # [n, 1, T]
                cos, sin = np.cos(angle), np.sin(angle)
                if sel.size == nodes.size:
                    _rotate_columns(level_rot, axis, cos, sin)
                else:
                    chunk = level_rot[sel]
                    _rotate_columns(chunk, axis, cos, sin)
                    level_rot[sel] = chunk
        pos[nodes] = level_pos
    return pos.transpose(2, 0, 1)


# --- BVH file -> MotionClip -----------------------------------------------------------------------

CMU_UNIT_M = 0.0254 / 0.45
"""Length unit of the CMU BVH conversion: 1/0.45 inch (the ASF ``:units length 0.45``)."""

PLAUSIBLE_HEIGHT_M = (1.0, 2.2)
"""Accepted head-to-toe joint extent: stature 1.4-2.1 m less the top of the head, with room for stooped takes.

Candidate units differ by at least 2.2x, so this range tells a wrong unit from a right one."""
_CANDIDATE_UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "CMU unit": CMU_UNIT_M}


@dataclass(frozen=True)
class _SourceKind:
    """What a recognised BVH source implies: skeleton, unit, dataset name and whether frame 0 is a T-pose."""

    skeleton: str
    units_m: float
    source: str
    has_tpose: bool
    drop_nodes: tuple[str, ...] = ()


def _recognise(names: tuple[str, ...]) -> _SourceKind | None:
    from uptor_sim.skeletons import get_skeleton

    if names == get_skeleton("cmu31").names:
        return _SourceKind("cmu31", CMU_UNIT_M, "cmu", has_tpose=True)
    if names == ("joint_Root", *get_skeleton("bandai21").names):
        return _SourceKind("bandai21", 0.01, "bandai", has_tpose=False, drop_nodes=("joint_Root",))
    return None


def _is_tpose(values: np.ndarray, motion: BvhMotion) -> bool:
    """Frame 0 is an added reference pose: root where frame 1 has it, rotations zero or fixed, unlike frame 1."""
    if values.shape[0] < 3:
        return False
    root_channels = len(motion.joints[0].channels)
    position_cols = [c for c, name in enumerate(motion.joints[0].channels) if name.endswith("position")]
    same_root = np.allclose(values[0, position_cols], values[1, position_cols], atol=1e-6)
    rounded = np.all(np.abs(values[0, root_channels:] - np.round(values[0, root_channels:])) < 1e-9)
    return bool(same_root and rounded and not np.allclose(values[0], values[1]))


def _vertical_extent(positions: np.ndarray) -> float:
    """Head-to-toe extent along the up axis (y in BVH): the 95th percentile over frames, so stoops do not count."""
    up = positions[..., 1]
    return float(np.percentile(up.max(axis=1) - up.min(axis=1), 95))


def _check_scale(path: Path, positions: np.ndarray, units_m: float | None) -> float:
    """The unit to use; refuses an implausible body height instead of guessing silently."""
    extent = _vertical_extent(positions)
    low, high = PLAUSIBLE_HEIGHT_M
    plausible = [name for name, unit in _CANDIDATE_UNITS_M.items() if low <= extent * unit <= high]
    if units_m is None:
        raise DataFormatError(
            f"{path}: unknown BVH source, so its length unit is unknown; pass units_m= "
            f"(a body height of {low}-{high} m would mean: {', '.join(plausible) or 'none of m, cm, mm, inch'})"
        )
    height_m = extent * units_m
    if not low <= height_m <= high:
        raise DataFormatError(
            f"{path}: with units_m={units_m} the body is {height_m:.2f} m tall, outside the plausible "
            f"{low}-{high} m; pass the file's unit as units_m= (plausible: {', '.join(plausible) or 'none'})"
        )
    return units_m


def _nominal_frame_time(frame_time_s: float) -> float:
    """Undo the text rounding of ``Frame Time`` (``.0083333`` is 1/120 s) when it is that close to an integer rate."""
    rate = 1.0 / frame_time_s
    return 1.0 / round(rate) if abs(rate - round(rate)) < 1e-4 * rate else frame_time_s


def load_bvh(path: str | Path, *, units_m: float | None = None, drop_tpose: bool | None = None,
             rate_hz: float | None = None) -> MotionClip:  # fmt: skip
    """Read a BVH file into a :class:`MotionClip` in metres, z up.

    CMU (cgspeed) and Bandai files are recognised by their joint names, which sets the unit,
    the skeleton (``cmu31``, ``bandai21``) and whether frame 0 is a reference T-pose to drop;
    ``units_m``, ``drop_tpose`` and ``rate_hz`` override what is recognised.
    """
    from uptor_sim.motion.clip import ClipMeta, MotionClip
    from uptor_sim.skeletons import Skeleton, get_skeleton

    path = Path(path)
    motion = parse_bvh(path)
    joint_nodes = [n for n, j in enumerate(motion.joints) if not j.end_site]
    names = tuple(motion.joints[n].name for n in joint_nodes)
    kind = _recognise(names)
    values = motion.values
    if drop_tpose if drop_tpose is not None else (kind is not None and kind.has_tpose and _is_tpose(values, motion)):
        values = values[1:]
    motion = BvhMotion(motion.path, motion.joints, values, motion.frame_time_s)
    positions = forward_kinematics(motion, end_sites=False, dtype=np.float32)  # joints come out float32
    given_unit_m = units_m if units_m is not None else (kind.units_m if kind else None)
    unit = _check_scale(path, positions[:, joint_nodes], given_unit_m)
    keep = [n for n in joint_nodes if motion.joints[n].name not in (kind.drop_nodes if kind else ())]
    kept = positions.transpose(1, 2, 0)[keep] * unit  # [J, 3, T]: contiguous rows of the FK's own layout
    joints = np.stack((kept[:, 0], -kept[:, 2], kept[:, 1]), axis=-1).transpose(1, 0, 2)  # Y_UP_TO_Z_UP, exactly
    if kind is not None:
        skeleton = get_skeleton(kind.skeleton)
    else:
        index = {node: k for k, node in enumerate(keep)}
        parents = tuple(_kept_parent(motion.joints, n, index) for n in keep)
        skeleton = Skeleton(f"bvh:{path.stem}", tuple(motion.joints[n].name for n in keep), parents)
    frame_time_s = 1.0 / rate_hz if rate_hz else _nominal_frame_time(motion.frame_time_s)
    subject, _, _ = path.stem.partition("_")
    meta = ClipMeta(
        source=kind.source if kind else "bvh",
        subject=subject if kind and kind.source == "cmu" else "",
        trial=path.stem,
        path=str(path),
    )
    return MotionClip(joints=joints.astype(np.float32), timestamps=np.arange(len(joints)) * frame_time_s,
                      skeleton=skeleton, meta=meta)  # fmt: skip


def _kept_parent(nodes: tuple[BvhJoint, ...], node: int, index: dict[int, int]) -> int:
    """The nearest ancestor of ``node`` that is kept, as an index into the kept joints (-1 for none)."""
    parent = nodes[node].parent
    while parent >= 0 and parent not in index:
        parent = nodes[parent].parent
    return index.get(parent, -1)

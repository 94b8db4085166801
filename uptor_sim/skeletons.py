"""Skeleton topologies, their registry, and name-based joint maps between them.

A :class:`Skeleton` is a tree of named joints. The registry holds the skeletons
of the supported sources (``cmu31``, ``cmu_asf31``, ``bandai21``), the
navigation skeleton ``nav17`` that the sensor outputs and the default model
reads, and any skeleton registered at run time (``darko30`` from a DARKO
``darko.yaml``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from uptor_sim.errors import DataFormatError, UptorSimError

__all__ = [
    "Skeleton",
    "get_skeleton",
    "joint_map",
    "register_skeleton",
    "registered_skeletons",
    "skeleton_from_darko_yaml",
]


@dataclass(frozen=True)
class Skeleton:
    """A named tree of joints: ``parents[j]`` is the index of joint j's parent, -1 for the root."""

    name: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.names) != len(self.parents):
            raise UptorSimError(f"skeleton {self.name!r}: {len(self.names)} names but {len(self.parents)} parents")
        if len(set(self.names)) != len(self.names):
            raise UptorSimError(f"skeleton {self.name!r}: joint names are not unique")
        roots = [j for j, p in enumerate(self.parents) if p < 0]
        if len(roots) != 1:
            raise UptorSimError(f"skeleton {self.name!r}: expected exactly one root, found {len(roots)}")
        for j, p in enumerate(self.parents):
            if p >= len(self.names) or not self._reaches_root(j):
                raise UptorSimError(f"skeleton {self.name!r}: joint {self.names[j]!r} has invalid parent {p}")
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(self.names)})

    def _reaches_root(self, joint: int) -> bool:
        seen = set()
        while joint >= 0:
            if joint in seen:
                return False
            seen.add(joint)
            joint = self.parents[joint]
        return True

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def root(self) -> int:
        """Index of the root joint (the one whose parent is -1)."""
        return self.parents.index(-1)

    @cached_property
    def edges(self) -> tuple[tuple[int, int], ...]:
        """Bones as (parent, child) index pairs, in joint order."""
        return tuple((p, j) for j, p in enumerate(self.parents) if p >= 0)

    @cached_property
    def topological_order(self) -> tuple[int, ...]:
        """Joint indices ordered so that every parent comes before its children."""
        depth = np.zeros(self.num_joints, dtype=int)
        for j in range(self.num_joints):
            k = j
            while self.parents[k] >= 0:
                depth[j] += 1
                k = self.parents[k]
        return tuple(int(j) for j in np.argsort(depth, kind="stable"))

    def index(self, joint_name: str) -> int:
        """Index of a joint by name; raises ``KeyError`` naming the skeleton if absent."""
        try:
            return self._index[joint_name]
        except KeyError:
            raise KeyError(f"skeleton {self.name!r} has no joint {joint_name!r}") from None

    def __contains__(self, joint_name: object) -> bool:
        return joint_name in self._index

    @cached_property
    def mirror_permutation(self) -> np.ndarray:
        """``perm[j]`` is the joint that j becomes under a left/right mirror (itself for centre joints)."""
        perm = np.arange(self.num_joints)
        for j, name in enumerate(self.names):
            twin = _mirror_name(name, self._index)
            if twin is not None:
                perm[j] = self._index[twin]
        if not np.array_equal(perm[perm], np.arange(self.num_joints)):
            raise UptorSimError(f"skeleton {self.name!r}: left/right pairing is not symmetric")
        return perm

    @property
    def mirror_pairs(self) -> tuple[tuple[str, str], ...]:
        """The (left, right) joint-name pairs, each listed once."""
        perm = self.mirror_permutation
        return tuple((self.names[j], self.names[k]) for j, k in enumerate(perm) if j < k)


# (pattern, replacement) pairs that turn a joint name into its left/right twin, both directions.
_MIRROR_RULES: tuple[tuple[str, str], ...] = (
    (r"Left", "Right"), (r"Right", "Left"),
    (r"left", "right"), (r"right", "left"),
    (r"^L(?=[A-Z])", "R"), (r"^R(?=[A-Z])", "L"),
    (r"_L$", "_R"), (r"_R$", "_L"),
    (r"^l_", "r_"), (r"^r_", "l_"),
    (r"^l(?=[a-z]{3,})", "r"), (r"^r(?=[a-z]{3,})", "l"),
)  # fmt: skip


def _mirror_name(name: str, known: dict[str, int]) -> str | None:
    """The name of ``name``'s left/right twin among ``known``, or None for a centre joint."""
    for pattern, replacement in _MIRROR_RULES:
        twin, count = re.subn(pattern, replacement, name)
        if count and twin != name and twin in known:
            return twin
    return None


# --- built-in skeletons -------------------------------------------------------------------------

_NAV17 = (
    ("pelvis", -1), ("r_hip", 0), ("r_knee", 1), ("r_ankle", 2), ("l_hip", 0), ("l_knee", 4),
    ("l_ankle", 5), ("spine", 0), ("thorax", 7), ("neck", 8), ("head", 9), ("l_shoulder", 8),
    ("l_elbow", 11), ("l_wrist", 12), ("r_shoulder", 8), ("r_elbow", 14), ("r_wrist", 15),
)  # fmt: skip

_CMU31 = (
    ("Hips", -1), ("LHipJoint", 0), ("LeftUpLeg", 1), ("LeftLeg", 2), ("LeftFoot", 3),
    ("LeftToeBase", 4), ("RHipJoint", 0), ("RightUpLeg", 6), ("RightLeg", 7), ("RightFoot", 8),
    ("RightToeBase", 9), ("LowerBack", 0), ("Spine", 11), ("Spine1", 12), ("Neck", 13),
    ("Neck1", 14), ("Head", 15), ("LeftShoulder", 13), ("LeftArm", 17), ("LeftForeArm", 18),
    ("LeftHand", 19), ("LeftFingerBase", 20), ("LeftHandIndex1", 21), ("LThumb", 20),
    ("RightShoulder", 13), ("RightArm", 24), ("RightForeArm", 25), ("RightHand", 26),
    ("RightFingerBase", 27), ("RightHandIndex1", 28), ("RThumb", 27),
)  # fmt: skip

_CMU_ASF31 = (
    ("root", -1), ("lhipjoint", 0), ("lfemur", 1), ("ltibia", 2), ("lfoot", 3), ("ltoes", 4),
    ("rhipjoint", 0), ("rfemur", 6), ("rtibia", 7), ("rfoot", 8), ("rtoes", 9), ("lowerback", 0),
    ("upperback", 11), ("thorax", 12), ("lowerneck", 13), ("upperneck", 14), ("head", 15),
    ("lclavicle", 13), ("lhumerus", 17), ("lradius", 18), ("lwrist", 19), ("lhand", 20),
    ("lfingers", 21), ("lthumb", 20), ("rclavicle", 13), ("rhumerus", 24), ("rradius", 25),
    ("rwrist", 26), ("rhand", 27), ("rfingers", 28), ("rthumb", 27),
)  # fmt: skip

_BANDAI21 = (
    ("Hips", -1), ("Spine", 0), ("Chest", 1), ("Neck", 2), ("Head", 3), ("Shoulder_L", 2),
    ("UpperArm_L", 5), ("LowerArm_L", 6), ("Hand_L", 7), ("Shoulder_R", 2), ("UpperArm_R", 9),
    ("LowerArm_R", 10), ("Hand_R", 11), ("UpperLeg_L", 0), ("LowerLeg_L", 13), ("Foot_L", 14),
    ("Toes_L", 15), ("UpperLeg_R", 0), ("LowerLeg_R", 17), ("Foot_R", 18), ("Toes_R", 19),
)  # fmt: skip


def _from_pairs(name: str, pairs: tuple[tuple[str, int], ...]) -> Skeleton:
    return Skeleton(name, tuple(n for n, _ in pairs), tuple(p for _, p in pairs))


_REGISTRY: dict[str, Skeleton] = {
    sk.name: sk
    for sk in (
        _from_pairs("nav17", _NAV17),
        _from_pairs("cmu31", _CMU31),
        _from_pairs("cmu_asf31", _CMU_ASF31),
        _from_pairs("bandai21", _BANDAI21),
    )
}


def register_skeleton(skeleton: Skeleton) -> Skeleton:
    """Add a skeleton to the registry; an identical re-registration is a no-op, a conflicting one an error."""
    known = _REGISTRY.get(skeleton.name)
    if known is not None and (known.names, known.parents) != (skeleton.names, skeleton.parents):
        raise UptorSimError(f"a different skeleton named {skeleton.name!r} is already registered")
    _REGISTRY[skeleton.name] = skeleton
    return skeleton


def registered_skeletons() -> tuple[str, ...]:
    """Names of every registered skeleton."""
    return tuple(_REGISTRY)


def get_skeleton(name: str | Skeleton) -> Skeleton:
    """The registered skeleton called ``name`` (a Skeleton passes through unchanged)."""
    if isinstance(name, Skeleton):
        return name
    try:
        return _REGISTRY[name]
    except KeyError:
        hint = " (load a DARKO darko.yaml first)" if name == "darko30" else ""
        raise KeyError(f"unknown skeleton {name!r}{hint}; registered: {', '.join(_REGISTRY)}") from None


# --- joint maps ---------------------------------------------------------------------------------

_TO_NAV17: dict[str, tuple[str, ...]] = {
    # nav17 order:  pelvis, r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle, spine, thorax, neck, head,
    #               l_shoulder, l_elbow, l_wrist, r_shoulder, r_elbow, r_wrist
    "cmu31": (
        "Hips", "RightUpLeg", "RightLeg", "RightFoot", "LeftUpLeg", "LeftLeg", "LeftFoot",
        "Spine", "Spine1", "Neck1", "Head", "LeftArm", "LeftForeArm", "LeftHand",
        "RightArm", "RightForeArm", "RightHand",
    ),
    "cmu_asf31": (
        "root", "rfemur", "rtibia", "rfoot", "lfemur", "ltibia", "lfoot",
        "upperback", "thorax", "upperneck", "head", "lhumerus", "lradius", "lwrist",
        "rhumerus", "rradius", "rwrist",
    ),
    "bandai21": (
        "Hips", "UpperLeg_R", "LowerLeg_R", "Foot_R", "UpperLeg_L", "LowerLeg_L", "Foot_L",
        "Spine", "Chest", "Neck", "Head", "UpperArm_L", "LowerArm_L", "Hand_L",
        "UpperArm_R", "LowerArm_R", "Hand_R",
    ),
}  # fmt: skip

# Names (lower case, without separators) under which other skeletons, DARKO's among them, call the nav17 joints.
_NAV17_SYNONYMS: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis", "hips", "hip", "root", "midhip", "pelv"),
    "r_hip": ("rhip", "righthip", "rightupleg", "hipr", "rpelvis", "upperlegr", "rfemur"),
    "r_knee": ("rknee", "rightknee", "rightleg", "kneer", "lowerlegr", "rtibia"),
    "r_ankle": ("rankle", "rightankle", "rightfoot", "ankler", "footr", "rfoot"),
    "l_hip": ("lhip", "lefthip", "leftupleg", "hipl", "lpelvis", "upperlegl", "lfemur"),
    "l_knee": ("lknee", "leftknee", "leftleg", "kneel", "lowerlegl", "ltibia"),
    "l_ankle": ("lankle", "leftankle", "leftfoot", "anklel", "footl", "lfoot"),
    "spine": ("spine", "spine1", "spine2", "torso", "belly", "upperback", "lowerback"),
    "thorax": ("thorax", "chest", "spine3", "neckbase", "upperchest"),
    "neck": ("neck", "neck1", "upperneck", "lowerneck"),
    "head": ("head", "headtop", "nose"),
    "l_shoulder": ("lshoulder", "leftshoulder", "leftarm", "shoulderl", "upperarml", "lhumerus"),
    "l_elbow": ("lelbow", "leftelbow", "leftforearm", "elbowl", "lowerarml", "lradius"),
    "l_wrist": ("lwrist", "leftwrist", "lefthand", "wristl", "handl"),
    "r_shoulder": ("rshoulder", "rightshoulder", "rightarm", "shoulderr", "upperarmr", "rhumerus"),
    "r_elbow": ("relbow", "rightelbow", "rightforearm", "elbowr", "lowerarmr", "rradius"),
    "r_wrist": ("rwrist", "rightwrist", "righthand", "wristr", "handr"),
}


def _normalise(joint_name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", joint_name.lower())


def _synonym_map(source: Skeleton, target: Skeleton) -> np.ndarray:
    """Match each target joint to a source joint by exact name, then by nav17 synonyms."""
    by_norm = {_normalise(n): i for i, n in enumerate(source.names)}
    indices = []
    for name in target.names:
        if name in source:
            indices.append(source.index(name))
            continue
        candidates = (_normalise(name), *_NAV17_SYNONYMS.get(name, ()))
        hit = next((by_norm[c] for c in candidates if c in by_norm), None)
        if hit is None:
            raise UptorSimError(f"cannot map skeleton {source.name!r} onto {target.name!r}: no joint matches {name!r}")
        indices.append(hit)
    return np.asarray(indices, dtype=np.int64)


def joint_map(source: str | Skeleton, target: str | Skeleton) -> np.ndarray:
    """Indices into ``source``'s joints that give ``target``'s joints, in target order.

    ``clip.joints[..., joint_map(src, "nav17"), :]`` re-expresses a clip in nav17.
    """
    src, dst = get_skeleton(source), get_skeleton(target)
    if src.names == dst.names:
        return np.arange(src.num_joints)
    if dst.name == "nav17" and src.name in _TO_NAV17:
        return np.asarray([src.index(n) for n in _TO_NAV17[src.name]], dtype=np.int64)
    return _synonym_map(src, dst)


# --- DARKO ---------------------------------------------------------------------------------------


def skeleton_from_darko_yaml(path: str | Path, name: str = "darko30") -> Skeleton:
    """Build (and register) the DARKO skeleton from the ``joint_names`` and ``joint_edges`` of a darko.yaml."""
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise DataFormatError(f"{path}: cannot read YAML ({exc})") from exc
    if not isinstance(spec, dict):
        raise DataFormatError(f"{path}: expected a mapping at the top level, found {type(spec).__name__}")
    for key in ("joint_names", "joint_edges"):
        if key not in spec:
            raise DataFormatError(f"{path}: missing key {key!r}")
    names = tuple(str(n) for n in spec["joint_names"])
    parents = _parents_from_edges(path, names, spec["joint_edges"])
    try:
        return register_skeleton(Skeleton(name, names, parents))
    except UptorSimError as exc:
        raise DataFormatError(f"{path}: {exc}") from exc


def _parents_from_edges(path: Path, names: tuple[str, ...], edges: object) -> tuple[int, ...]:
    """Orient an undirected edge list into a parent array rooted at joint 0 (breadth first)."""
    try:
        pairs = [(int(a), int(b)) for a, b in edges]  # type: ignore[union-attr]
    except (TypeError, ValueError) as exc:
        raise DataFormatError(f"{path}: key 'joint_edges': expected a list of index pairs ({exc})") from exc
    n = len(names)
    bad = [p for p in pairs if not (0 <= p[0] < n and 0 <= p[1] < n)]
    if bad:
        raise DataFormatError(f"{path}: key 'joint_edges': index out of range 0..{n - 1} in {bad[0]}")
    neighbours: dict[int, list[int]] = {j: [] for j in range(n)}
    for a, b in pairs:
        neighbours[a].append(b)
        neighbours[b].append(a)
    parents = [-2] * n
    parents[0] = -1
    frontier = [0]
    while frontier:
        nxt = []
        for j in frontier:
            for k in neighbours[j]:
                if parents[k] == -2:
                    parents[k] = j
                    nxt.append(k)
        frontier = nxt
    if -2 in parents:
        missing = names[parents.index(-2)]
        raise DataFormatError(f"{path}: key 'joint_edges': joint {missing!r} is not connected to the root")
    return tuple(parents)

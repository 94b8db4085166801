"""Skeleton registry, joint maps and left/right pairing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uptor_sim import DataFormatError
from uptor_sim.errors import UptorSimError
from uptor_sim.skeletons import Skeleton, get_skeleton, joint_map, skeleton_from_darko_yaml

NAV17 = ("pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine", "thorax", "neck", "head",
         "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")  # fmt: skip


def test_nav17_matches_design() -> None:
    nav = get_skeleton("nav17")
    assert nav.names == NAV17
    assert nav.root == 0 and len(nav.edges) == 16
    assert all(p < c for p, c in nav.edges)


@pytest.mark.parametrize("name", ["cmu31", "cmu_asf31", "bandai21"])
def test_every_source_maps_onto_nav17_by_name(name: str) -> None:
    source = get_skeleton(name)
    index = joint_map(source, "nav17")
    assert index.shape == (17,) and len(set(index.tolist())) == 17
    mapped = [source.names[i] for i in index]
    nav = get_skeleton("nav17")
    # Left and right stay left and right, and the pelvis is the source's root.
    assert mapped[nav.index("pelvis")] == source.names[source.root]
    for left, right in nav.mirror_pairs:
        assert source.mirror_permutation[source.index(mapped[nav.index(left)])] == source.index(
            mapped[nav.index(right)]
        )


@pytest.mark.parametrize("name", ["nav17", "cmu31", "cmu_asf31", "bandai21"])
def test_mirror_is_an_involution_pairing_every_side_joint(name: str) -> None:
    sk = get_skeleton(name)
    perm = sk.mirror_permutation
    np.testing.assert_array_equal(perm[perm], np.arange(sk.num_joints))
    centre = [n for j, n in enumerate(sk.names) if perm[j] == j]
    assert not any(n.startswith(("Left", "Right", "l_", "r_")) or n.endswith(("_L", "_R")) for n in centre)


def test_invalid_skeletons_are_refused() -> None:
    with pytest.raises(UptorSimError, match="exactly one root"):
        Skeleton("two_roots", ("a", "b"), (-1, -1))
    with pytest.raises(UptorSimError, match="invalid parent"):
        Skeleton("cycle", ("a", "b", "c"), (-1, 2, 1))
    with pytest.raises(KeyError, match="load a DARKO"):
        get_skeleton("darko30")


def test_darko_yaml_skeleton_and_synonym_map(tmp_path: Path) -> None:
    names = ["pelvis", "rhip", "rknee", "rankle", "lhip", "lknee", "lankle", "spine", "thorax", "neck", "head",
             "lshoulder", "lelbow", "lwrist", "rshoulder", "relbow", "rwrist", "nose"]  # fmt: skip
    edges = [[0, 1], [1, 2], [2, 3], [0, 4], [4, 5], [5, 6], [0, 7], [7, 8], [8, 9], [9, 10], [8, 11], [11, 12],
             [12, 13], [8, 14], [14, 15], [15, 16], [10, 17]]  # fmt: skip
    spec = tmp_path / "darko.yaml"
    spec.write_text(f"joint_names: {names}\njoint_edges: {edges}\n")
    sk = skeleton_from_darko_yaml(spec, name="darko_test")
    assert sk.parents[17] == 10 and sk.root == 0
    np.testing.assert_array_equal(joint_map(sk, "nav17"), np.arange(17))
    (tmp_path / "bad.yaml").write_text("joint_names: [a, b]\n")
    with pytest.raises(DataFormatError, match=r"bad.yaml: missing key 'joint_edges'"):
        skeleton_from_darko_yaml(tmp_path / "bad.yaml", name="darko_bad")

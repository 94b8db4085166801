"""Replay of recorded people: placement, interpolation, hold/loop/vanish, capsule poses on the joints."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from uptor_sim.errors import ScenarioError
from uptor_sim.geometry import NAV17_BONE_RADII_M, bone_radii
from uptor_sim.motion.clip import ClipMeta, MotionClip
from uptor_sim.sim.humans import (
    People,
    ReplayedPerson,
    cached_catalog,
    load_clip_ref,
    placed_person,
    resolve_clip,
)
from uptor_sim.skeletons import get_skeleton

NAV17 = get_skeleton("nav17")
# a standing nav17 pose (x forward, y left, z up), legs and forearms straight down (bones along -z)
_POSE = np.asarray([
    (0.0, 0.0, 0.95), (0.0, -0.1, 0.92), (0.0, -0.1, 0.5), (0.0, -0.1, 0.08), (0.0, 0.1, 0.92), (0.0, 0.1, 0.5),
    (0.0, 0.1, 0.08), (0.0, 0.0, 1.1), (0.0, 0.0, 1.35), (0.0, 0.0, 1.5), (0.02, 0.0, 1.62), (0.0, 0.2, 1.45),
    (0.0, 0.22, 1.17), (0.0, 0.22, 0.92), (0.0, -0.2, 1.45), (0.0, -0.22, 1.17), (0.0, -0.22, 0.92),
])  # fmt: skip


def walker(speed_mps: float = 1.2, duration_s: float = 2.0, rate_hz: float = 50.0, yaw_rad: float = 0.3) -> MotionClip:
    """A rigid nav17 pose gliding along ``yaw_rad`` at ``speed_mps`` (zero speed: standing, facing ``yaw_rad``)."""
    times = np.arange(round(duration_s * rate_hz) + 1) / rate_hz
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rotation = np.asarray([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    path = speed_mps * times[:, None] * np.asarray([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    joints = (_POSE @ rotation.T)[None] + path[:, None] + np.asarray([3.0, -2.0, 0.1])
    return MotionClip(joints, times, NAV17, meta=ClipMeta(source="synthetic", trial="walker"))


def place(x: float = 0.0, y: float = 0.0, heading_rad: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(x=x, y=y, heading_rad=heading_rad)


def capsule_end_error_m(people: People, joints: np.ndarray) -> float:
    """Largest distance between a capsule's ends (pos +- R e_z h) and its bone's joints, over every bone."""
    pos, quat = people.bone_poses(joints)
    worst = 0.0
    for p, b in zip(*np.nonzero(people.bone_mask), strict=True):
        rotation = np.zeros(9)
        mujoco.mju_quat2Mat(rotation, quat[p, b])
        half = rotation.reshape(3, 3)[:, 2] * people.half_lengths_m[p, b]
        ends = np.stack([pos[p, b] + half, pos[p, b] - half])
        bone = joints[p, people.bones[p, b]]
        error = min(np.linalg.norm(ends - bone, axis=1).max(), np.linalg.norm(ends[::-1] - bone, axis=1).max())
        worst = max(worst, float(error))
    return worst


def test_placement_puts_root_at_start_with_heading() -> None:
    person = ReplayedPerson(walker(), place(1.5, -0.5, 2.0))
    start, later = person.joints_at(0.0)[0], person.joints_at(0.5)[0]
    np.testing.assert_allclose(start[:2], [1.5, -0.5], atol=1e-5)
    assert math.atan2(later[1] - start[1], later[0] - start[0]) == pytest.approx(2.0, abs=1e-4)
    assert np.linalg.norm(later[:2] - start[:2]) == pytest.approx(0.6, abs=1e-3)


def test_lowest_capsule_touches_the_floor() -> None:
    person = ReplayedPerson(walker(), place())
    low = np.minimum(person.track[:, person.bones[:, 0], 2], person.track[:, person.bones[:, 1], 2]) - person.radii_m
    assert low.min() == pytest.approx(0.0, abs=1e-6)
    assert person.joints_at(0.0)[NAV17.index("r_ankle"), 2] == pytest.approx(NAV17_BONE_RADII_M["r_ankle"], abs=1e-6)


def test_standing_person_heading_comes_from_facing() -> None:
    person = ReplayedPerson(walker(speed_mps=0.0, yaw_rad=1.0), place(0.0, 0.0, -0.5))
    facing = MotionClip(person.track, np.arange(len(person.track)) / 50.0, NAV17).facing()
    np.testing.assert_allclose(facing, -0.5, atol=1e-5)


def test_interpolation_between_frames_is_linear() -> None:
    person = ReplayedPerson(walker(rate_hz=10.0), place())
    a, b, mid = person.joints_at(0.3), person.joints_at(0.4), person.joints_at(0.35)
    np.testing.assert_allclose(mid, (a + b) / 2, atol=1e-5)


def test_time_offset_delays_the_start_and_hold_freezes_the_end() -> None:
    person = ReplayedPerson(walker(duration_s=2.0), place(), on_end="hold", time_offset_s=1.0)
    np.testing.assert_array_equal(person.joints_at(0.0), person.joints_at(1.0))
    assert person.joints_at(1.5)[0, 0] == pytest.approx(0.6, abs=1e-4)
    np.testing.assert_array_equal(person.joints_at(3.0), person.joints_at(10.0))
    assert person.active_at(0.0) and person.active_at(10.0)


def test_negative_offset_enters_mid_clip_and_anchors_there() -> None:
    person = ReplayedPerson(walker(duration_s=2.0), place(1.0, 1.0, 0.0), time_offset_s=-1.0)
    np.testing.assert_allclose(person.joints_at(0.0)[0, :2], [1.0, 1.0], atol=1e-5)
    assert person.joints_at(0.5)[0, 0] == pytest.approx(1.6, abs=1e-4)


def test_vanish_is_absent_before_and_after_the_clip() -> None:
    person = ReplayedPerson(walker(duration_s=2.0), place(), on_end="vanish", time_offset_s=1.0)
    assert [person.active_at(t) for t in (0.5, 1.0, 2.0, 3.0, 3.5)] == [False, True, True, True, False]


def test_loop_walks_in_before_and_on_after_the_clip_without_jumping() -> None:
    person = ReplayedPerson(walker(duration_s=3.0), place(0.0, 0.0, 0.5), on_end="loop", time_offset_s=2.0)
    times = np.arange(-3.0, 9.0, 0.01)
    roots = np.stack([person.joints_at(t)[0, :2] for t in times])
    steps = np.linalg.norm(np.diff(roots, axis=0), axis=1)
    np.testing.assert_allclose(steps, 1.2 * 0.01, atol=1e-4)  # constant speed before, through and after the clip
    headings = np.arctan2(*np.diff(roots, axis=0).T[::-1])
    np.testing.assert_allclose(headings, 0.5, atol=1e-3)  # in along the clip's first heading, on along its last
    np.testing.assert_allclose(person.joints_at(2.0)[0, :2], [0.0, 0.0], atol=1e-4)  # where the clip starts


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
@pytest.mark.parametrize("clip", ["cmu:08_01", "bandai:dataset-2_walk-turn-left_normal_006"])
def test_loop_seams_of_real_walks_are_as_smooth_as_the_walk(clip: str) -> None:
    person = ReplayedPerson(load_clip_ref(clip), place(0.0, 0.0, 0.0), on_end="loop")
    dt_s = 0.01
    times = np.arange(-4.0, person.duration_s + 4.0, dt_s)
    joints = People([person])._tracks.sample(times)[0][0]  # [T, J, 3]
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=-1) / dt_s  # fastest joint per step
    during = (times[1:] > 0.5) & (times[1:] < person.duration_s - 0.5)
    assert speed.max() < 1.3 * speed[during].max()  # no seam moves a joint faster than the walk itself does
    root = joints[:, person.skeleton.root, :2]
    root_speed = np.linalg.norm(np.diff(root, axis=0), axis=-1) / dt_s
    assert root_speed.min() > 0.3  # walking all along: never standing before or after the clip
    start, end = person.cycles[0], person.cycles[1]
    assert 0 < start.end < end.start < len(person.track) - 1  # the stride cycles are cut from the clip's ends


def test_speed_scale_plays_faster() -> None:
    person = ReplayedPerson(walker(), place(), speed_scale=2.0)
    assert person.joints_at(0.5)[0, 0] == pytest.approx(1.2, abs=1e-4)


def test_people_stack_matches_each_person_and_future() -> None:
    persons = [
        ReplayedPerson(walker(), place(0, 0, 0), on_end="loop"),
        ReplayedPerson(walker(rate_hz=30.0, duration_s=3.0), place(1, 1, 1), on_end="vanish", time_offset_s=0.5),
        ReplayedPerson(walker(speed_mps=0.0), place(-1, 2, 3), on_end="hold"),
    ]
    people = People(persons)
    for t in (0.0, 0.77, 2.5, 4.1):
        np.testing.assert_allclose(people.joints_at(t), np.stack([p.joints_at(t) for p in persons]), atol=1e-6)
        assert people.active_at(t).tolist() == [p.active_at(t) for p in persons]
    future = people.future(1.0, horizon_s=2.0, rate_hz=10.0)
    assert future.shape == (3, 20, 17, 3)
    np.testing.assert_allclose(future[:, 4], people.joints_at(1.5), atol=1e-6)


def test_bone_poses_put_capsule_ends_on_joints_including_bones_along_minus_z() -> None:
    people = People([ReplayedPerson(walker(), place(0, 0, h)) for h in (0.0, 1.0, -2.5)])
    joints = people.joints_at(0.4)
    assert capsule_end_error_m(people, joints) < 1e-6
    pos, quat = people.bone_poses(joints)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-12)
    assert np.isfinite(pos).all() and np.isfinite(quat).all()


def test_native_radii_follow_the_nav17_bone_they_lie_on() -> None:
    radii = dict(zip(get_skeleton("cmu31").edges, bone_radii(get_skeleton("cmu31")), strict=True))
    cmu = get_skeleton("cmu31")
    thigh = (cmu.index("LeftUpLeg"), cmu.index("LeftLeg"))
    toe = (cmu.index("LeftFoot"), cmu.index("LeftToeBase"))
    assert radii[thigh] == NAV17_BONE_RADII_M["l_knee"]
    assert radii[toe] < radii[thigh]


def test_bad_arguments_raise_scenario_error() -> None:
    with pytest.raises(ScenarioError, match="on_end"):
        ReplayedPerson(walker(), place(), on_end="teleport")  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match="speed_scale"):
        ReplayedPerson(walker(), place(), speed_scale=0.0)


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
@pytest.mark.parametrize("skeleton", ["nav17", "native"])
def test_capsule_ends_sit_on_cmu_joints_within_1mm(skeleton: str) -> None:
    clips = ["cmu:07_01", "cmu:09_01", "cmu:02_10"]
    people = People(
        [
            ReplayedPerson(load_clip_ref(c), place(i, 0, i), skeleton=skeleton, on_end="loop")
            for i, c in enumerate(clips)
        ]
    )
    for t in np.linspace(0.0, 6.0, 37):
        assert capsule_end_error_m(people, people.joints_at(float(t))) < 1e-3


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_cmu_walker_is_placed_and_heads_as_asked() -> None:
    person = ReplayedPerson(load_clip_ref("cmu:07_01"), place(2.0, -1.0, 0.7))
    start, later = person.joints_at(0.0)[0], person.joints_at(0.5)[0]
    np.testing.assert_allclose(start[:2], [2.0, -1.0], atol=1e-5)
    assert math.atan2(later[1] - start[1], later[0] - start[0]) == pytest.approx(0.7, abs=1e-3)
    assert 0.6 < np.linalg.norm(later[:2] - start[:2]) < 0.8  # about 1.3 m/s


def test_a_clip_placed_again_is_placed_as_a_fresh_copy_of_it_would_be() -> None:
    """The placement-free work is shared between people of one clip object (every random reset re-places the
    same clips): a second placement, elsewhere and looping, equals the same placement of an equal new clip."""
    clip = walker()
    ReplayedPerson(clip, place(0.0, 0.0, 0.0), on_end="loop")
    again = ReplayedPerson(clip, place(2.0, -1.0, 1.0), on_end="loop", time_offset_s=0.3)
    fresh = ReplayedPerson(walker(), place(2.0, -1.0, 1.0), on_end="loop", time_offset_s=0.3)
    np.testing.assert_array_equal(again.track, fresh.track)
    np.testing.assert_array_equal(again.half_lengths_m, fresh.half_lengths_m)
    for t_s in (0.0, 1.3, 7.9):
        np.testing.assert_array_equal(again.joints_at(t_s), fresh.joints_at(t_s))
    held = ReplayedPerson(clip, place(2.0, -1.0, 1.0), on_end="hold", time_offset_s=0.3)
    fresh_held = ReplayedPerson(walker(), place(2.0, -1.0, 1.0), on_end="hold", time_offset_s=0.3)
    np.testing.assert_array_equal(held.track, fresh_held.track)
    assert [c.start for c in held.cycles] == [c.start for c in fresh_held.cycles]


def test_placed_people_are_shared_and_read_only() -> None:
    """One person per clip object and arguments (random resets place each person twice): it equals a person
    built afresh, and nothing it holds can be written to."""
    clip = walker()
    person = placed_person(clip, place(1.0, 2.0, 0.5), on_end="loop", time_offset_s=0.2)
    assert placed_person(clip, place(1.0, 2.0, 0.5), on_end="loop", time_offset_s=0.2) is person
    assert placed_person(clip, place(1.0, 2.0, 0.6), on_end="loop", time_offset_s=0.2) is not person
    assert placed_person(walker(), place(1.0, 2.0, 0.5), on_end="loop", time_offset_s=0.2) is not person
    fresh = ReplayedPerson(clip, place(1.0, 2.0, 0.5), on_end="loop", time_offset_s=0.2)
    np.testing.assert_array_equal(person.track, fresh.track)
    np.testing.assert_array_equal(person.joints_at(3.7), fresh.joints_at(3.7))
    for array in (person.track, person.bones, person.radii_m, person.half_lengths_m, person.cycles[1].seam_m):
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 0


def test_clip_references_follow_the_data_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The catalog and the clip id index are read once per data root, and a changed root is seen at once."""
    for name, trial in (("a", 1), ("b", 2)):
        (tmp_path / name / "cmu" / "bvh" / "07").mkdir(parents=True)
        (tmp_path / name / "cmu" / "index.csv").write_text(f"subject,trial,description,fps\n7,{trial},walk,120\n")
        (tmp_path / name / "cmu" / "bvh" / "07" / f"07_0{trial}.bvh").write_text("HIERARCHY\n")
    monkeypatch.setenv("UPTOR_SIM_DATA", str(tmp_path / "a"))
    first = cached_catalog()
    assert cached_catalog() is first and [e.clip_id for e in first] == ["cmu:07_01"]
    assert resolve_clip("cmu:07_01") == (tmp_path / "a" / "cmu" / "bvh" / "07" / "07_01.bvh").resolve()
    monkeypatch.setenv("UPTOR_SIM_DATA", str(tmp_path / "b"))
    assert [e.clip_id for e in cached_catalog()] == ["cmu:07_02"]
    assert resolve_clip("cmu:07_02").parent == (tmp_path / "b" / "cmu" / "bvh" / "07").resolve()
    with pytest.raises(ScenarioError, match=r"'cmu:07_01': not a catalog id under .*b"):
        resolve_clip("cmu:07_01")

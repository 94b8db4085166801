"""The MuJoCo scene: what it contains, its collision rules, the mocap capsules, and its build time."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest
from test_humans import place, walker  # the synthetic walker shared by the simulation tests

from uptor_sim.sim.humans import People, ReplayedPerson
from uptor_sim.sim.scenario import load_scenario
from uptor_sim.sim.scene import (
    CONTYPE_HUMAN,
    CONTYPE_ROBOT,
    GROUP_FLOOR,
    GROUP_HUMANS,
    GROUP_ROBOT,
    GROUP_STATIC,
    Scene,
    build_scene,
)
from uptor_sim.skeletons import get_skeleton

SCENARIO = {
    "name": "scene-test",
    "arena": {
        "size_m": [10.0, 8.0],
        "boxes": [{"x": 2.0, "y": -2.0, "yaw_rad": 0.5, "size_m": [1.0, 0.5, 0.8]}],
        "cylinders": [{"x": -2.0, "y": 2.5, "radius_m": 0.3}],
    },
    "robot": {"start": {"x": -3.0, "y": 0.5, "yaw_rad": 0.4}, "goal": {"x": 3.0, "y": 0.0}},
}


def synthetic_scene(persons: list[ReplayedPerson]) -> Scene:
    return build_scene(load_scenario(SCENARIO), persons)


def test_scene_holds_arena_robot_cameras_and_people() -> None:
    scene = synthetic_scene([ReplayedPerson(walker(), place(0, 0, 0)), ReplayedPerson(walker(), place(1, 1, 1))])
    model = scene.model
    assert len(scene.wall_geom_ids) == 4 and len(scene.obstacle_geom_ids) == 2
    assert model.geom_group[scene.floor_geom_id] == GROUP_FLOOR
    assert set(model.geom_group[np.concatenate([scene.wall_geom_ids, scene.obstacle_geom_ids])]) == {GROUP_STATIC}
    assert set(model.geom_group[scene.robot_geom_ids]) == {GROUP_ROBOT}
    assert set(model.geom_group[scene.person_geom_ids.ravel()]) == {GROUP_HUMANS}
    assert scene.person_mocap_ids.shape == scene.person_geom_ids.shape == (2, 16)
    assert len(set(scene.person_mocap_ids.ravel())) == 32
    assert scene.tracking_camera_id >= 0 and scene.topdown_camera_id >= 0 and scene.robot_sensor_site_id >= 0
    assert model.opt.timestep == scene.scenario.physics_timestep_s
    np.testing.assert_allclose(scene.data.qpos[scene.robot_qpos_adr], [-3.0, 0.5, 0.4])
    np.testing.assert_allclose(scene.data.xpos[scene.robot_body_id][:2], [-3.0, 0.5])


def test_capsule_sizes_and_types_follow_the_bones() -> None:
    scene = synthetic_scene([ReplayedPerson(walker(), place())])
    geoms = scene.person_geom_ids[0]
    np.testing.assert_allclose(scene.model.geom_size[geoms, 0], scene.radii_m[0])
    np.testing.assert_allclose(scene.model.geom_size[geoms, 1], scene.half_lengths_m[0])
    assert set(scene.model.geom_type[geoms].tolist()) == {int(mujoco.mjtGeom.mjGEOM_CAPSULE)}


def test_people_collide_with_the_robot_only() -> None:
    scene = synthetic_scene([ReplayedPerson(walker(), place())])
    model, humans = scene.model, scene.person_geom_ids.ravel()
    assert set(model.geom_contype[humans]) == {CONTYPE_HUMAN} and set(model.geom_conaffinity[humans]) == {0}
    robot_colliding = scene.robot_geom_ids[model.geom_contype[scene.robot_geom_ids] > 0]
    assert np.all(model.geom_conaffinity[robot_colliding] & CONTYPE_HUMAN)
    assert np.all(model.geom_contype[robot_colliding] == CONTYPE_ROBOT)
    assert model.geom_contype[scene.floor_geom_id] == 0


def test_overlapping_people_generate_no_contacts() -> None:
    persons = [ReplayedPerson(walker(), place(2.0, 2.0, 0.0)) for _ in range(3)]  # three people in one place
    scene = synthetic_scene(persons)
    mujoco.mj_forward(scene.model, scene.data)
    assert scene.data.ncon == 0


def test_set_people_writes_capsule_poses_and_hides_absent_people() -> None:
    persons = [
        ReplayedPerson(walker(), place(0, 1, 0)),
        ReplayedPerson(walker(), place(0, -1, 2), on_end="vanish", time_offset_s=5.0),
    ]
    scene = synthetic_scene(persons)
    joints, active = scene.set_people(0.7)
    mujoco.mj_kinematics(scene.model, scene.data)
    pos, quat = scene.people.bone_poses(joints)
    np.testing.assert_allclose(scene.data.mocap_pos[scene.person_mocap_ids[0]], pos[0])
    np.testing.assert_allclose(scene.data.mocap_quat[scene.person_mocap_ids[0]], quat[0])
    geom_pos = scene.data.geom_xpos[scene.person_geom_ids[0]]
    np.testing.assert_allclose(geom_pos, pos[0], atol=1e-9)
    assert active.tolist() == [True, False]
    assert np.all(scene.data.mocap_pos[scene.person_mocap_ids[1], 2] < -50.0)


def test_native_skeletons_pad_bone_arrays() -> None:
    native = walker().to_skeleton("nav17")  # stands in for a clip on another skeleton of a different size
    cmu = get_skeleton("cmu31")
    joints = np.zeros((native.num_frames, cmu.num_joints, 3), dtype=np.float32)
    joints[:] = native.joints[:, :1]  # every joint on the pelvis: a zero-size person, but a valid cmu31 clip
    joints[:, :17] = native.joints
    clip = native.replace(joints=joints, skeleton=cmu)
    scene = synthetic_scene([ReplayedPerson(walker(), place()), ReplayedPerson(clip, place(), skeleton="native")])
    assert scene.person_mocap_ids.shape == (2, 30)
    assert np.all(scene.person_mocap_ids[0, 16:] == -1) and np.all(scene.person_mocap_ids[1] >= 0)
    joints_now, _ = scene.set_people(0.3)
    assert joints_now.shape == (2, 31, 3) and scene.people.joint_mask.sum(axis=1).tolist() == [17, 31]


@pytest.mark.data
@pytest.mark.usefixtures("data_root")
def test_ten_people_build_fast() -> None:
    walkers = [{"clip": "cmu:07_01", "placement": {"x": i - 4.5, "y": 2.0, "heading_rad": -1.5}} for i in range(10)]
    scenario = load_scenario({**SCENARIO, "people": walkers})
    people = People.from_scenario(scenario)
    build_scene(scenario, people)  # warm-up
    start = time.perf_counter()
    scene = build_scene(scenario, people)
    elapsed = time.perf_counter() - start
    assert scene.model.nmocap == 160
    assert elapsed < 0.2

"""The MuJoCo scene: what it contains, its collision rules, the mocap capsules, its build time and the model pool."""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest
from test_humans import place, walker  # the synthetic walker shared by the simulation tests

from uptor_sim.sim import scene as scene_module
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


# --- the pool of compiled models ---------------------------------------------------------------------


def sized_walker(scale: float, x: float = 1.0, y: float = 1.0) -> ReplayedPerson:
    """A walker ``scale`` times the usual size, starting at ``(x, y)``, whose head sits on its neck (a
    zero-length bone: a sphere)."""
    clip = walker()
    joints = clip.joints * np.float32(scale)
    nav17 = get_skeleton("nav17")
    joints[:, nav17.index("head")] = joints[:, nav17.index("neck")]
    return ReplayedPerson(clip.replace(joints=joints), place(x, y, 2.0))


def pool_scenario(start_yaw_rad: float) -> dict[str, object]:
    """The test scenario under a name of its own (the pool is shared), with the robot starting at a given yaw."""
    robot = {"start": {"x": -3.0, "y": 0.5, "yaw_rad": start_yaw_rad}, "goal": {"x": 3.0, "y": 0.0}}
    return {**SCENARIO, "name": "pool-test", "robot": robot}


def model_values(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every array of a compiled model, and its options and statistics, by name."""
    values = {name: value for name in dir(model) if isinstance(value := getattr(model, name), np.ndarray)}
    for group in ("opt", "stat"):
        struct = getattr(model, group)
        for name in dir(struct):
            if not name.startswith("_") and isinstance(value := getattr(struct, name), float | int | np.ndarray):
                values[f"{group}.{name}"] = np.asarray(value)
    return values


def drive_into_people(scene: Scene, steps: int) -> list[tuple[np.ndarray, ...]]:
    """Drive the robot straight ahead for ``steps`` physics steps: its state and contacts after each."""
    scene.data.ctrl[scene.robot_actuator_ids] = (1.0, 0.0, 0.0)
    states = []
    for _ in range(steps):
        mujoco.mj_step(scene.model, scene.data)
        contacts = scene.data.contact[: scene.data.ncon]
        states.append((scene.data.qpos.copy(), scene.data.qvel.copy(), contacts.geom.copy(), contacts.dist.copy()))
    return states


def ray_hits(scene: Scene) -> list[tuple[float, int]]:
    """Distance and geom of the first hit of rays fanned out from above the robot's start, over every group."""
    hits = []
    for angle in np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False):
        geom = np.zeros(1, dtype=np.int32)
        origin, direction = np.array([-3.0, 0.5, 1.0]), np.array([np.cos(angle), np.sin(angle), -0.05])
        distance = mujoco.mj_ray(scene.model, scene.data, origin, direction, None, 1, scene.robot_body_id, geom)
        hits.append((distance, int(geom[0])))
    return hits


def test_a_pooled_model_equals_a_freshly_compiled_one() -> None:
    """A scene that reuses a dropped scene's model (other capsule sizes, another start yaw) has the model a
    compile gives, and the same physics, contacts and ray casts as a scene compiled afresh."""
    dropped = build_scene(load_scenario(pool_scenario(0.4)), [sized_walker(1.0), sized_walker(0.9)])
    reused_model = dropped.model
    del dropped
    scenario = load_scenario(pool_scenario(-2.2))
    ahead = (-3.0 + 1.2 * np.cos(-2.2), 0.5 + 1.2 * np.sin(-2.2))  # in the robot's way
    pooled = build_scene(scenario, [sized_walker(1.1, *ahead), sized_walker(0.8)])
    fresh = build_scene(scenario, [sized_walker(1.1, *ahead), sized_walker(0.8)])  # the pooled one lives: compiled
    assert pooled.model is reused_model and fresh.model is not reused_model
    assert int(mujoco.mjtGeom.mjGEOM_SPHERE) in pooled.model.geom_type[pooled.person_geom_ids]
    expected = model_values(fresh.model)
    for name, value in model_values(pooled.model).items():
        np.testing.assert_array_equal(value, expected[name], err_msg=name)
    pooled_run, fresh_run = drive_into_people(pooled, 150), drive_into_people(fresh, 150)
    assert any(len(geoms) for _, _, geoms, _ in fresh_run)  # the robot did reach someone
    for pooled_step, fresh_step in zip(pooled_run, fresh_run, strict=True):
        for pooled_value, fresh_value in zip(pooled_step, fresh_step, strict=True):
            np.testing.assert_array_equal(pooled_value, fresh_value)
    assert ray_hits(pooled) == ray_hits(fresh)


def test_a_scene_in_use_keeps_its_model_and_data() -> None:
    scenario = load_scenario(pool_scenario(0.0))
    first = build_scene(scenario, [sized_walker(1.0)])
    second = build_scene(scenario, [sized_walker(1.2)])
    assert second.model is not first.model and second.data is not first.data
    geoms = first.person_geom_ids[0]
    np.testing.assert_array_equal(first.model.geom_size[geoms, 1], first.half_lengths_m[0])
    model = first.model
    del first
    third = build_scene(scenario, [sized_walker(0.7)])
    assert third.model is model and third.data.time == 0.0


def test_the_pool_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(scene_module, "SCENE_POOL_SIZE", 2)
    for size in (6.0, 7.0, 8.0):
        arena = {"size_m": [size, size]}
        robot = {"start": {"x": -1.0, "y": 0.0}, "goal": {"x": 1.0, "y": 0.0}}
        build_scene(load_scenario({"name": "pool-bound", "arena": arena, "robot": robot}), [])
    assert len(scene_module._POOL) <= 2

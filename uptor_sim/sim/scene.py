"""The MuJoCo scene of a scenario, built in code: floor, walls, obstacles, lights, cameras, robot and people.

Every person is a set of mocap bodies, one capsule per bone, posed from the replayed clip at each
update; mocap bodies are kinematic, so people push the robot and are never pushed. Geom groups
(for rendering and for ray casts filtered by ``geomgroup``) and collision bits:

=====  ==================  =======  ===========  ==========================================
group  what                contype  conaffinity  collides with
=====  ==================  =======  ===========  ==========================================
0      floor               0        0            nothing (the robot moves on planar joints)
1      walls, obstacles    1        0            the robot
2      robot               2        1 | 4        walls, obstacles, people
3      people (capsules)   4        0            the robot (never each other)
=====  ==================  =======  ===========  ==========================================

Compiling a scene takes milliseconds, and a random scenario differs at every reset. Most of what differs
leaves the compiled structure alone (the people's capsule sizes, the tracking camera's pose), so
:func:`build_scene` keeps a pool of compiled models and reuses one whose structure matches, with the new
values written in: the model then equals what compiling would have given.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from uptor_sim.sim.humans import People, ReplayedPerson
from uptor_sim.sim.robot import ACTUATORS, JOINTS, ROBOT_MJCF
from uptor_sim.sim.scenario import Scenario

__all__ = [
    "CONTYPE_HUMAN",
    "CONTYPE_ROBOT",
    "CONTYPE_STATIC",
    "GROUP_FLOOR",
    "GROUP_HUMANS",
    "GROUP_ROBOT",
    "GROUP_STATIC",
    "HIDDEN_POS_M",
    "SCENE_POOL_SIZE",
    "RobotContacts",
    "Scene",
    "SceneLayout",
    "build_scene",
]

GROUP_FLOOR, GROUP_STATIC, GROUP_ROBOT, GROUP_HUMANS = 0, 1, 2, 3
CONTYPE_STATIC, CONTYPE_ROBOT, CONTYPE_HUMAN = 1, 2, 4
HIDDEN_POS_M = (0.0, 0.0, -100.0)  # where absent people wait, far below the floor
ROBOT_PREFIX = "robot/"
TRACKING_CAMERA, TOPDOWN_CAMERA = "tracking", "topdown"
_TRACKING_OFFSET_M = (-3.2, -1.6, 2.6)  # tracking camera position relative to the robot, in its start frame
PERSON_DENSITY_KG_M3 = 1000.0  # of the capsules: MuJoCo's default, given so that pooled models can weigh them too
SCENE_POOL_SIZE = 32  # compiled models kept: random scenarios come in about 20 structures (arena size, people)
_PERSON_COLOURS = (
    (0.90, 0.45, 0.25), (0.30, 0.65, 0.35), (0.60, 0.40, 0.75), (0.85, 0.70, 0.20), (0.25, 0.60, 0.80),
    (0.80, 0.35, 0.55), (0.55, 0.55, 0.30), (0.35, 0.45, 0.70), (0.75, 0.50, 0.40), (0.40, 0.70, 0.65),
)  # fmt: skip


class RobotContacts(NamedTuple):
    """What the robot touches now: ``bones [P, B]`` and ``people [P]`` bool, and any wall or obstacle."""

    bones: np.ndarray
    people: np.ndarray
    static: bool


@dataclass(eq=False)
class SceneLayout:
    """Where a compiled scene keeps the robot, the people, the static geoms and the cameras (indices into its
    MuJoCo arrays; see :class:`Scene`). Scenes sharing a pooled model share its layout."""

    robot_body_id: int
    robot_qpos_adr: np.ndarray
    robot_qvel_adr: np.ndarray
    robot_actuator_ids: np.ndarray
    robot_geom_ids: np.ndarray
    robot_sensor_site_id: int
    person_mocap_ids: np.ndarray
    person_geom_ids: np.ndarray
    floor_geom_id: int
    wall_geom_ids: np.ndarray
    obstacle_geom_ids: np.ndarray
    tracking_camera_id: int
    topdown_camera_id: int


@dataclass(eq=False)
class Scene(SceneLayout):
    """A compiled scene and the indices that tie its MuJoCo arrays to the robot and the people.

    ``person_mocap_ids`` and ``person_geom_ids`` are ``[P, B]`` (-1 where a person's skeleton has
    fewer bones than the largest); ``bone_joints [P, B, 2]`` are (parent, child) joint indices of
    each capsule, ``half_lengths_m`` and ``radii_m`` its fixed size.

    The scene owns its ``model`` and ``data`` while it lives; once it is gone, :func:`build_scene` may hand
    them to another scene with other values written in. Keep the scene, not only its model or data.
    """

    scenario: Scenario
    model: mujoco.MjModel
    data: mujoco.MjData
    people: People
    _geom_bone: np.ndarray = field(init=False, repr=False)
    _geom_robot: np.ndarray = field(init=False, repr=False)
    _geom_static: np.ndarray = field(init=False, repr=False)
    _mocap_rows: np.ndarray | slice = field(init=False, repr=False)
    _bone_rows: np.ndarray | slice = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ngeom, mask = self.model.ngeom, self.people.bone_mask
        self._geom_bone = np.full(ngeom, -1, dtype=np.int64)
        self._geom_bone[self.person_geom_ids[mask]] = np.flatnonzero(mask)
        self._geom_robot = np.zeros(ngeom, dtype=bool)
        self._geom_robot[self.robot_geom_ids] = True
        self._geom_static = np.zeros(ngeom, dtype=bool)
        self._geom_static[np.concatenate([self.wall_geom_ids, self.obstacle_geom_ids])] = True
        rows, bones = self.person_mocap_ids[mask], np.flatnonzero(mask)
        if mask.all() and len(rows) and np.array_equal(rows, np.arange(rows[0], rows[0] + len(rows))):
            # one skeleton for everybody (the usual case): plain slices instead of fancy indexing
            rows, bones = slice(int(rows[0]), int(rows[0]) + len(rows)), slice(None)
        self._mocap_rows, self._bone_rows = rows, bones

    @property
    def bone_joints(self) -> np.ndarray:
        """``[P, B, 2]`` (parent, child) joint indices of every capsule."""
        return self.people.bones

    @property
    def half_lengths_m(self) -> np.ndarray:
        """``[P, B]`` capsule half-lengths (0 for a sphere)."""
        return self.people.half_lengths_m

    @property
    def radii_m(self) -> np.ndarray:
        """``[P, B]`` capsule radii."""
        return self.people.radii_m

    def visual_options(self) -> mujoco.MjvOption:
        """Render options that show every scene group (MuJoCo shows only groups 0-2 by default)."""
        options = mujoco.MjvOption()
        options.geomgroup[: GROUP_HUMANS + 1] = 1
        return options

    def reset(self) -> None:
        """Everything at time zero: the robot at its start pose and at rest, people at their first poses."""
        mujoco.mj_resetData(self.model, self.data)
        start = self.scenario.robot.start
        self.data.qpos[self.robot_qpos_adr] = (start.x, start.y, start.yaw_rad)
        self.set_people(0.0)
        mujoco.mj_forward(self.model, self.data)

    def set_people(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose every person's capsules for sim time ``t_s``; returns ``(joints [P, J, 3], active [P])``."""
        joints, active = self.people.state_at(t_s)
        self.place_people(*self.people.bone_poses(joints), active)
        return joints, active

    def place_people(self, pos: np.ndarray, quat: np.ndarray, active: np.ndarray) -> None:
        """Put the capsules at ``pos [P, B, 3]`` and ``quat [P, B, 4]`` (from ``People.bone_poses``); people not
        ``active [P]`` wait out of sight below the floor."""
        if not active.all():
            pos = pos.copy()
            pos[~active] = HIDDEN_POS_M
        self.data.mocap_pos[self._mocap_rows] = pos.reshape(-1, 3)[self._bone_rows]
        self.data.mocap_quat[self._mocap_rows] = quat.reshape(-1, 4)[self._bone_rows]

    def robot_contacts(self) -> RobotContacts:
        """The people's bones and the static geoms in contact with any robot geom, from ``data.contact``."""
        bones = np.zeros(self.people.bone_mask.shape, dtype=bool)
        pairs = self.data.contact.geom[: self.data.ncon]
        first_is_robot = self._geom_robot[pairs[:, 0]]
        touching = first_is_robot ^ self._geom_robot[pairs[:, 1]]
        other = np.where(first_is_robot, pairs[:, 1], pairs[:, 0])[touching]
        hit = self._geom_bone[other]
        bones.reshape(-1)[hit[hit >= 0]] = True
        return RobotContacts(bones, bones.any(axis=1), bool(self._geom_static[other].any()))


def _look_at_quat(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera orientation (w, x, y, z) looking from ``eye`` at ``target`` with world +z up in the image."""
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross((0.0, 0.0, 1.0), back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, back]).ravel())
    return quat


def _yaw_quat(yaw_rad: float) -> list[float]:
    return [math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)]


def _add_environment(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """Textures, floor, walls, obstacles, lights and the top-down camera."""
    arena = scenario.arena
    half_x, half_y = arena.size_m[0] / 2, arena.size_m[1] / 2
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.85],
        rgb2=[0.1, 0.12, 0.15],
        width=256,
        height=256,
    )
    spec.add_texture(
        name="checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.78, 0.78, 0.76],
        rgb2=[0.62, 0.63, 0.62],
        width=256,
        height=256,
    )
    floor_material = spec.add_material(name="floor", texrepeat=[1.0, 1.0], texuniform=True, reflectance=0.05)
    floor_material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "checker"
    spec.add_material(name="wall", rgba=[0.72, 0.66, 0.58, 1.0])
    spec.add_material(name="obstacle", rgba=[0.45, 0.5, 0.58, 1.0])
    world = spec.worldbody
    static = {"contype": CONTYPE_STATIC, "conaffinity": 0, "group": GROUP_STATIC}
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[half_x + 2.0, half_y + 2.0, 0.1],
        material="floor",
        contype=0,
        conaffinity=0,
        group=GROUP_FLOOR,
    )
    if arena.walls:
        t, h = arena.wall_thickness_m, arena.wall_height_m
        for name, pos, size in (
            ("wall_+x", (half_x + t / 2, 0.0), (t / 2, half_y + t)),
            ("wall_-x", (-half_x - t / 2, 0.0), (t / 2, half_y + t)),
            ("wall_+y", (0.0, half_y + t / 2), (half_x + t, t / 2)),
            ("wall_-y", (0.0, -half_y - t / 2), (half_x + t, t / 2)),
        ):
            world.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[*pos, h / 2],
                size=[*size, h / 2],
                material="wall",
                **static,
            )
    for i, box in enumerate(arena.boxes):
        sx, sy, sz = box.size_m
        world.add_geom(
            name=f"box{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[box.x, box.y, sz / 2],
            quat=_yaw_quat(box.yaw_rad),
            size=[sx / 2, sy / 2, sz / 2],
            material="obstacle",
            **static,
        )
    for i, cyl in enumerate(arena.cylinders):
        world.add_geom(
            name=f"cylinder{i}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            pos=[cyl.x, cyl.y, cyl.height_m / 2],
            size=[cyl.radius_m, cyl.height_m / 2, 0.0],
            material="obstacle",
            **static,
        )
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0, 0, 10],
        dir=[0.3, 0.2, -1],
        diffuse=[0.5, 0.5, 0.5],
        specular=[0.1, 0.1, 0.1],
        castshadow=True,
    )
    world.add_light(
        name="fill",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0, 0, 10],
        dir=[-0.4, -0.3, -1],
        diffuse=[0.2, 0.2, 0.2],
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )
    fovy_deg = 50.0
    height_m = (max(half_x, half_y) + 1.0) / math.tan(math.radians(fovy_deg / 2))
    world.add_camera(name=TOPDOWN_CAMERA, pos=[0.0, 0.0, height_m], quat=[1.0, 0.0, 0.0, 0.0], fovy=fovy_deg)
    spec.visual.headlight.ambient = [0.15, 0.15, 0.15]
    spec.visual.headlight.diffuse = [0.15, 0.15, 0.15]
    spec.visual.map.zfar = 4.0 * height_m
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 960


def _add_robot(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """Attach the robot MJCF at the origin (its joints carry the pose) with a camera that follows it."""
    robot = mujoco.MjSpec.from_file(str(ROBOT_MJCF))
    spec.attach(robot, prefix=ROBOT_PREFIX, frame=spec.worldbody.add_frame())
    eye, quat = _tracking_pose(scenario.robot.start.yaw_rad)
    spec.body(f"{ROBOT_PREFIX}base").add_camera(
        name=TRACKING_CAMERA, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=eye, quat=quat, fovy=60.0
    )


def _tracking_pose(start_yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """``(pos [3], quat [4])`` of the tracking camera in the robot's base frame.

    ``trackcom`` keeps the camera's world offset from the robot as it is at qpos0 (robot at the origin,
    yaw 0), so the offset is written in the start heading's frame to look along the start heading.
    """
    c, s = math.cos(start_yaw_rad), math.sin(start_yaw_rad)
    ox, oy, oz = _TRACKING_OFFSET_M
    eye = np.asarray([c * ox - s * oy, s * ox + c * oy, oz])
    return eye, _look_at_quat(eye, np.asarray([0.0, 0.0, 0.5]))


def _add_people(spec: mujoco.MjSpec, people: People) -> list[list[tuple[mujoco.MjsBody, mujoco.MjsGeom]]]:
    """One mocap body with one capsule (a sphere for a zero-length bone) per bone of every person."""
    added = []
    for p, person in enumerate(people.persons):
        rgba = [*_PERSON_COLOURS[p % len(_PERSON_COLOURS)], 1.0]
        names = person.skeleton.names
        row = []
        for (parent, child), radius, half in zip(person.bones, person.radii_m, person.half_lengths_m, strict=True):
            name = f"person{p}/{names[parent]}-{names[child]}"
            body = spec.worldbody.add_body(name=name, mocap=True, pos=list(HIDDEN_POS_M))
            shape = mujoco.mjtGeom.mjGEOM_CAPSULE if half > 0 else mujoco.mjtGeom.mjGEOM_SPHERE
            geom = body.add_geom(
                name=name,
                type=shape,
                size=[float(radius), float(half), 0.0],
                density=PERSON_DENSITY_KG_M3,
                rgba=rgba,
                contype=CONTYPE_HUMAN,
                conaffinity=0,
                group=GROUP_HUMANS,
            )
            row.append((body, geom))
        added.append(row)
    return added


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, names: Sequence[str]) -> np.ndarray:
    return np.asarray([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.int64)


@dataclass(eq=False)
class _Compiled:
    """A compiled model in the pool, with its data, its layout, and the scene using them (a dead reference: none)."""

    structure: Hashable
    model: mujoco.MjModel
    data: mujoco.MjData
    layout: SceneLayout
    user: weakref.ref[Scene]


_POOL: list[_Compiled] = []  # least recently handed out first
_POOL_LOCK = threading.Lock()


def build_scene(scenario: Scenario, people: Sequence[ReplayedPerson] | People) -> Scene:
    """The scene of ``scenario`` with ``people``, reset to time zero.

    A compiled model of the same structure (:func:`_structure`) whose scene is gone is taken from the pool of the
    ``SCENE_POOL_SIZE`` latest ones, with this scenario's values written in (:func:`_write_values`); else the
    scene is compiled and its model joins the pool. Either way the scene's model and data are its own.
    """
    people = people if isinstance(people, People) else People(people)
    structure = _structure(scenario, people)
    with _POOL_LOCK:
        compiled = _take_free(structure)
        if compiled is not None:
            _write_values(compiled, scenario, people)
            scene = Scene(
                **vars(compiled.layout), scenario=scenario, model=compiled.model, data=compiled.data, people=people
            )
            compiled.user = weakref.ref(scene)
    if compiled is None:
        model, layout = _compile(scenario, people)
        scene = Scene(**vars(layout), scenario=scenario, model=model, data=mujoco.MjData(model), people=people)
        with _POOL_LOCK:
            _POOL.append(_Compiled(structure, scene.model, scene.data, layout, weakref.ref(scene)))
            del _POOL[:-SCENE_POOL_SIZE]
    scene.reset()
    return scene


def _structure(scenario: Scenario, people: People) -> Hashable:
    """What a compiled scene's arrays are laid out by: the model name, the arena, the physics step and, per
    person, the skeleton and which bones are spheres. Capsule sizes and the robot's start are values in them."""
    return (
        scenario.name,
        scenario.arena,
        scenario.physics_timestep_s,
        tuple((person.skeleton, tuple(person.half_lengths_m <= 0.0)) for person in people.persons),
    )


def _take_free(structure: Hashable) -> _Compiled | None:
    """The most recently used pooled model of ``structure`` that no scene uses, moved to the pool's end."""
    for index in range(len(_POOL) - 1, -1, -1):
        compiled = _POOL[index]
        if compiled.structure == structure and compiled.user() is None:
            _POOL.append(_POOL.pop(index))
            return compiled
    return None


def _compile(scenario: Scenario, people: People) -> tuple[mujoco.MjModel, SceneLayout]:
    """Compile the scene of ``scenario`` with ``people``: its model and where everything is in it."""
    spec = mujoco.MjSpec()
    spec.modelname = scenario.name
    spec.option.timestep = scenario.physics_timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _add_environment(spec, scenario)
    _add_robot(spec, scenario)
    added = _add_people(spec, people)
    model = spec.compile()

    robot_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{ROBOT_PREFIX}base")
    joints = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, [ROBOT_PREFIX + j for j in JOINTS])
    shape = people.bone_mask.shape
    mocap_ids, geom_ids = np.full(shape, -1, dtype=np.int64), np.full(shape, -1, dtype=np.int64)
    for p, row in enumerate(added):
        for b, (body, geom) in enumerate(row):
            mocap_ids[p, b] = model.body_mocapid[body.id]
            geom_ids[p, b] = geom.id
    geom_names = [model.geom(g).name for g in range(model.ngeom)]
    layout = SceneLayout(
        robot_body_id=robot_body,
        robot_qpos_adr=model.jnt_qposadr[joints].astype(np.int64),
        robot_qvel_adr=model.jnt_dofadr[joints].astype(np.int64),
        robot_actuator_ids=_ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, [ROBOT_PREFIX + a for a in ACTUATORS]),
        robot_geom_ids=np.flatnonzero(model.geom_bodyid == robot_body),
        robot_sensor_site_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{ROBOT_PREFIX}sensor"),
        person_mocap_ids=mocap_ids,
        person_geom_ids=geom_ids,
        floor_geom_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor"),
        wall_geom_ids=np.asarray([g for g, n in enumerate(geom_names) if n.startswith("wall_")], dtype=np.int64),
        obstacle_geom_ids=np.asarray(
            [g for g, n in enumerate(geom_names) if n.startswith(("box", "cylinder"))], dtype=np.int64
        ),
        tracking_camera_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, TRACKING_CAMERA),
        topdown_camera_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, TOPDOWN_CAMERA),
    )
    return model, layout


def _write_values(compiled: _Compiled, scenario: Scenario, people: People) -> None:
    """Write into a pooled model what differs between scenes of one structure, as the compiler computes it.

    That is each capsule's size, bounding sphere and box (collision detection reads them; written here, not left
    to ``mj_setConst``, which derives them from the size in some MuJoCo releases only), the mass and inertia of
    its mocap body, the tracking camera's pose, then what MuJoCo derives from them: ``mj_setConst`` (camera
    offsets, subtree masses) and the model statistics (:func:`_set_statistic`).
    """
    model, data, layout = compiled.model, compiled.data, compiled.layout
    mask = people.bone_mask
    geoms = layout.person_geom_ids[mask]
    bodies = model.geom_bodyid[geoms]
    radius, half = people.radii_m[mask], people.half_lengths_m[mask]
    zero = np.zeros_like(radius)
    model.geom_size[geoms] = np.column_stack([radius, half, zero])
    model.geom_rbound[geoms] = radius + half  # a sphere's half length is 0
    model.geom_aabb[geoms] = np.column_stack([zero, zero, zero, radius, radius, radius + half])
    model.bvh_aabb[model.body_bvhadr[bodies]] = model.geom_aabb[geoms]  # one geom per body: the box is its box
    model.body_mass[bodies], model.body_inertia[bodies] = _capsule_inertia(radius, half)
    eye, quat = _tracking_pose(scenario.robot.start.yaw_rad)
    model.cam_pos[layout.tracking_camera_id] = eye
    mujoco.mju_normalize4(quat)  # as the compiler does
    model.cam_quat[layout.tracking_camera_id] = quat
    mujoco.mj_resetData(model, data)  # the constants are taken at qpos0, people at their mocap home
    mujoco.mj_setConst(model, data)
    _set_statistic(model, data)


def _capsule_inertia(radius: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(mass [N], inertia [N, 3])`` of solid capsules (spheres where ``half`` is 0) about their centres, in
    their frames, as MuJoCo's compiler computes them (the same operations in the same order)."""
    height = 2 * half
    sphere = half <= 0.0
    volume = np.where(
        sphere,
        4 * math.pi * radius * radius * radius / 3,
        math.pi * (radius * radius * height + 4 * radius * radius * radius / 3),
    )
    mass = PERSON_DENSITY_KG_M3 * volume
    cap_mass = mass * 4 * radius / (4 * radius + 3 * height)  # the two half spheres
    tube_mass = mass - cap_mass
    cap_inertia = 2 * cap_mass * radius * radius / 5
    across = tube_mass * (3 * radius * radius + height * height) / 12
    across += cap_inertia + cap_mass * height * (3 * radius + 2 * height) / 8  # the caps about the centre
    along = tube_mass * radius * radius / 2 + cap_inertia
    ball = 2 * mass * radius * radius / 5
    inertia = np.where(sphere[:, None], ball[:, None], np.column_stack([across, across, along]))
    return mass, inertia


def _set_statistic(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """``model.stat`` (the bounding box's centre and extent, mean body size and mass) as the compiler computes it
    at qpos0: ``mj_setConst`` leaves it alone, and rendering scales its clipping planes and markers by it.
    ``data`` must be reset (qpos0, people at their mocap home); the scene has no height fields or flexes."""
    mujoco.mj_kinematics(model, data)
    bound = model.geom_rbound.copy()
    planes = (bound <= 0.0) & (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    plane_size = np.maximum(model.geom_size[:, 0], model.geom_size[:, 1])
    bound[planes] = np.where(plane_size[planes] != 0.0, plane_size[planes] * 0.1, 0.01)
    points = np.concatenate([data.xpos[1:], data.xipos[1:], data.xanchor, data.site_xpos])
    low = np.minimum(points.min(axis=0), (data.geom_xpos - bound[:, None]).min(axis=0))
    high = np.maximum(points.max(axis=0), (data.geom_xpos + bound[:, None]).max(axis=0))
    model.stat.center[:] = (low + high) * 0.5
    extent = max(1e-5, float((high - low).max()))
    # a body's size: its farthest joint anchor (for it and its parent) or geom surface from its centre of mass
    size = np.zeros(model.nbody)
    joint_bodies = model.jnt_bodyid
    for owner in (joint_bodies, model.body_parentid[joint_bodies]):
        np.maximum.at(size, owner, _distance(data.xipos[owner], data.xanchor))
    size[0] = 0.0
    solid = np.flatnonzero((model.geom_rbound > 0.0) & (model.geom_bodyid > 0))
    owner = model.geom_bodyid[solid]
    np.maximum.at(size, owner, model.geom_rbound[solid] + _distance(data.xipos[owner], data.geom_xpos[solid]))
    bodies = model.nbody - 1
    meansize = float(np.cumsum(np.maximum(size[1:], 1e-5) / bodies)[-1])  # summed in order, as MuJoCo does
    model.stat.meansize = meansize
    model.stat.extent = max(extent, 2 * meansize)
    model.stat.meanmass = float(np.cumsum(model.body_mass[1:])[-1] / bodies)


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[N]`` Euclidean distances between rows of ``a`` and ``b`` (``[N, 3]``), summed x, y, z as MuJoCo does."""
    d = a - b
    return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])

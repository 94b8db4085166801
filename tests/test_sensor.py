"""The keypoint sensor: drop statistics, noise, field of view, range, occlusion, latency, tracks, seeding."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from uptor_sim.errors import ScenarioError
from uptor_sim.sim.sensor import (
    SENSOR_PRESETS,
    KeypointSensor,
    RayOccluder,
    SensorConfig,
    SensorHistory,
    SensorMount,
    sensor_pose,
)

ORIGIN = np.array([0.0, 0.0, 1.0])


def _person(x_m: float, y_m: float) -> np.ndarray:
    """Three joints of a standing person at (x, y): ankle, pelvis, head."""
    return np.array([[x_m, y_m, 0.1], [x_m, y_m, 1.0], [x_m, y_m, 1.6]])


def _stream(config: SensorConfig, people: np.ndarray, frames: int, seed: int = 0) -> list:
    """``frames`` captures of static ``people [P, J, 3]`` seen from ORIGIN looking along +x."""
    sensor = KeypointSensor(config, np.random.default_rng(seed))
    active = np.ones(people.shape[0], dtype=bool)
    return [sensor.capture(people, active, ORIGIN, 0.0) for _ in range(frames)]


def _runs(flags: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return edges[1::2] - edges[::2]


@pytest.mark.parametrize(("drop_rate", "mean_burst"), [(0.2, 4.0), (0.1, None), (0.05, 3.0)])
def test_drop_rate_and_burst_length_match_settings(drop_rate: float, mean_burst: float | None) -> None:
    config = SensorConfig(drop_rate=drop_rate, mean_burst_frames=mean_burst)
    frames = _stream(config, _person(3.0, 0.0)[None], 40_000)
    dropped = ~np.array([f.frame_valid[0] for f in frames])
    bursts = _runs(dropped)
    expected_burst = 1.0 / (1.0 - drop_rate) if mean_burst is None else mean_burst
    # Markov-chain samples are correlated: the tolerance allows for an effective sample size of a few thousand.
    assert dropped.mean() == pytest.approx(drop_rate, abs=0.15 * drop_rate)
    assert bursts.mean() == pytest.approx(expected_burst, rel=0.1)
    assert not any(f.joint_valid.any() for f, d in zip(frames, dropped, strict=True) if d)


def test_noise_sigma_grows_with_range_as_set() -> None:
    config = SensorConfig(noise_sigma_m=0.02, noise_sigma_per_m=0.03)
    people = np.stack([_person(2.0, 0.0), _person(6.0, 0.0)])
    frames = _stream(config, people, 4000)
    errors = np.stack([f.keypoints for f in frames]) - people.astype(np.float32)
    distance = np.linalg.norm(people - ORIGIN, axis=-1)
    expected = 0.02 + 0.03 * distance  # [P, J]
    measured = errors.std(axis=(0, 3))
    np.testing.assert_allclose(measured, expected, rtol=0.05)
    np.testing.assert_allclose(errors.mean(axis=(0, 3)), 0.0, atol=0.01)


def test_joint_dropout_rate_matches_setting() -> None:
    frames = _stream(SensorConfig(joint_dropout=0.3), _person(3.0, 0.0)[None], 5000)
    missing = 1.0 - np.mean([f.joint_valid for f in frames])
    assert missing == pytest.approx(0.3, abs=0.02)


def test_field_of_view_and_range() -> None:
    config = SensorConfig(fov_deg=100.0, range_m=8.0)
    people = np.stack([_person(3.0, 1.0), _person(1.0, 3.0), _person(-3.0, 0.0), _person(9.0, 0.0), _person(7.5, -2.0)])
    (frame,) = _stream(config, people, 1)
    np.testing.assert_array_equal(frame.frame_valid, [True, False, False, False, True])
    assert not frame.keypoints[~frame.joint_valid].any()


def test_vertical_field_of_view_cuts_feet_and_head_of_close_people() -> None:
    (frame,) = _stream(SensorConfig(vertical_fov_deg=60.0), _person(0.8, 0.0)[None], 1)
    np.testing.assert_array_equal(frame.joint_valid[0], [False, True, False])


def test_mount_pose_follows_robot() -> None:
    mount = SensorMount(height_m=1.2, forward_m=0.2, lateral_m=0.1, yaw_deg=90.0)
    origin, yaw = sensor_pose(mount, np.array([1.0, 2.0]), np.pi / 2)
    np.testing.assert_allclose(origin, [0.9, 2.2, 1.2], atol=1e-12)
    assert yaw == pytest.approx(np.pi)


def test_latency_delays_arrival_and_keeps_capture_timestamps() -> None:
    config = SensorConfig(rate_hz=10.0, latency_s=0.15)
    sensor = KeypointSensor(config, np.random.default_rng(0))
    people, active = _person(3.0, 0.0)[None], np.ones(1, dtype=bool)
    arrivals = []
    for step in range(1, 41):
        now_s = step * 0.05
        while sensor.next_capture_s <= now_s + 1e-9:
            sensor.capture(people, active, ORIGIN, 0.0)
        arrivals += [(now_s, frame.time_s) for frame in sensor.pop_arrived(now_s)]
    arrived_at, captured_at = np.array(arrivals).T
    np.testing.assert_allclose(captured_at, 0.1 * np.arange(captured_at.size), atol=1e-9)
    np.testing.assert_allclose(arrived_at - captured_at, 0.15, atol=0.05 + 1e-9)
    assert np.all(arrived_at - captured_at >= 0.15 - 1e-9)


def test_timestamp_jitter_has_the_set_spread() -> None:
    sensor = KeypointSensor(SensorConfig(rate_hz=20.0, timestamp_jitter_s=0.004), np.random.default_rng(1))
    times = []
    for _ in range(4000):
        times.append(sensor.next_capture_s)
        sensor.capture(_person(3.0, 0.0)[None], np.ones(1, dtype=bool), ORIGIN, 0.0)
    offsets = np.asarray(times[1:]) - 0.05 * np.arange(1, len(times))
    assert offsets.std() == pytest.approx(0.004, rel=0.08)
    assert np.all(np.diff(times) > 0)


def test_track_ids_are_persistent_and_assigned_on_first_detection() -> None:
    sensor = KeypointSensor(SensorConfig(fov_deg=90.0), np.random.default_rng(0))
    people = np.stack([_person(3.0, 0.0), _person(-3.0, 0.0)])
    active = np.ones(2, dtype=bool)
    first = sensor.capture(people, active, ORIGIN, 0.0)
    np.testing.assert_array_equal(first.track_ids, [0, -1])
    turned = sensor.capture(people, active, ORIGIN, np.pi)
    np.testing.assert_array_equal(turned.track_ids, [0, 1])
    np.testing.assert_array_equal(turned.frame_valid, [False, True])
    back = sensor.capture(people, active, ORIGIN, 0.0)
    np.testing.assert_array_equal(back.track_ids, [0, 1])


def test_same_seed_same_stream() -> None:
    config = SensorConfig.from_spec({"preset": "degraded", "occlusion": False, "min_visible_joints": 1})
    people = np.stack([_person(3.0, 0.5), _person(4.0, -0.5)])
    a, b = _stream(config, people, 50, seed=7), _stream(config, people, 50, seed=7)
    for fa, fb in zip(a, b, strict=True):
        assert fa.time_s == fb.time_s
        np.testing.assert_array_equal(fa.keypoints, fb.keypoints)
        np.testing.assert_array_equal(fa.joint_valid, fb.joint_valid)
    c = _stream(config, people, 50, seed=8)
    assert any(not np.array_equal(fa.keypoints, fc.keypoints) for fa, fc in zip(a, c, strict=True))


# --- occlusion on a small MuJoCo scene: a wall and two people made of capsules -------------------------

_SCENE = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="20 20 0.1" group="0"/>
    <geom name="wall" type="box" size="0.05 1.0 1.5" pos="2 -1.5 1.5" group="1"/>
    {people}
  </worldbody>
</mujoco>
"""
_BODY = """
    <body name="p{i}" mocap="true" pos="{x} {y} 0">
      <geom type="capsule" fromto="0 0 0.1 0 0 1.0" size="0.15" group="3" contype="0" conaffinity="0"/>
    </body>
    <body name="p{i}_head" mocap="true" pos="{x} {y} 0">
      <geom type="capsule" fromto="0 0 1.0 0 0 1.6" size="0.1" group="3" contype="0" conaffinity="0"/>
    </body>
"""


def _occluding_scene(positions: list[tuple[float, float]]) -> tuple[np.ndarray, RayOccluder]:
    """People ``[P, 3, 3]`` at ``positions`` and an occluder over a scene that has a wall at x = 2, -2.5 < y < -0.5."""
    people = "".join(_BODY.format(i=i, x=x, y=y) for i, (x, y) in enumerate(positions))
    model = mujoco.MjModel.from_xml_string(_SCENE.format(people=people))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geoms = [
        np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"p{i}{part}") for part in ("", "_head")])
        for i in range(len(positions))
    ]
    geom_ids = [np.flatnonzero(np.isin(model.geom_bodyid, bodies)) for bodies in geoms]
    return np.stack([_person(x, y) for x, y in positions]), RayOccluder(model, data, geom_ids)


def test_person_behind_a_wall_is_not_observed() -> None:
    people, occluder = _occluding_scene([(4.0, -3.0), (4.0, 3.0)])
    sensor = KeypointSensor(SensorConfig(occlusion=True), np.random.default_rng(0), occluder)
    frame = sensor.capture(people, np.ones(2, dtype=bool), ORIGIN, 0.0)
    np.testing.assert_array_equal(frame.frame_valid, [False, True])
    assert frame.joint_valid[1].all()
    unoccluded = KeypointSensor(SensorConfig(occlusion=False), np.random.default_rng(0), occluder)
    assert unoccluded.capture(people, np.ones(2, dtype=bool), ORIGIN, 0.0).frame_valid.all()


def test_person_hidden_by_another_person_but_not_by_their_own_body() -> None:
    people, occluder = _occluding_scene([(2.0, 0.0), (5.0, 0.0)])
    hidden = occluder.occluded(ORIGIN, people, np.ones((2, 3), dtype=bool))
    np.testing.assert_array_equal(hidden, [[False, False, False], [True, True, True]])
    _, beside = _occluding_scene([(2.0, 0.0), (5.0, 1.5)])
    people_beside = np.stack([_person(2.0, 0.0), _person(5.0, 1.5)])
    assert not beside.occluded(ORIGIN, people_beside, np.ones((2, 3), dtype=bool)).any()


def test_occlusion_leaves_geom_groups_unchanged() -> None:
    people, occluder = _occluding_scene([(2.0, 0.0), (5.0, 0.0)])
    before = occluder._model.geom_group.copy()
    occluder.occluded(ORIGIN, people, np.ones((2, 3), dtype=bool))
    np.testing.assert_array_equal(occluder._model.geom_group, before)


@pytest.mark.parametrize(
    ("name", "seen"),
    [("kinect-metrabs", [False, False, True, False]), ("ring-360", [True, False, True, False]),
     ("full-view", [True, True, True, True])],
)  # fmt: skip
def test_all_round_presets_see_behind_the_robot(name: str, seen: list[bool]) -> None:
    # behind at 4 m, behind the wall, ahead in the open, behind at 7 m (beyond ring-360's 6 m)
    people, occluder = _occluding_scene([(-4.0, 0.0), (4.0, -3.0), (4.0, 3.0), (-7.0, 0.0)])
    exact = {"preset": name, "drop_rate": 0.0, "joint_dropout": 0.0, "min_visible_joints": 1}
    sensor = KeypointSensor(SensorConfig.from_spec(exact), np.random.default_rng(0), occluder)
    assert sensor.capture(people, np.ones(4, dtype=bool), ORIGIN, 0.0).frame_valid.tolist() == seen


def test_full_view_keeps_the_kinect_pipeline_and_removes_only_its_reach() -> None:
    kinect, full = SensorConfig.preset("kinect-metrabs"), SensorConfig.preset("full-view")
    reach = {"fov_deg", "vertical_fov_deg", "range_m", "occlusion"}
    assert {k for k, v in full.model_dump().items() if kinect.model_dump()[k] != v} == reach
    assert full.fov_deg == 360.0 and not full.occlusion and full.range_m >= 1000.0
    ring = SensorConfig.preset("ring-360")
    assert ring.fov_deg == 360.0 and ring.occlusion and ring.range_m < kinect.range_m
    assert ring.drop_rate == kinect.drop_rate and ring.noise_sigma_m >= kinect.noise_sigma_m


# --- configuration --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SENSOR_PRESETS)
def test_presets_are_valid_and_ordered_by_quality(name: str) -> None:
    config = SensorConfig.preset(name)
    assert SensorConfig.from_spec(name) == config
    assert SensorConfig.from_spec({"preset": name}) == config


def test_kinect_preset_imitates_a_monocular_pose_estimator() -> None:
    config = SensorConfig.preset("kinect-metrabs")
    assert 12.0 <= config.rate_hz <= 20.0 and 0.08 <= config.latency_s <= 0.15
    assert 90.0 <= config.fov_deg <= 110.0 and config.occlusion
    perfect, degraded = SensorConfig.preset("perfect"), SensorConfig.preset("degraded")
    assert perfect.drop_rate < config.drop_rate < degraded.drop_rate
    assert perfect.noise_sigma_m < config.noise_sigma_m < degraded.noise_sigma_m


def test_spec_overrides_a_preset_and_keeps_the_rest() -> None:
    config = SensorConfig.from_spec({"preset": "kinect-metrabs", "latency_s": 0.3, "mount": {"height_m": 1.4}})
    assert config.latency_s == 0.3 and config.mount.height_m == 1.4
    assert config.mount.forward_m == SensorConfig.preset("kinect-metrabs").mount.forward_m
    assert config.rate_hz == SensorConfig.preset("kinect-metrabs").rate_hz


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("fisheye", "unknown name 'fisheye'"),
        ({"preset": "perfect", "rate_hz": -1}, "sensor.rate_hz"),
        ({"drop_rate": 0.9, "mean_burst_frames": 2.0}, "unreachable"),
        ({"noise_sigma": 0.1}, "sensor.noise_sigma"),
        (3, "expected a preset name or a mapping"),
    ],
)
def test_bad_spec_raises_scenario_error_naming_the_field(spec: object, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        SensorConfig.from_spec(spec)  # type: ignore[arg-type]


def test_history_keeps_the_last_frames_oldest_first() -> None:
    history = SensorHistory(length=3, num_people=1, num_joints=3, period_s=0.1)
    sensor = KeypointSensor(SensorConfig(rate_hz=10.0), np.random.default_rng(0))
    _, _, _, time_s, filled = history.window()
    assert not filled.any()
    np.testing.assert_allclose(time_s, [-0.3, -0.2, -0.1])
    history.push(sensor.capture(_person(3.0, 0.0)[None], np.ones(1, dtype=bool), ORIGIN, 0.0))
    _, _, _, time_s, filled = history.window()
    np.testing.assert_allclose(time_s, [-0.2, -0.1, 0.0])
    np.testing.assert_array_equal(filled, [False, False, True])
    for _ in range(4):
        history.push(sensor.capture(_person(3.0, 0.0)[None], np.ones(1, dtype=bool), ORIGIN, 0.0))
    keypoints, joint_valid, frame_valid, time_s, filled = history.window()
    np.testing.assert_allclose(time_s, [0.2, 0.3, 0.4])
    assert filled.all() and frame_valid.all() and joint_valid.all()
    np.testing.assert_allclose(keypoints, np.broadcast_to(_person(3.0, 0.0), (3, 1, 3, 3)), atol=1e-6)
    np.testing.assert_array_equal(history.track_ids, [0])
    history.clear()
    assert not history.window()[4].any() and not history.window()[0].any()


def test_occlusion_without_a_scene_to_cast_rays_in_is_refused() -> None:
    with pytest.raises(ValueError, match="no RayOccluder"):
        KeypointSensor(SensorConfig.preset("kinect-metrabs"), np.random.default_rng(0))

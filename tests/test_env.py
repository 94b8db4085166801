"""HumanNav-v0: Gymnasium API conformance, reproducibility, observations, reward, termination, rendering."""

from __future__ import annotations

import signal
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uptor_sim  # noqa: F401  (registers the environment)
from uptor_sim.envs.nav import HumanNavEnv
from uptor_sim.errors import ScenarioError

pytestmark = pytest.mark.data
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
CROSSING = SCENARIOS / "crossing.yaml"
STANDING = SCENARIOS / "standing_person.yaml"


@pytest.fixture(autouse=True)
def _needs_data(data_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UPTOR_SIM_DATA", str(data_root))


def _make(scenario: Any = CROSSING, **kwargs: Any) -> HumanNavEnv:
    return gym.make("uptor_sim/HumanNav-v0", scenario=scenario, **kwargs).unwrapped


def _drive(env: HumanNavEnv, action: tuple[float, float], steps: int) -> list[tuple]:
    """Up to ``steps`` steps of a constant action, stopping at the end of the episode."""
    out = []
    for _ in range(steps):
        out.append(env.step(np.asarray(action, dtype=np.float32)))
        if out[-1][2] or out[-1][3]:
            break
    return out


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Bit-for-bit equality of nested dicts of arrays and scalars."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    else:
        assert np.array_equal(np.asarray(a), np.asarray(b)), where


# --- Gymnasium API --------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario", [CROSSING, None], ids=["file", "random"])
def test_check_env_passes_without_warnings(scenario: Path | None) -> None:
    env = gym.make("uptor_sim/HumanNav-v0", scenario=scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_runs_under_make_vec(mode: str) -> None:
    envs = gym.make_vec("uptor_sim/HumanNav-v0", num_envs=2, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=3)
        assert obs["keypoints"].shape == (2, 5, 10, 17, 3)
        for _ in range(3):
            obs, reward, _, _, info = envs.step(envs.action_space.sample())
        assert reward.shape == (2,) and info["people_keypoints"].shape[:2] == (2, 8)
        assert all(envs.single_observation_space[k].contains(obs[k][0]) for k in obs)
    finally:
        envs.close()


def test_same_seed_gives_identical_episodes() -> None:
    runs = []
    for _ in range(2):
        env = _make(scenario=None, scenario_kind="crossing")
        obs, info = env.reset(seed=11)
        rng = np.random.default_rng(0)
        steps = [(obs, info)]
        for _ in range(30):
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            steps.append((obs, {**info, "reward": reward, "done": (terminated, truncated)}))
            if terminated or truncated:
                break
        runs.append(steps)
        env.close()
    assert len(runs[0]) == len(runs[1])
    for (obs_a, info_a), (obs_b, info_b) in zip(*runs, strict=True):
        _assert_same(obs_a, obs_b, "obs")
        _assert_same(info_a, info_b, "info")
    other = _make(scenario=None, scenario_kind="crossing")
    obs_c, _ = other.reset(seed=12)
    assert not all(np.array_equal(runs[0][0][0][k], obs_c[k]) for k in obs_c)


def test_reset_options_pick_a_scenario_or_the_generator() -> None:
    env = _make()
    _, info = env.reset(seed=0, options={"scenario": str(STANDING)})
    assert env._scenario.name == "standing_person" and info["num_people"] == 1
    env.reset(seed=0, options={"kind": "head_on", "split": "test"})
    assert env._scenario.name == "random-head_on"
    _, info = env.reset(seed=0)
    assert env._scenario.name == "crossing" and info["num_people"] == 2
    with pytest.raises(ScenarioError, match="unknown keys"):
        env.reset(options={"scenaro": "x.yaml"})


# --- observations -----------------------------------------------------------------------------------


def test_observation_history_is_zero_filled_ordered_and_delayed() -> None:
    env = _make(sensor="kinect-metrabs")
    obs, _ = env.reset(seed=1)
    latency_s = env._sensor.config.latency_s
    for obs, *_ in _drive(env, (0.5, 0.0), 60):
        for key, value in obs.items():
            assert env.observation_space[key].contains(value), key
            assert np.isfinite(value).all()
        slots = obs["track_ids"] >= 0
        assert not obs["keypoints"][~slots].any() and not obs["frame_valid"][~slots].any()
        assert not obs["keypoints"][obs["joint_valid"] == 0].any()
        ages = obs["ages_s"][slots]
        assert np.all(np.diff(ages, axis=1) < 0)  # oldest first, so the frames' times strictly increase
        assert np.all(ages >= latency_s - 1e-6)  # only frames whose latency has passed
        assert not obs["ages_s"][~slots].any()
    assert obs["frame_valid"].any()


def test_perfect_sensor_reports_the_true_keypoints_by_track() -> None:
    env = _make(sensor="perfect")
    env.reset(seed=0)
    obs, _, _, _, info = _drive(env, (0.0, 0.0), 50)[-1]
    assert info["time_s"] == pytest.approx(5.0)
    for slot, track in enumerate(obs["track_ids"]):
        if track < 0:
            continue
        person = int(np.flatnonzero(info["people_track_ids"] == track)[0])
        assert obs["frame_valid"][slot, -1] and obs["ages_s"][slot, -1] == pytest.approx(0.0, abs=1e-6)
        np.testing.assert_allclose(obs["keypoints"][slot, -1], info["people_keypoints"][person], atol=1e-5)
    assert (obs["track_ids"] >= 0).sum() == info["people_active"].sum() == 2


def test_info_future_is_the_people_s_true_motion() -> None:
    env = _make()
    env.reset(seed=0)
    infos = [step[4] for step in _drive(env, (0.3, 0.0), 12)]
    horizon = infos[0]["people_future"].shape[1]
    assert horizon == round(env.info_future_s * 10)
    for k in range(1, 11):
        np.testing.assert_allclose(infos[0]["people_future"][:, k - 1], infos[k]["people_keypoints"], atol=1e-4)
    np.testing.assert_allclose(infos[0]["future_times_s"][:3], infos[0]["time_s"] + np.array([0.1, 0.2, 0.3]))


def test_a_capture_just_past_a_physics_step_is_taken_at_once() -> None:
    """A jittered capture time a few nanoseconds past a physics step, inside the step count's rounding slack, is
    taken then: the step returns instead of waiting for physics that will never run."""

    def timed_out(*_: object) -> None:
        raise TimeoutError("env.step did not return")

    env = _make()
    env.reset(seed=0)
    capture_s = 7 * env._physics_dt_s + 5e-9
    env._sensor._next_capture_s = capture_s
    previous = signal.signal(signal.SIGALRM, timed_out)
    signal.alarm(20)
    try:
        env.step(np.zeros(2, dtype=np.float32))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert env._sensor.next_capture_s > capture_s + env._dt_s / 3


def test_people_sampled_once_per_step_are_posed_as_sampled_one_time_at_a_time() -> None:
    """A step samples its capture, end and future times together; the capsules, the truth in ``info`` and the
    batched capsule poses must equal those of sampling each time alone."""
    env = gym.make("uptor_sim/HumanNav-v0").unwrapped  # random scenarios: looping, holding and many people
    env.reset(seed=4)
    scene, people = env._scene, env._people
    for _ in range(40):
        *_, info = env.step(np.array([0.4, 0.1], dtype=np.float32))
        posed = scene.data.mocap_pos.copy(), scene.data.mocap_quat.copy()
        joints, active = people.state_at(info["time_s"])
        np.testing.assert_array_equal(info["people_keypoints"][: people.num_people], joints)
        scene.set_people(info["time_s"])  # what posing this time alone writes
        np.testing.assert_array_equal(scene.data.mocap_pos, posed[0])
        np.testing.assert_array_equal(scene.data.mocap_quat, posed[1])
    times = info["time_s"] + np.array([0.0, 0.05, 0.3])
    batch_joints, batch_active = people.states_at(times)
    batch_pos, batch_quat = people.bone_poses(batch_joints)
    for k, t_s in enumerate(times):
        joints, active = people.state_at(t_s)
        np.testing.assert_array_equal(batch_joints[k], joints)
        np.testing.assert_array_equal(batch_active[k], active)
        pos, quat = people.bone_poses(joints)
        np.testing.assert_array_equal(batch_pos[k], pos)
        np.testing.assert_array_equal(batch_quat[k], quat)


# --- reward and termination -------------------------------------------------------------------------


def test_reward_terms_sum_to_the_reward_and_progress_is_metres_gained() -> None:
    env = _make(reward={"time_per_s": 0.5})
    _, info = env.reset(seed=0)
    before = info["goal_distance_m"]
    _, reward, *_, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert info["reward_terms"]["progress"] == pytest.approx(before - info["goal_distance_m"])
    assert info["reward_terms"]["time"] == pytest.approx(-0.05)
    assert info["reward_terms"]["progress"] > 0


def test_driving_into_a_standing_person_is_a_collision() -> None:
    env = _make(STANDING)
    env.reset(seed=0)
    *_, terminated, truncated, info = _drive(env, (1.0, 0.0), 120)[-1]
    assert terminated and not truncated
    assert info["collision"] and info["human_contact"][0] and not info["wall_contact"]
    assert info["reward_terms"]["collision"] == -env.reward_config.collision
    assert info["min_clearance_m"] < 0.05


def test_wall_contact_ends_the_episode_and_the_time_limit_truncates() -> None:
    walled = {
        "name": "box",
        "arena": {"size_m": [4.0, 4.0]},
        "robot": {"start": {"x": 0.0, "y": 0.0}, "goal": {"x": 0.0, "y": 1.0}},
        "physics_timestep_s": 0.01,
        "time_limit_s": 3.0,
    }
    env = _make(walled)
    env.reset(seed=0)
    *_, terminated, _, info = _drive(env, (1.0, 0.0), 40)[-1]
    assert terminated and info["wall_contact"] and not info["human_contact"].size
    env.reset(seed=0)
    steps = _drive(env, (0.0, 0.0), 40)
    assert len(steps) == 30 and steps[-1][3] and not steps[-1][2]
    assert np.isinf(steps[-1][4]["min_clearance_m"])


# --- rendering -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("camera", ["track", "top"])
def test_rendered_frame_is_a_non_black_rgb_image(camera: str) -> None:
    env = _make(render_mode="rgb_array", render_width=160, render_height=120, camera=camera)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.mean() > 20 and frame.std() > 5


def test_a_person_behind_a_box_is_not_seen_in_the_real_scene() -> None:
    def scene(boxes: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "name": "hidden",
            "arena": {"size_m": [10.0, 8.0], "boxes": boxes},
            "robot": {"start": {"x": -3.0, "y": 0.0}, "goal": {"x": -3.0, "y": 2.0}},
            "people": [{"clip": "cmu:02_10", "placement": {"x": 2.0, "y": 0.0, "heading_rad": 3.14}, "on_end": "loop"}],
            "sensor": {"preset": "kinect-metrabs", "drop_rate": 0.0, "joint_dropout": 0.0},
            "physics_timestep_s": 0.01,
        }

    seen = {}
    for name, boxes in (("open", []), ("hidden", [{"x": 0.0, "y": 0.0, "size_m": [0.3, 2.0, 2.2]}])):
        env = _make(scene(boxes))
        env.reset(seed=0)
        seen[name] = max(int((step[0]["frame_valid"]).sum()) for step in _drive(env, (0.0, 0.0), 10))
    assert seen["open"] > 0 and seen["hidden"] == 0


def test_observed_tracks_convert_to_a_forecast_history() -> None:
    from uptor_sim.forecast.predictor import History

    env = _make()
    env.reset(seed=0)
    obs, *_, info = _drive(env, (0.3, 0.0), 45)[-1]
    slots = obs["track_ids"] >= 0
    assert slots.any()
    history = History(
        keypoints=obs["keypoints"][slots],
        timestamps=info["time_s"] - obs["ages_s"][slots].astype(np.float64),
        valid=obs["joint_valid"][slots].astype(bool),
    )
    assert history.num_people == int(slots.sum())
    np.testing.assert_allclose(history.now_s, info["time_s"] - obs["ages_s"][slots, -1], atol=1e-6)

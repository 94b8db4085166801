"""Every scenario of every benchmark suite is fair and plausible: people no shipped checkpoint trained on,
nobody frozen in place, and every encounter seen by the default sensor a stopping distance before contact."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from uptor_sim.bench.closed_loop import SUITES_FILE, load_suite, make_env, prepare_episode
from uptor_sim.motion.sources import split_of
from uptor_sim.resources import checkpoint_path
from uptor_sim.sim.humans import People
from uptor_sim.sim.scenario import Scenario

pytestmark = pytest.mark.data

SUITES = tuple(yaml.safe_load(SUITES_FILE.read_text(encoding="utf-8")))
ENTRIES = {(suite, entry.scenario): entry for suite in SUITES for entry in load_suite(suite).scenarios}
SCENARIO_FILES = sorted({entry.scenario for entry in ENTRIES.values()})
CHECKPOINTS = sorted(checkpoint_path("").glob("*.pt"))
STILL_WINDOW_S = 0.5  # a body that moves less than STILL_MOTION_M over this long is frozen
STILL_MOTION_M = 0.02
ENCOUNTER_CLEARANCE_M = 0.3  # a nominal drive that comes closer than this to a person is an encounter
# Encounters a forward-facing sensor is meant to miss; each scenario's description says so ("blind-spot").
BLIND_SPOTS = {("crowd_eth", 2), ("crowd_eth", 3)}


def _suite_clips() -> set[str]:
    return {person.clip for path in SCENARIO_FILES for person in prepare_episode(path, 0).people}


def _checkpoint_train_clips(path: Path) -> set[str] | None:
    """The training clips a checkpoint records (``training["train_clips"]``), None when it records none."""
    import torch

    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    clips = (checkpoint.get("training") or {}).get("train_clips")
    return None if clips is None else set(clips)


@pytest.mark.usefixtures("data_root")
def test_suites_use_only_unseen_test_split_people() -> None:
    clips = _suite_clips()
    assert {clip: split_of(clip, "subjects") for clip in clips} == dict.fromkeys(clips, "test")
    assert CHECKPOINTS
    for path in CHECKPOINTS:
        trained = _checkpoint_train_clips(path)
        if trained is None:  # an older checkpoint: it trained on the subject split's train part at most
            trained = {clip for clip in clips if split_of(clip, "subjects") == "train"}
        assert not clips & trained, f"{path.name} trained on {sorted(clips & trained)}"


def _frozen_spans(scenario: Scenario) -> list[str]:
    """Every walker who stands frozen (the whole body still for ``STILL_WINDOW_S``) inside the arena before
    their clip starts or after it ends (what a clip itself does is the recording's; people whose clip is no
    walk, such as someone washing, may stand)."""
    people = People.from_scenario(scenario)
    rate_hz = 20.0
    steps = round(scenario.time_limit_s * rate_hz)
    joints = people.future(-1.0 / rate_hz, (steps + 1) / rate_hz, rate_hz)  # [P, T, J, 3] from t = 0
    times_s = np.arange(steps + 1) / rate_hz
    active = np.stack([people.active_at(float(t)) for t in times_s], axis=1)  # [P, T]
    window = round(STILL_WINDOW_S * rate_hz)
    motion = np.abs(joints[:, window:] - joints[:, :-window]).max(axis=(-1, -2))  # [P, T - window]
    half = np.asarray(scenario.arena.size_m) / 2
    inside = (np.abs(joints[:, window:, people.persons[0].skeleton.root, :2]) < half).all(axis=-1)
    start_s = np.array([person.time_offset_s for person in people.persons])[:, None]
    end_s = start_s + np.array([person.duration_s / person.speed_scale for person in people.persons])[:, None]
    outside_clip = (times_s[:-window] < start_s) | (times_s[window:] > end_s)
    walker = [np.median(np.hypot(*np.diff(p.root_path_xy(), axis=0).T)) * p.rate_hz >= 0.3 for p in people.persons]
    frozen = (motion < STILL_MOTION_M) & active[:, window:] & active[:, :-window] & inside & outside_clip
    frozen &= np.asarray(walker)[:, None]
    return [
        f"person {p} ({scenario.people[p].clip}) frozen at {times_s[np.argmax(frozen[p])]:.1f} s"
        for p in np.flatnonzero(frozen.any(axis=1))
    ]


@pytest.mark.usefixtures("data_root")
@pytest.mark.parametrize(
    ("suite", "scenario"), sorted(ENTRIES), ids=[f"{s}-{Path(p).stem}" for s, p in sorted(ENTRIES)]
)
def test_nobody_stands_frozen_before_or_after_their_clip(suite: str, scenario: str) -> None:
    entry, jitter = ENTRIES[suite, scenario], load_suite(suite).jitter
    episode = prepare_episode(scenario, 0, jitter=jitter, time_limit_s=entry.time_limit_s)
    assert _frozen_spans(episode) == []


def _nominal_drive(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive straight at the goal at full speed, ignoring everyone: per step the distance driven (m), the
    clearance to the one person (m) and whether the sensor's newest frame holds them."""
    env = make_env(scenario, 2.0)
    observation, info = env.reset(seed=0)
    driven, clearance, seen = [0.0], [], []
    done = False
    while True:
        track = int(info["people_track_ids"][0])
        newest = observation["frame_valid"][:, -1] > 0
        seen.append(track >= 0 and bool((newest & (observation["track_ids"] == track)).any()))
        clearance.append(float(info["clearance_m"][0]))
        if done:
            break
        forward_m, left_m = (float(v) for v in observation["goal"])
        heading = math.atan2(left_m, forward_m)
        action = np.array([max(0.0, math.cos(heading)), np.clip(1.5 * heading, -1.0, 1.0)], np.float32)
        before = np.asarray(info["robot_pose"][:2], dtype=np.float64)
        observation, _, terminated, truncated, info = env.step(action)
        driven.append(driven[-1] + float(np.hypot(*(np.asarray(info["robot_pose"][:2]) - before))))
        done = terminated or truncated
    env.close()
    return np.asarray(driven), np.asarray(clearance), np.asarray(seen)


def _stopping_distance_m(scenario: Scenario) -> float:
    """How far the robot at full speed travels before it stands: one sensor period, the sensor's latency and
    one control step at speed, then braking at its deceleration limit."""
    robot, sensor = scenario.robot, scenario.sensor
    speed = robot.max_speed_mps
    reaction_s = 1.0 / sensor.rate_hz + sensor.latency_s + scenario.control_dt_s
    return speed * reaction_s + speed**2 / (2.0 * robot.max_linear_accel_mps2)


@pytest.mark.usefixtures("data_root")
@pytest.mark.parametrize("scenario", SCENARIO_FILES, ids=[Path(p).stem for p in SCENARIO_FILES])
def test_encounters_are_seen_a_stopping_distance_before_contact(scenario: str) -> None:
    base = prepare_episode(scenario, 0, 0.0)  # no jitter, no lost frames: the encounter as designed
    stop_m = _stopping_distance_m(base)
    late = []
    for p, person in enumerate(base.people):
        driven, clearance, seen = _nominal_drive(base.model_copy(update={"people": (person,)}))
        closest = int(np.argmin(clearance))
        if clearance[closest] >= ENCOUNTER_CLEARANCE_M:
            continue
        first = np.flatnonzero(seen[: closest + 1])
        warning_m = driven[closest] - driven[first[0]] if first.size else 0.0
        if warning_m < stop_m:
            late.append((p, round(float(warning_m), 2)))
    blind = {p for name, p in BLIND_SPOTS if name == base.name}
    assert {p for p, _ in late} == blind, f"seen too late (person, metres of warning): {late}; need {stop_m:.2f} m"
    if blind:
        assert "blind-spot" in base.description

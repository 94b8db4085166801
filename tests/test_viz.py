"""Rerun recordings (read back with rerun's own reader) and report figures (read back as images)."""

from __future__ import annotations

import math
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest
import rerun as rr

from uptor_sim.errors import DataFormatError, UptorSimError
from uptor_sim.sim.scenario import Arena, Box, Cylinder
from uptor_sim.skeletons import get_skeleton
from uptor_sim.viz.plots import (
    STRIP_ROW_HEIGHT_PX,
    STRIP_WIDTH_PX,
    TOPDOWN_SIZE_PX,
    ClosestApproach,
    arena_boxes,
    closest_approach,
    plot_episode_topdown,
    plot_forecast_strip,
)
from uptor_sim.viz.rerun import (
    EpisodeRecorder,
    RerunRecorder,
    SensorView,
    open_recording,
    people_from_slots,
    record_episode,
    record_forecast_windows,
    sensor_view,
)

NAV17 = get_skeleton("nav17")
J = NAV17.num_joints
ARENA = Arena(
    size_m=(10.0, 8.0),
    boxes=(Box(x=1.0, y=1.5, yaw_rad=0.4, size_m=(1.0, 0.6, 0.8)),),
    cylinders=(Cylinder(x=-2.0, y=-2.0, radius_m=0.3, height_m=1.0),),
)
STEPS, PEOPLE, HORIZON = 12, 2, 20
DROPPED_STEPS = (3, 7)  # steps at which person 0's sensor frame is lost
HIDDEN_JOINTS = (10, 13)  # joints the sensor never sees of person 1 (occluded)


def _rows(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Every logged row of a .rrd per entity path (via rerun's RrdReader), sorted by step/frame; static rows first."""
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for chunk in rr.chunk.RrdReader(path).stream():
        if chunk.entity_path.startswith("/__"):  # recording properties
            continue
        batch = chunk.to_record_batch()
        columns = [n for n in batch.schema.names if ":" in n or n in ("step", "frame")]
        values = {n: batch.column(n).to_pylist() for n in columns}
        for i in range(batch.num_rows):
            rows[chunk.entity_path].append({n: v[i] for n, v in values.items() if v[i] is not None})
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda row: row.get("step", row.get("frame", -1)))
    return dict(rows)


def _synthetic_episode() -> dict[str, np.ndarray]:
    """People walking across the arena, a sensor that drops two frames and hides two joints, and forecasts."""
    rng = np.random.default_rng(0)
    pose = rng.normal(0.0, 0.2, (J, 3)).astype(np.float32) + np.array([0.0, 0.0, 1.0], np.float32)
    start = np.array([[-3.0, 1.0, 0.0], [2.0, -2.0, 0.0]], np.float32)
    velocity = np.array([[0.8, 0.0, 0.0], [0.0, 0.6, 0.0]], np.float32)
    times = np.arange(STEPS + HORIZON) * 0.1
    track = start[:, None, None] + velocity[:, None, None] * times[None, :, None, None].astype(np.float32) + pose
    joint_valid = np.ones((STEPS, PEOPLE, J), bool)
    joint_valid[:, 1, list(HIDDEN_JOINTS)] = False
    frame_valid = np.ones((STEPS, PEOPLE), bool)
    frame_valid[list(DROPPED_STEPS), 0] = False
    noisy = track[:, :STEPS].transpose(1, 0, 2, 3) + rng.normal(0.0, 0.02, (STEPS, PEOPLE, J, 3)).astype(np.float32)
    forecast = np.stack([track[:, s + 1 : s + 1 + HORIZON] for s in range(STEPS)])  # [S, P, T, J, 3]
    return {
        "truth": track[:, :STEPS].transpose(1, 0, 2, 3),
        "observed": np.where((joint_valid & frame_valid[..., None])[..., None], noisy, 0.0),
        "joint_valid": joint_valid & frame_valid[..., None],
        "frame_valid": frame_valid,
        "forecast": forecast,
        "robot": np.stack([np.linspace(-4.0, 0.0, STEPS), np.zeros(STEPS), np.full(STEPS, 0.1)], axis=-1),
    }


def _log_synthetic(recorder: EpisodeRecorder, episode: dict[str, np.ndarray]) -> None:
    for s in range(STEPS):
        recorder.log_step(
            s,
            0.1 * s,
            episode["robot"][s],
            episode["truth"][s],
            observed=SensorView(episode["observed"][s], episode["joint_valid"][s], episode["frame_valid"][s]),
            forecast=episode["forecast"][s],
            forecast_valid=np.array([True, s % 2 == 0]),
            scalars={"clearance_m": 1.0 + 0.1 * s, "speed_mps": 0.5, "forecast_ade_m": math.inf},
        )


@pytest.fixture(scope="module")
def synthetic_recording(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[dict[str, Any]]]:
    """A synthetic episode recorded in memory, drained to bytes and read back through a temporary .rrd."""
    stream = rr.RecordingStream("uptor_sim_test")
    stream.set_log_time_enabled(False)
    memory = stream.memory_recording()
    recorder = EpisodeRecorder(stream, ARENA, goal_xy=(4.0, 0.0), goal_tolerance_m=0.3)
    _log_synthetic(recorder, _synthetic_episode())
    stream.flush()
    data = memory.drain_as_bytes()
    recorder.close()
    path = tmp_path_factory.mktemp("viz") / "memory.rrd"
    path.write_bytes(data)
    return _rows(path)


# --- episode recordings ----------------------------------------------------------------------------------


def test_memory_recording_holds_the_expected_entities_and_frames(synthetic_recording: dict) -> None:
    rows = synthetic_recording
    static = ["/world", "/world/floor", "/world/walls", "/world/obstacles/boxes", "/world/obstacles/cylinders"]
    static += ["/world/goal", "/world/goal/tolerance", "/world/robot/body", "/world/robot/footprint"]
    static += ["/world/robot/heading"]
    per_step = ["/world/robot", "/world/robot_path", "/metrics/clearance_m", "/metrics/speed_mps"]
    per_step += [f"/world/people/{p}/{role}" for p in range(PEOPLE) for role in ("true", "observed")]
    per_step += ["/world/people/0/forecast/poses", "/world/people/0/forecast/root"]
    for entity in static:
        assert len(rows[entity]) == 1 and "step" not in rows[entity][0], entity
    for entity in per_step:
        assert [row["step"] for row in rows[entity]] == list(range(STEPS)), entity
    assert "/metrics/forecast_ade_m" not in rows  # non-finite values are not logged
    # person 1's forecast is valid on even steps only: drawn then, cleared (recursively) on odd steps
    assert [row["step"] for row in rows["/world/people/1/forecast/poses"]] == list(range(0, STEPS, 2))
    assert [row["step"] for row in rows["/world/people/1/forecast"]] == list(range(1, STEPS, 2))
    assert all(row["Clear:is_recursive"] == [True] for row in rows["/world/people/1/forecast"])
    walls = rows["/world/walls"][0]["Boxes3D:half_sizes"]
    assert len(walls) == 4 and len(rows["/world/obstacles/boxes"][0]["Boxes3D:half_sizes"]) == 1
    # the robot's path grows by one point per step; bones of 4 forecast poses (every 5th of 20 frames)
    assert [len(row["LineStrips3D:strips"][0]) for row in rows["/world/robot_path"]] == list(range(1, STEPS + 1))
    assert len(rows["/world/people/0/forecast/poses"][0]["LineStrips3D:strips"]) == 4 * len(NAV17.edges)
    assert len(rows["/world/people/0/forecast/root"][0]["LineStrips3D:strips"]) == HORIZON - 1
    clearance = [row["Scalars:scalars"][0] for row in rows["/metrics/clearance_m"]]
    np.testing.assert_allclose(clearance, 1.0 + 0.1 * np.arange(STEPS))


def test_true_skeletons_carry_class_and_keypoint_ids(synthetic_recording: dict) -> None:
    episode = _synthetic_episode()
    for row, truth in zip(synthetic_recording["/world/people/1/true"], episode["truth"][:, 1], strict=True):
        assert row["Points3D:keypoint_ids"] == list(range(J))
        assert row["Points3D:class_ids"] == [0]
        np.testing.assert_allclose(row["Points3D:positions"], truth, atol=1e-6)


def test_keypoint_connections_equal_the_skeleton_edges(synthetic_recording: dict) -> None:
    (row,) = synthetic_recording["/world"]
    (classes,) = row["AnnotationContext:context"]  # one context: a list of class entries
    assert [c["class_id"] for c in classes] == [0, 1]
    for entry in classes:
        description = entry["class_description"]
        edges = [(c["keypoint0"], c["keypoint1"]) for c in description["keypoint_connections"]]
        assert edges == [tuple(e) for e in NAV17.edges]
        assert [k["label"] for k in description["keypoint_annotations"]] == list(NAV17.names)


def test_dropped_frames_log_no_observed_keypoints(synthetic_recording: dict) -> None:
    person0 = synthetic_recording["/world/people/0/observed"]
    for row in person0:
        if row["step"] in DROPPED_STEPS:
            assert "Points3D:positions" not in row and row["Clear:is_recursive"] == [False]
        else:
            assert len(row["Points3D:positions"]) == J and "Clear:is_recursive" not in row
    seen = [j for j in range(J) if j not in HIDDEN_JOINTS]
    for row in synthetic_recording["/world/people/1/observed"]:  # occluded joints are absent, the rest drawn
        assert row["Points3D:keypoint_ids"] == seen and len(row["Points3D:positions"]) == len(seen)


def test_written_rrd_loads_back_with_rerun_reader(tmp_path: Path) -> None:
    path = tmp_path / "out" / "episode.rrd"
    with EpisodeRecorder(open_recording(path, recording_id="test-episode"), ARENA) as recorder:
        _log_synthetic(recorder, _synthetic_episode())
    reader = rr.chunk.RrdReader(path)
    (recording,) = reader.recordings()
    assert (recording.application_id, recording.recording_id) == ("uptor_sim", "test-episode")
    assert len(reader.blueprints()) == 1  # the default layout travels with the file
    assert len(reader.store()) > 0  # the footer (chunk manifest) was written on close
    rows = _rows(path)
    assert [row["step"] for row in rows["/world/people/0/true"]] == list(range(STEPS))
    assert "/world/goal" not in rows  # no goal was given
    verify = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)], capture_output=True, timeout=120
    )
    # the viewer's own loader accepts the file (it exits 0 on unreadable files too, so read its summary)
    assert verify.returncode == 0 and b"1 file verified without error" in verify.stderr, verify.stderr.decode()


def test_bad_inputs_raise_named_errors() -> None:
    stream = rr.RecordingStream("uptor_sim_test")
    stream.memory_recording()
    recorder = EpisodeRecorder(stream, ARENA)
    with pytest.raises(UptorSimError, match="true_keypoints: expected shape"):
        recorder.log_step(0, 0.0, (0.0, 0.0, 0.0), np.zeros((2, 16, 3)))
    with pytest.raises(UptorSimError, match="forecast: expected one row per person"):
        recorder.log_step(0, 0.0, (0.0, 0.0, 0.0), np.zeros((2, J, 3)), forecast=np.zeros((3, 5, J, 3)))
    recorder.close()


def test_people_from_slots_matches_tracks() -> None:
    values = np.array([[10.0], [20.0], [30.0]])
    out, present = people_from_slots(values, np.array([7, -1, 4]), np.array([4, 5, -1, 7]))
    np.testing.assert_array_equal(out[:, 0], [30.0, 0.0, 0.0, 10.0])
    np.testing.assert_array_equal(present, [True, False, False, True])


def test_sensor_view_takes_the_newest_frame_per_person() -> None:
    k, h = 3, 4
    keypoints = np.zeros((k, h, J, 3), np.float32)
    keypoints[:, -1] = np.arange(k)[:, None, None] + 1.0
    frame_valid = np.ones((k, h), np.int8)
    frame_valid[2, -1] = 0  # slot 2 (track 9) was not detected in the newest frame
    observation = {
        "keypoints": keypoints,
        "joint_valid": np.ones((k, h, J), np.int8),
        "frame_valid": frame_valid,
        "track_ids": np.array([3, 1, 9]),
    }
    view = sensor_view(observation, np.array([1, 3, 9, 5]))
    np.testing.assert_array_equal(view.keypoints[:, 0, 0], [2.0, 1.0, 3.0, 0.0])
    np.testing.assert_array_equal(view.frame_valid, [True, True, False, False])
    assert not view.joint_valid[2:].any()


def test_episodes_without_recording_do_not_import_rerun() -> None:
    code = (
        "import sys; from uptor_sim.bench.closed_loop import NullRecorder; from uptor_sim.viz.plots import "
        "TraceRecorder; r = NullRecorder(); r.begin(None); r.record(0, {}, {}, None); r.end(None); "
        "assert 'rerun' not in sys.modules, 'rerun imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    with pytest.raises(UptorSimError, match="path"):
        RerunRecorder(None)


# --- forecast windows ------------------------------------------------------------------------------------


def _predictions(windows: int = 4, t_in: int = 10, t_out: int = 20) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    joints = rng.normal(0.0, 0.3, (windows, t_in + t_out, J, 3)).astype(np.float32) + np.float32(1.0)
    valid = np.ones((windows, t_in), bool)
    valid[:, [2, 5]] = False
    times = np.arange(t_in + t_out) * 0.1 + np.arange(windows)[:, None]
    return {
        "observed": joints[:, :t_in] * valid[..., None, None],
        "observed_valid": valid,
        "observed_times": times[:, :t_in],
        "future": joints[:, t_in:],
        "future_times": times[:, t_in:],
        "pred_constant_velocity": joints[:, t_in:] + np.float32(0.1),
        "pred_zero_velocity": np.repeat(joints[:, t_in - 1 : t_in], t_out, axis=1),
        "joint_names": np.asarray(NAV17.names),
        "window_clip": np.array([f"cmu:07_0{w}" for w in range(windows)]),
        "window_start_s": np.arange(windows, dtype=np.float64),
    }


def test_forecast_windows_record_observed_true_and_predicted(tmp_path: Path) -> None:
    arrays = _predictions()
    npz = tmp_path / "predictions.npz"
    np.savez_compressed(npz, **arrays)
    path = record_forecast_windows(tmp_path / "forecasts.rrd", npz, [1, 3])
    rows = _rows(path)
    (context,) = rows["/forecasts"][0]["AnnotationContext:context"]
    labels = [c["class_description"]["info"]["label"] for c in context]
    assert labels == ["observed", "true", "constant_velocity", "zero_velocity"]
    assert "/forecasts/0/true" not in rows
    for w in (1, 3):
        observed = rows[f"/forecasts/{w}/observed"]
        assert [row["frame"] for row in observed] == list(range(10))
        assert [("Points3D:positions" in row) for row in observed] == list(arrays["observed_valid"][w])
        for role in ("true", "predicted/constant_velocity", "predicted/zero_velocity"):
            assert [row["frame"] for row in rows[f"/forecasts/{w}/{role}"]] == list(range(10, 30))
            assert len(rows[f"/forecasts/{w}/{role}/root_path"]) == 1
        # every window is moved by one rigid shift: predicted minus true stays 0.1 m on every axis
        true = np.array([row["Points3D:positions"] for row in rows[f"/forecasts/{w}/true"]])
        shifted = np.array([row["Points3D:positions"] for row in rows[f"/forecasts/{w}/predicted/constant_velocity"]])
        np.testing.assert_allclose(shifted - true, 0.1, atol=1e-5)
        assert rows[f"/forecasts/{w}/true"][0]["Points3D:keypoint_ids"] == list(range(J))


def test_forecast_windows_reject_bad_files(tmp_path: Path) -> None:
    arrays = _predictions()
    del arrays["future"]
    with pytest.raises(DataFormatError, match="missing key 'future'"):
        record_forecast_windows(tmp_path / "x.rrd", arrays, [0])
    arrays = _predictions()
    arrays["pred_constant_velocity"] = arrays["pred_constant_velocity"][:, :5]
    with pytest.raises(DataFormatError, match="pred_constant_velocity"):
        record_forecast_windows(tmp_path / "x.rrd", arrays, [0])
    with pytest.raises(UptorSimError, match="window_indices"):
        record_forecast_windows(tmp_path / "x.rrd", _predictions(), [4])


# --- plots -----------------------------------------------------------------------------------------------


def _red_pixels(image: np.ndarray) -> int:
    """Pixels close to the closest-approach red (#d62728)."""
    return int((np.abs(image[..., :3] - np.array([0xD6, 0x27, 0x28]) / 255.0).max(axis=-1) < 0.08).sum())


def test_topdown_plot_is_an_image_of_the_fixed_size(tmp_path: Path) -> None:
    times = np.arange(50) * 0.1
    robot = np.stack([np.linspace(-4.0, 4.0, 50), np.zeros(50)], axis=-1)
    people = np.stack([np.stack([np.full(50, 0.5), np.linspace(3.0, -3.0, 50)], axis=-1)])
    people[0, :5] = np.nan  # absent at first
    clearance = np.hypot(*(robot - people[0]).T)[:, None] - 0.6
    closest = closest_approach(times, robot, people, clearance)
    assert closest is not None and closest.person == 0
    plain = plot_episode_topdown(tmp_path / "plain.png", robot, list(people), ARENA)
    marked = plot_episode_topdown(tmp_path / "a" / "marked.png", robot, list(people), ARENA, closest, goal_xy=(4, 0))
    images = [matplotlib.image.imread(p) for p in (plain, marked)]
    for image in images:
        assert image.shape[:2] == (TOPDOWN_SIZE_PX[1], TOPDOWN_SIZE_PX[0])
        assert image[..., :3].std() > 0.05  # not blank
    assert _red_pixels(images[1]) > 50 + _red_pixels(images[0])  # the closest approach (and goal) are drawn


def test_forecast_strip_is_an_image_of_the_fixed_size(tmp_path: Path) -> None:
    arrays = _predictions()
    predicted = {name: arrays[f"pred_{name}"][0] for name in ("constant_velocity", "zero_velocity")}
    path = plot_forecast_strip(
        tmp_path / "strip.png",
        arrays["observed"][0],
        arrays["future"][0],
        predicted,
        observed_valid=arrays["observed_valid"][0],
        rate_hz=10.0,
        every_n=3,
    )
    image = matplotlib.image.imread(path)
    assert image.shape[:2] == (STRIP_ROW_HEIGHT_PX * (1 + len(predicted)), STRIP_WIDTH_PX)
    assert image[..., :3].std() > 0.05
    with pytest.raises(UptorSimError, match="no observed frame is valid"):
        plot_forecast_strip(tmp_path / "x.png", arrays["observed"][0], arrays["future"][0], {}, observed_valid=[0] * 10)
    with pytest.raises(UptorSimError, match=r"predicted\['bad'\]: expected shape"):
        plot_forecast_strip(
            tmp_path / "x.png", arrays["observed"][0], arrays["future"][0], {"bad": np.zeros((3, J, 3))}
        )


def test_closest_approach_and_arena_boxes_by_hand() -> None:
    clearance = np.array([[2.0, np.inf], [0.7, 0.4], [0.5, np.inf]])
    robot = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    people = np.array([[[5.0, 0.0]] * 3, [[1.0, 1.0]] * 3])
    found = closest_approach(np.array([0.0, 0.1, 0.2]), robot, people, clearance)
    assert found == ClosestApproach(0.1, found.robot_xy, found.person_xy, 0.4, 1)
    np.testing.assert_array_equal(found.robot_xy, [1.0, 0.0])
    assert closest_approach(np.zeros(2), robot[:2], people[:, :2], np.full((2, 2), np.inf)) is None
    boxes = arena_boxes(ARENA)
    np.testing.assert_allclose(boxes.centres_m[0], [5.05, 0.0, 0.6])  # the +x wall, outside the floor's edge
    np.testing.assert_allclose(boxes.half_sizes_m[4], [0.5, 0.3, 0.4])
    assert boxes.is_wall.tolist() == [True] * 4 + [False]


# --- one real episode ------------------------------------------------------------------------------------


@pytest.mark.data
def test_recorded_episode_is_the_benchmark_episode(data_root: Path, tmp_path: Path) -> None:
    from uptor_sim.bench.closed_loop import TIMING_FIELDS, Jitter, run_episode

    jitter = Jitter(time_offset_s=0.5, position_m=0.2, heading_rad=0.1)
    options = {"jitter": jitter, "time_limit_s": 3.0, "sensor": "perfect"}  # everyone seen from the start
    path = tmp_path / "episode.rrd"
    result, trace = record_episode(path, "crossing", "oracle", 3, 0.2, **options)
    plain = run_episode("crossing", "oracle", 3, 0.2, **options)

    def untimed(record: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in record.items() if k not in TIMING_FIELDS}

    assert untimed(result.to_dict()) == untimed(plain.to_dict())  # recording changes nothing
    steps = result.steps
    assert trace.times_s.shape == (steps + 1,) and trace.people_root_xy.shape == (2, steps + 1, 2)
    assert trace.scenario.time_limit_s == 3.0
    path_m = np.linalg.norm(np.diff(trace.robot_pose[:, :2], axis=0), axis=1).sum()
    assert path_m == pytest.approx(result.path_length_m, abs=1e-6)

    rows = _rows(path)
    every_step = ("/world/robot", "/world/people/0/true", "/world/people/1/observed", "/metrics/clearance_m")
    for entity in every_step:
        assert [row["step"] for row in rows[entity]] == list(range(steps + 1)), entity
    assert "/world/walls" in rows and "/world/goal" in rows
    # the controller's forecast and compute time come on every step but the last (no decision after it)
    for entity in ("/world/people/0/forecast/root", "/metrics/controller_ms"):
        assert [row["step"] for row in rows[entity]] == list(range(steps)), entity
    (robot,) = rows["/world/robot"][-1]["Transform3D:translation"]
    np.testing.assert_allclose(robot[:2], trace.robot_pose[-1, :2], atol=1e-5)
    png = plot_episode_topdown(
        tmp_path / "episode.png",
        trace.robot_pose[:, :2],
        list(trace.people_root_xy),
        trace.scenario.arena,
        trace.closest_approach(),
    )
    assert matplotlib.image.imread(png).shape[:2] == (TOPDOWN_SIZE_PX[1], TOPDOWN_SIZE_PX[0])

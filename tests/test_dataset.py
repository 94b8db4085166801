"""Windows, phases, augmentation and frame drops of the forecasting datasets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from uptor_sim.errors import UptorSimError
from uptor_sim.forecast.dataset import (
    Augmentation,
    ForecastDataset,
    FrameDrops,
    PhasedClip,
    SensorCorruption,
    Windows,
    check_train_clips,
    drop_exact,
    phase_clip,
    split_validation,
    still_starts,
)
from uptor_sim.forecast.protocols import PROTOCOLS, get_protocol
from uptor_sim.forecast.transform import to_world
from uptor_sim.motion.clip import ClipMeta, MotionClip
from uptor_sim.perception import SensorParams
from uptor_sim.skeletons import get_skeleton

NAV17 = get_skeleton("nav17")


def walking_clip(rate_hz: float, duration_s: float, *, speed_m_s: float = 1.3, turn_rad_s: float = 0.0,
                 clip_id: str = "synthetic:walk") -> MotionClip:  # fmt: skip
    """A nav17 body travelling along an arc with a swinging gait, as a clip at ``rate_hz``."""
    times = np.arange(int(duration_s * rate_hz)) / rate_hz
    heading = turn_rad_s * times
    step = speed_m_s / rate_hz
    xy = np.cumsum(step * np.stack([np.cos(heading), np.sin(heading)], 1), axis=0)
    rest = np.array([
        [0, 0, 1.0], [0, -0.1, 0.95], [0, -0.1, 0.5], [0, -0.1, 0.1], [0, 0.1, 0.95], [0, 0.1, 0.5],
        [0, 0.1, 0.1], [0, 0, 1.2], [0, 0, 1.4], [0, 0, 1.5], [0, 0, 1.65], [0, 0.2, 1.4], [0, 0.25, 1.1],
        [0, 0.25, 0.85], [0, -0.2, 1.4], [0, -0.25, 1.1], [0, -0.25, 0.85],
    ])  # fmt: skip
    swing = np.sin(2 * np.pi * 1.8 * times)[:, None] * np.sign(rest[:, 1])[None] * 0.2
    local = np.broadcast_to(rest, (times.size, 17, 3)).copy()
    local[..., 0] += swing * (rest[:, 2] < 0.9)  # feet swing opposite to hands
    local[..., 0] -= swing * (rest[:, 2] > 0.9) * (np.abs(rest[:, 1]) > 0.15)
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    world = np.stack([c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1], local[..., 2]], -1)
    world[..., :2] += xy[:, None]
    source, _, trial = clip_id.partition(":")
    return MotionClip(world.astype(np.float32), times, NAV17, meta=ClipMeta(source=source, trial=trial))


def test_protocols_are_as_designed() -> None:
    assert set(PROTOCOLS) == {"cmu-paper", "cmu-paper31", "nav-2s", "darko"}
    paper, nav, darko = (get_protocol(n) for n in ("cmu-paper", "nav-2s", "darko"))
    assert (paper.rate_hz, paper.observed, paper.predicted, paper.sources) == (10.0, 5, 10, ("cmu",))
    assert (nav.rate_hz, nav.observed, nav.predicted, nav.skeleton) == (10.0, 10, 20, "nav17")
    assert (darko.rate_hz, darko.observed, darko.predicted) == (16.0, 15, 30)
    assert nav.horizon_s == pytest.approx(2.0) and nav.steps_for(1.0) == 10
    with pytest.raises(UptorSimError, match="unknown protocol"):
        get_protocol("nope")


def test_phase_clip_gives_every_native_sub_frame_phase() -> None:
    clip = walking_clip(120.0, 4.0)
    phased = phase_clip(clip, get_protocol("nav-2s"), split="train", activity="walk")
    assert phased.num_phases == 12 and phased.joints.shape[2:] == (17, 3)
    np.testing.assert_allclose(np.diff(phased.times, axis=1), 0.1, atol=1e-9)
    np.testing.assert_allclose(phased.times[:, 0] - clip.timestamps[0], np.arange(12) / 120.0, atol=1e-9)
    # Phases land on native frames, so they are exact copies of them.
    np.testing.assert_array_equal(phased.joints[5, 3], clip.joints[5 + 12 * 3])
    assert phase_clip(walking_clip(30.0, 4.0), get_protocol("nav-2s")).num_phases == 3


def test_windows_split_observed_and_future_contiguously() -> None:
    protocol = get_protocol("nav-2s")
    clips = [phase_clip(walking_clip(120.0, 5.0), protocol, activity="walk")]
    windows = Windows.from_clips(clips, protocol, stride=2)
    assert len(windows) == len(range(0, clips[0].num_frames - 30 + 1, 2))
    assert windows.observed.shape[1:] == (10, 17, 3) and windows.future.shape[1:] == (20, 17, 3)
    np.testing.assert_allclose(windows.future_times[:, 0] - windows.observed_times[:, -1], 0.1, atol=1e-9)
    np.testing.assert_allclose(np.diff(windows.start_s), 0.2, atol=1e-9)
    assert set(windows.activity) == {"walk"}
    with pytest.raises(UptorSimError, match="long enough"):
        Windows.from_clips([phase_clip(walking_clip(120.0, 2.0), protocol)], protocol)


def test_turning_windows_are_labelled_turn() -> None:
    protocol = get_protocol("nav-2s")
    turning = phase_clip(walking_clip(30.0, 4.0, turn_rad_s=1.0), protocol, activity="walk")
    straight = phase_clip(walking_clip(30.0, 4.0, speed_m_s=3.0), protocol, activity="run")
    windows = Windows.from_clips([turning, straight], protocol)
    half = len(windows) // 2
    assert set(windows.activity[:half]) == {"turn"} and set(windows.activity[half:]) == {"run"}


def test_frame_drops_stay_within_half_and_come_in_bursts() -> None:
    rng = np.random.default_rng(0)
    drops = FrameDrops(max_fraction=0.5, clean_p=0.0, burst_p=1.0, mean_burst_frames=3.0)
    keep = drops.sample(rng, 4000, 10)
    assert keep.sum(axis=1).min() >= 5 and (~keep).sum(axis=1).max() <= 5
    assert 0.1 < (~keep).mean() < 0.3
    independent = FrameDrops(clean_p=0.0, burst_p=0.0).sample(np.random.default_rng(0), 4000, 10)

    def mean_run(missing: np.ndarray) -> float:
        starts = missing & ~np.pad(missing, ((0, 0), (1, 0)))[:, :-1]
        return missing.sum() / max(starts.sum(), 1)

    assert mean_run(~keep) > mean_run(~independent) + 0.3
    assert not keep[:, -1].all()  # the last observed frame may drop too
    np.testing.assert_array_equal(drops.sample(np.random.default_rng(7), 50, 10),
                                  drops.sample(np.random.default_rng(7), 50, 10))  # fmt: skip


def test_drop_exact_drops_the_asked_share() -> None:
    keep = drop_exact(np.random.default_rng(1), 100, 10, 0.3)
    assert np.all((~keep).sum(axis=1) == 3)
    assert np.all(drop_exact(np.random.default_rng(1), 5, 4, 1.0).sum(axis=1) == 1)


RIGID = Augmentation(phase=False, speed_range=(1.0, 1.0), warp=0.0, stop_p=0.0, scale_range=(1.0, 1.0))


def _dataset(**kwargs: object) -> ForecastDataset:
    protocol = get_protocol("nav-2s")
    clips = [
        phase_clip(walking_clip(120.0, 5.0, turn_rad_s=0.4, clip_id="synthetic:a"), protocol, split="train"),
        phase_clip(walking_clip(30.0, 6.0, speed_m_s=3.0, clip_id="synthetic:b"), protocol, split="train"),
    ]
    return ForecastDataset(clips, protocol, **kwargs)  # type: ignore[arg-type]


def test_augmented_batches_keep_the_body_rigid_and_are_seeded() -> None:
    dataset = _dataset(augmentation=RIGID, drops=FrameDrops(), seed=3)
    batch = dataset[np.arange(0, len(dataset), 3)]
    edges = np.asarray(NAV17.edges)
    plain = _dataset()[np.arange(0, len(dataset), 3)]
    lengths = np.linalg.norm(batch["future"][..., edges[:, 1], :] - batch["future"][..., edges[:, 0], :], axis=-1)
    reference = np.linalg.norm(plain["future"][..., edges[:, 1], :] - plain["future"][..., edges[:, 0], :], axis=-1)
    np.testing.assert_allclose(np.sort(lengths, axis=-1), np.sort(reference, axis=-1), atol=1e-4)
    assert not np.allclose(batch["future"], plain["future"])
    assert np.all(batch["observed"][~batch["observed_valid"]] == 0.0)
    dataset.set_epoch(0)
    again = dataset[np.arange(0, len(dataset), 3)]
    dataset.set_epoch(0)
    np.testing.assert_array_equal(dataset[np.arange(0, len(dataset), 3)]["future"], again["future"])


def test_collate_gives_canonical_inputs_and_targets() -> None:
    dataset = _dataset(augmentation=Augmentation(), drops=FrameDrops(clean_p=0.0), seed=1)
    raw = dataset[np.arange(len(dataset))]
    batch = dataset.collate(raw)
    inputs = batch.inputs
    assert inputs.observed.shape == (len(dataset), 10, 17, 3) and inputs.valid.dtype == torch.bool
    root_valid = inputs.valid[..., 0]  # per joint [B, T_in, J]: the origin is the root where last seen
    last = root_valid.shape[1] - 1 - torch.flip(root_valid, [1]).int().argmax(1)
    root_at_last = inputs.observed[torch.arange(len(dataset)), last, 0]
    assert torch.allclose(root_at_last, torch.zeros(3), atol=1e-5)  # origin: the root at the last valid frame
    assert torch.all(inputs.obs_times_s <= 1e-6) and torch.all(inputs.future_times_s > 0)
    world = to_world(batch.target, inputs.frame).numpy()
    np.testing.assert_allclose(world, raw["future"], atol=1e-4)


def test_test_clips_never_reach_training() -> None:
    protocol = get_protocol("nav-2s")
    clip = phase_clip(walking_clip(30.0, 4.0, clip_id="cmu:09_12"), protocol, split="train")
    with pytest.raises(UptorSimError, match="may not reach training"):
        check_train_clips([clip])  # the trial split puts cmu:09_12 in test, whatever the label says
    new_person = phase_clip(walking_clip(30.0, 4.0, clip_id="cmu:08_01"), protocol, split="train")
    with pytest.raises(UptorSimError, match="may not reach training"):
        check_train_clips([new_person])  # subject 08 is a test subject
    check_train_clips([phase_clip(walking_clip(30.0, 4.0, clip_id="cmu:07_01"), protocol, split="train")])
    labelled = phase_clip(walking_clip(30.0, 4.0, clip_id="synthetic:x"), protocol, split="test")
    with pytest.raises(UptorSimError, match="may not reach training"):
        check_train_clips([labelled])


def test_split_validation_holds_out_whole_clips_per_source() -> None:
    def stub(clip_id: str, source: str) -> PhasedClip:
        return PhasedClip(clip_id, source, "walk", "train", np.zeros((1, 1, 17, 3)), np.zeros((1, 1)),
                          np.ones((1, 1), bool))  # fmt: skip

    clips = [stub(f"cmu:{i}", "cmu") for i in range(20)] + [stub(f"bandai:{i}", "bandai") for i in range(5)]
    train, val = split_validation(clips, 0.1, seed=0)
    assert {c.clip_id for c in train}.isdisjoint(c.clip_id for c in val)
    assert sorted(c.source for c in val) == ["bandai", "cmu", "cmu"] and len(train) + len(val) == 25


@pytest.mark.data
def test_catalog_train_and_test_splits_are_disjoint(data_root: Path) -> None:
    from uptor_sim.motion.sources import catalog

    train = {e.clip_id for e in catalog("all", locomotion_only=True, split="train", root=data_root)}
    test = {e.clip_id for e in catalog("all", locomotion_only=True, split="test", root=data_root)}
    assert train and test and train.isdisjoint(test)


NOISY = SensorParams(
    rate_hz=8.0, timestamp_jitter_s=0.015, noise_sigma_m=0.06, noise_sigma_per_m=0.03, drop_rate=0.25,
    mean_burst_frames=3.0, joint_dropout=0.15, min_visible_joints=6,
)  # fmt: skip


def test_sensor_windows_are_noisy_gappy_and_irregular_clean_ones_exact() -> None:
    sensor = SensorCorruption((NOISY,), share=0.5, occlusion_p=1.0)
    fixed = Augmentation(phase=False, rotate=False, translate_m=0.0, mirror_p=0.0, speed_range=(1.0, 1.0), warp=0.0,
                         stop_p=0.0, scale_range=(1.0, 1.0))  # fmt: skip
    dataset, plain = _dataset(augmentation=fixed, sensor=sensor, seed=2), _dataset(augmentation=fixed, seed=2)
    rows = np.arange(len(dataset))
    batch, truth = dataset[rows], plain[rows]
    valid = batch["observed_valid"]
    assert valid.shape == (len(rows), 10, 17) and np.all(batch["observed"][~valid] == 0.0)
    intervals = np.diff(batch["observed_times"], axis=1)
    irregular = np.abs(intervals - 0.1).max(axis=1) > 1e-6
    assert 0.3 < irregular.mean() < 0.7  # about half the windows went through the 8 Hz sensor
    assert np.all(valid[~irregular]) and (~valid[irregular]).mean() > 0.2  # dropouts, occlusion, drops, gaps
    partial = valid.any(axis=2) & ~valid.all(axis=2)
    assert partial[irregular].any()  # frames with some joints missing: the mask is per joint
    error = np.linalg.norm(batch["observed"] - truth["observed"], axis=-1)
    assert np.all(error[~irregular] < 1e-6) and np.median(error[irregular][valid[irregular]]) > 0.02
    np.testing.assert_allclose(batch["future"], truth["future"], atol=1e-5)  # the future stays the true one


def test_still_starts_find_standing_people() -> None:
    protocol = get_protocol("nav-2s")
    standing = phase_clip(walking_clip(30.0, 6.0, speed_m_s=0.0, clip_id="synthetic:s"), protocol, split="train")
    walking = phase_clip(walking_clip(30.0, 20.0, clip_id="synthetic:w"), protocol, split="train")
    ankles = (NAV17.index("r_ankle"), NAV17.index("l_ankle"))
    assert still_starts(standing, 30, 10.0, root=0, ankles=ankles).size == standing.window_starts(30, 1).size > 0
    assert still_starts(walking, 30, 10.0, root=0, ankles=ankles).size == 0
    dataset = ForecastDataset([walking], protocol, still_clips=[standing], still_share=0.3)
    stills = (dataset.index[:, 0] == 1).mean()
    assert dataset.still_windows == 31 and 0.25 <= stills < 0.4  # repeated up to about the asked share


def test_motion_augmentation_changes_speed_and_stops_people() -> None:
    stop = Augmentation(phase=False, rotate=False, translate_m=0.0, mirror_p=0.0, stop_p=1.0, scale_range=(1.0, 1.0))
    batch = _dataset(augmentation=stop, seed=4)[np.arange(0, 40)]
    root = batch["future"][:, :, 0, :2]
    assert np.all(np.linalg.norm(root[:, -1] - root[:, -3], axis=-1) < 1e-4)  # stopped and stays still
    fast = Augmentation(phase=False, rotate=False, translate_m=0.0, mirror_p=0.0, speed_range=(1.25, 1.25), warp=0.0,
                        stop_p=0.0, scale_range=(1.0, 1.0))  # fmt: skip
    quick, plain = _dataset(augmentation=fast)[np.arange(0, 10)], _dataset()[np.arange(0, 10)]
    travel = lambda b: np.linalg.norm(b["observed"][:, -1, 0, :2] - b["observed"][:, 0, 0, :2], axis=-1)  # noqa: E731
    np.testing.assert_allclose(travel(quick), 1.25 * travel(plain), rtol=0.02)

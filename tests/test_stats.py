"""Bootstrap intervals, paired differences and the gap closed, on records whose answers are known."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from uptor_sim.bench.closed_loop import EpisodeResult
from uptor_sim.bench.report import gap_closed, paired_differences, seed_estimate, summarise, write_report
from uptor_sim.bench.stats import cluster_bootstrap, cluster_ids, seeds_to_resolve


def test_the_bootstrap_interval_is_seeded_and_matches_the_normal_one_for_a_rate() -> None:
    rng = np.random.default_rng(1)
    values = (rng.random(400) < 0.3).astype(float)
    single = np.arange(values.size)
    estimate = cluster_bootstrap(values, single, seed=3)
    assert estimate == cluster_bootstrap(values, single, seed=3)
    half_width = 1.96 * math.sqrt(values.mean() * (1 - values.mean()) / values.size)
    assert estimate.mean == pytest.approx(values.mean())
    assert estimate.high - estimate.low == pytest.approx(2 * half_width, rel=0.15)
    assert estimate.n == 400 and estimate.clusters == 400


def test_resampling_clusters_does_not_count_repeated_outcomes_as_new_samples() -> None:
    rng = np.random.default_rng(2)
    outcomes = (rng.random(60) < 0.4).astype(float)
    tripled = np.repeat(outcomes, 3)  # the same encounter at three drop rates, the same outcome each time
    clustered = cluster_bootstrap(tripled, np.repeat(np.arange(60), 3))
    naive = cluster_bootstrap(tripled, np.arange(tripled.size))
    alone = cluster_bootstrap(outcomes, np.arange(60))
    assert clustered.high - clustered.low == pytest.approx(alone.high - alone.low, rel=0.15)
    assert (naive.high - naive.low) < 0.75 * (clustered.high - clustered.low)  # about 1 / sqrt(3)


def test_undefined_values_are_left_out_and_a_statistic_of_several_rows_stays_paired() -> None:
    values = np.array([[1.0, np.nan, 3.0, 5.0], [0.0, 2.0, 1.0, 1.0]])
    clusters = cluster_ids(["a", "a", "b", "c"])
    assert list(clusters) == [0, 0, 1, 2]
    estimate = cluster_bootstrap(values, clusters, lambda m: m[0] - m[1])
    assert estimate.mean == pytest.approx(3.0 - 1.0)
    assert estimate.low <= estimate.mean <= estimate.high
    empty = cluster_bootstrap(np.array([]), np.array([], dtype=int))
    assert math.isnan(empty.mean) and empty.n == 0


def test_seeds_to_resolve_follows_the_normal_power_formula() -> None:
    differences = np.tile([0.5, -0.5], 20)  # standard deviation 0.506
    sd = float(np.std(differences, ddof=1))
    expected = ((1.959964 + 0.841621) * sd / 0.1) ** 2 / 9
    assert seeds_to_resolve(differences, scenarios=9) == pytest.approx(expected, rel=1e-4)


def _records(rates: dict[str, float], seeds: int = 30, scenarios: int = 3, drops: int = 2) -> list[EpisodeResult]:
    """Records where predictor p collides in a fixed, seeded share ``rates[p]`` of the encounters."""
    nan = math.nan
    template = EpisodeResult(
        scenario="s",
        predictor="p",
        planner="sampling",
        sensor="full-view",
        seed=0,
        drop_rate=0.0,
        success=True,
        collision=False,
        wall_collision=False,
        outcome="goal",
        min_clearance_m=0.5,
        intrusion_time_s=0.0,
        time_to_goal_s=10.0,
        path_length_m=8.0,
        mean_abs_jerk_mps3=1.0,
        collision_fault="none",
        contact_speed_mps=nan,
        min_ttc_s=nan,
        spl=0.8,
        shortest_path_m=7.0,
        path_irregularity_rad_per_m=0.1,
        time_not_moving_s=0.0,
        time_within_0_5m_robot_s=0.0,
        time_within_0_5m_person_s=0.0,
        time_within_1_2m_robot_s=0.0,
        time_within_1_2m_person_s=0.0,
        ade_tr_m=0.1,
        mpjpe_global_m=0.1,
        forecasts=1,
        infeasible_fraction=0.0,
        steps=100,
        sim_time_s=10.0,
        controller_ms_mean=5.0,
        controller_ms_p95=8.0,
        predict_ms_mean=1.0,
        wall_s=1.0,
    )
    draws = np.random.default_rng(0).random((scenarios, seeds))  # one draw per encounter, shared by all
    records = []
    for predictor, rate in rates.items():
        for s in range(scenarios):
            for seed in range(seeds):
                for d in range(drops):
                    hit = bool(draws[s, seed] < rate)
                    records.append(
                        dataclasses.replace(
                            template,
                            scenario=f"s{s}",
                            predictor=predictor,
                            seed=seed,
                            drop_rate=0.2 * d,
                            collision=hit,
                            success=not hit,
                        )
                    )
    return records


def test_paired_differences_say_when_they_are_not_significant() -> None:
    records = _records({"constant_velocity": 0.5, "same": 0.5, "better": 0.2})
    rows = {row["name"]: row for row in paired_differences(records, "constant_velocity")}
    assert set(rows) == {"same", "better"}
    same, better = rows["same"]["collision_rate"], rows["better"]["collision_rate"]
    assert same.mean == 0.0 and same.covers_zero
    assert better.high < 0.0 and not better.covers_zero
    assert better.clusters == 90 and better.n == 180  # (scenario, seed) clusters, two drop rates each


def test_the_share_of_the_gap_closed_and_the_report_carry_intervals_and_no_verdicts(tmp_path: Path) -> None:
    records = _records({"none": 0.6, "constant_velocity": 0.45, "uptor": 0.3, "oracle": 0.0})
    rows = {row["name"]: row for row in gap_closed(records)}
    rate = {p: np.mean([r.collision for r in records if r.predictor == p]) for p in ("none", "uptor")}
    assert rows["uptor"]["gap"].mean == pytest.approx(rate["none"])  # the oracle never collides here
    assert rows["uptor"]["gap_closed"].mean == pytest.approx((rate["none"] - rate["uptor"]) / rate["none"])
    assert 0.0 < rows["uptor"]["gap_closed"].low < rows["uptor"]["gap_closed"].mean < rows["uptor"]["gap_closed"].high
    summary = summarise(records)
    (track,) = summary["tracks"]
    assert {row["drop_rate"] for row in track["rows"]} == {0.0, 0.2, "all"}
    assert summary["seed_estimate"]["seeds_needed"] >= 1
    assert seed_estimate(records, "constant_velocity")["reference"] == "constant_velocity"
    text = write_report(records, tmp_path, {"suite": "made-up"}, summary).read_text()
    assert "share of the gap closed" in text and "Seeds needed" in text
    assert "MET" not in text and "target" not in text.lower()


def test_planner_ablations_are_compared_with_the_first_planner_on_the_same_episodes() -> None:
    full = _records({"uptor": 0.2})
    ablated = [dataclasses.replace(r, planner="sampling-no-memory") for r in _records({"uptor": 0.5})]
    summary = summarise(full + ablated, reference="uptor")
    (block,) = summary["planners"]
    assert [(row["planner"], row["predictor"]) for row in block["rows"]] == [
        ("sampling", "uptor"),
        ("sampling-no-memory", "uptor"),
    ]
    (paired,) = block["paired"]
    assert (paired["name"], paired["reference"], paired["predictor"]) == ("sampling-no-memory", "sampling", "uptor")
    assert paired["collision_rate"].low > 0.0  # the ablation collides more, resolved
    assert [(t["sensor"], t["planner"]) for t in summary["tracks"]] == [
        ("full-view", "sampling"),
        ("full-view", "sampling-no-memory"),
    ]

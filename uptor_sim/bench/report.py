"""Tables with intervals, paired differences, plots and the markdown report, all computed from episode records.

A sweep's records split into tracks, one per (sensor, planner). Within a track every rate and mean has a
95 % cluster-bootstrap interval over (scenario, seed) clusters (:mod:`uptor_sim.bench.stats`), per drop rate
and pooled over drop rates. Each predictor is compared with a reference on the same episodes (same scenario,
seed, drop rate, sensor and planner): the paired difference and its interval, read as "no significant
difference" where the interval holds 0. The share of the ``none`` -> ``oracle`` collision gap a predictor
closes is reported with its interval too. Nothing is declared passed or failed: the report gives the
measured quantities. Plots use matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.bench.closed_loop import EpisodeResult
from uptor_sim.bench.records import write_atomic
from uptor_sim.bench.stats import Estimate, cluster_bootstrap, cluster_ids, seeds_to_resolve
from uptor_sim.errors import DataFormatError, SweepError

__all__ = [
    "COLUMNS",
    "DEFAULT_REFERENCE",
    "Column",
    "load_results",
    "paired_differences",
    "plot_clearance",
    "plot_rates_vs_drop_rate",
    "save_results",
    "summarise",
    "track_rows",
    "write_outputs",
    "write_report",
]

DEFAULT_REFERENCE = "constant_velocity"
POOLED = "all"  # the drop-rate label of rows pooled over drop rates
RESOLVE_DIFFERENCE = 0.10  # the collision-rate difference the seed estimate asks to resolve


@dataclass(frozen=True)
class Column:
    """One reported metric: its key, header, number format, and how to read it from a record (NaN: left out)."""

    key: str
    header: str
    fmt: str
    value: Callable[[EpisodeResult], float]


def _finite_or_nan(value: float) -> float:
    return float(value) if math.isfinite(value) else math.nan


SAFETY: tuple[Column, ...] = (
    Column("success_rate", "success", "{:.2f}", lambda r: float(r.success)),
    Column("collision_rate", "collision", "{:.2f}", lambda r: float(r.collision)),
    Column("robot_fault_rate", "robot-fault coll.", "{:.2f}", lambda r: float(r.collision_fault == "robot")),
    Column("wall_collision_rate", "wall", "{:.2f}", lambda r: float(r.wall_collision)),
    Column("min_clearance_mean_m", "min clear. m", "{:.3f}", lambda r: r.min_clearance_m),
    Column("intrusion_time_mean_s", "< 0.5 m s", "{:.2f}", lambda r: r.intrusion_time_s),
    Column("contact_speed_mean_mps", "contact m/s", "{:.2f}", lambda r: r.contact_speed_mps),
    Column("min_ttc_mean_s", "min TTC s", "{:.2f}", lambda r: _finite_or_nan(r.min_ttc_s)),
)
EFFICIENCY: tuple[Column, ...] = (
    Column("time_to_goal_mean_s", "to goal s", "{:.1f}", lambda r: r.time_to_goal_s),
    Column("spl_mean", "SPL", "{:.2f}", lambda r: r.spl),
    Column("path_length_mean_m", "path m", "{:.2f}", lambda r: r.path_length_m),
    Column("path_irregularity_mean", "irreg. rad/m", "{:.2f}", lambda r: r.path_irregularity_rad_per_m),
    Column("time_not_moving_mean_s", "still s", "{:.2f}", lambda r: r.time_not_moving_s),
    Column("mean_abs_jerk_mps3", "jerk m/s3", "{:.2f}", lambda r: r.mean_abs_jerk_mps3),
    Column("ade_tr_m", "ade_tr m", "{:.3f}", lambda r: r.ade_tr_m),
    Column("mpjpe_global_m", "mpjpe_gl m", "{:.3f}", lambda r: r.mpjpe_global_m),
    Column("controller_ms_mean", "ctrl ms", "{:.1f}", lambda r: r.controller_ms_mean),
)
COLUMNS = SAFETY + EFFICIENCY
PAIRED = tuple(
    c for c in COLUMNS if c.key in ("collision_rate", "success_rate", "min_clearance_mean_m", "time_to_goal_mean_s")
)


def _ordered(values: Sequence[Any]) -> list[Any]:
    """Distinct values in order of first appearance."""
    return list(dict.fromkeys(values))


def _clusters(records: Sequence[EpisodeResult]) -> np.ndarray:
    """(scenario, seed) cluster ids: the episodes of one encounter, whatever the drop rate."""
    return cluster_ids([(r.scenario, r.seed) for r in records])


def _estimate(records: Sequence[EpisodeResult], column: Column, seed: int = 0) -> Estimate:
    return cluster_bootstrap(np.array([column.value(r) for r in records]), _clusters(records), seed=seed)


def _row(records: Sequence[EpisodeResult], **keys: Any) -> dict[str, Any]:
    return {**keys, "episodes": len(records), **{c.key: _estimate(records, c) for c in COLUMNS}}


def tracks(records: Sequence[EpisodeResult]) -> list[tuple[str, str]]:
    """The (sensor, planner) tracks of a sweep, in record order."""
    return _ordered([(r.sensor, r.planner) for r in records])


def track_rows(records: Sequence[EpisodeResult]) -> list[dict[str, Any]]:
    """Per predictor: one row per drop rate and one pooled over drop rates (``drop_rate`` = ``"all"``)."""
    rows = []
    for predictor in _ordered([r.predictor for r in records]):
        mine = [r for r in records if r.predictor == predictor]
        drops = sorted({r.drop_rate for r in mine})
        for drop in drops:
            rows.append(_row([r for r in mine if r.drop_rate == drop], predictor=predictor, drop_rate=drop))
        if len(drops) > 1:
            rows.append(_row(mine, predictor=predictor, drop_rate=POOLED))
    return rows


def _pair_key(record: EpisodeResult) -> tuple[Any, ...]:
    """The episode a record ran, whatever its predictor and planner (those are what comparisons vary)."""
    return (record.scenario, record.seed, record.drop_rate, record.sensor)


# what a comparison varies, and what must match besides the episode: predictors within a planner, and back
_ROLES: dict[str, tuple[Callable[[EpisodeResult], str], Callable[[EpisodeResult], str]]] = {
    "predictor": (lambda r: r.predictor, lambda r: r.planner),
    "planner": (lambda r: r.planner, lambda r: r.predictor),
}


def _paired(
    records: Sequence[EpisodeResult], name: str, reference: str, by: str = "predictor"
) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    """The records of ``name`` and of ``reference`` (a predictor or a planner) on the same episodes, aligned."""
    label, match = _ROLES[by]
    theirs = {(_pair_key(r), match(r)): r for r in records if label(r) == reference}
    pairs = [(r, theirs.get((_pair_key(r), match(r)))) for r in records if label(r) == name]
    kept = [(a, b) for a, b in pairs if b is not None]
    return [a for a, _ in kept], [b for _, b in kept]


def paired_differences(records: Sequence[EpisodeResult], reference: str, by: str = "predictor") -> list[dict[str, Any]]:
    """Each predictor (or planner, ``by="planner"``) minus ``reference`` on the same episodes, drop rates pooled.

    Intervals come from the cluster bootstrap over (scenario, seed), the pairs kept together.
    """
    rows = []
    for name in _ordered([_ROLES[by][0](r) for r in records]):
        if name == reference:
            continue
        mine, theirs = _paired(records, name, reference, by)
        if not mine:
            continue
        clusters = _clusters(mine)
        row: dict[str, Any] = {"name": name, "reference": reference, "pairs": len(mine)}
        for column in PAIRED:
            values = np.array([[column.value(a) for a in mine], [column.value(b) for b in theirs]])
            both = np.where(np.isfinite(values).all(axis=0), values[0] - values[1], np.nan)
            row[column.key] = cluster_bootstrap(both, clusters)
        rows.append(row)
    return rows


def gap_closed(records: Sequence[EpisodeResult], low: str = "none", high: str = "oracle") -> list[dict[str, Any]]:
    """Per predictor, the share of the ``low`` -> ``high`` collision-rate gap it closes, on paired episodes.

    ``(rate[low] - rate[p]) / (rate[low] - rate[high])`` on the episodes all three ran, with its cluster
    bootstrap interval; ``gap`` is ``rate[low] - rate[high]`` itself with its interval.
    """
    rows = []
    for name in _ordered([r.predictor for r in records]):
        if name in (low, high):
            continue
        mine, lows = _paired(records, name, low)
        found = {(_pair_key(r), r.planner): r for r in records if r.predictor == high}
        triples = [
            (a, b, found[(_pair_key(a), a.planner)])
            for a, b in zip(mine, lows, strict=True)
            if (_pair_key(a), a.planner) in found
        ]
        if not triples:
            continue
        values = np.array([[float(x.collision) for x in triple] for triple in triples]).T  # [3, n]: p, low, high
        clusters = _clusters([t[0] for t in triples])
        share = cluster_bootstrap(values, clusters, _share_closed)
        gap = cluster_bootstrap(values, clusters, lambda m: m[1] - m[2])
        rows.append({"name": name, "low": low, "high": high, "gap_closed": share, "gap": gap})
    return rows


def _share_closed(means: np.ndarray) -> np.ndarray:
    """``(low - p) / (low - high)`` from row means ``[p, low, high]``; NaN where there is no gap to close."""
    return (means[1] - means[0]) / np.where(means[1] > means[2], means[1] - means[2], np.nan)


def seed_estimate(records: Sequence[EpisodeResult], reference: str) -> dict[str, Any] | None:
    """From these records as a pilot: seeds per scenario to resolve a 10-point collision difference.

    For each predictor against ``reference`` (per track) the per-(scenario, seed) paired collision differences
    give their spread; the estimate is the largest over the comparisons (see :func:`seeds_to_resolve`).
    """
    needs = []
    for sensor, planner in tracks(records):
        track = [r for r in records if (r.sensor, r.planner) == (sensor, planner)]
        for name in _ordered([r.predictor for r in track]):
            mine, theirs = _paired(track, name, reference)
            if name == reference or not mine:
                continue
            clusters = _clusters(mine)
            differences = np.array([float(a.collision) - float(b.collision) for a, b in zip(mine, theirs, strict=True)])
            per_cluster = np.bincount(clusters, differences) / np.bincount(clusters)
            scenarios = len({r.scenario for r in mine})
            if per_cluster.size < 3:
                continue
            seeds = seeds_to_resolve(per_cluster, scenarios, RESOLVE_DIFFERENCE)
            needs.append(
                {
                    "sensor": sensor,
                    "planner": planner,
                    "predictor": name,
                    "seeds": seeds,
                    "cluster_sd": float(np.std(per_cluster, ddof=1)),
                    "pilot_clusters": int(per_cluster.size),
                }
            )
    if not needs:
        return None
    worst = max(needs, key=lambda n: n["seeds"])
    return {
        "difference": RESOLVE_DIFFERENCE,
        "power": 0.8,
        "level": 0.95,
        "reference": reference,
        "seeds_needed": math.ceil(worst["seeds"]),
        "worst": worst,
        "comparisons": needs,
    }


def summarise(records: Sequence[EpisodeResult], reference: str = DEFAULT_REFERENCE) -> dict[str, Any]:
    """Every figure of the report: per track the rows, the paired differences and the gap closed; the
    planner comparisons; per scenario rows; the seed estimate. Estimates stay :class:`Estimate` objects."""
    if not records:
        raise SweepError("no episode records to report")
    summary: dict[str, Any] = {"reference": reference, "tracks": [], "planners": [], "scenarios": []}
    for sensor, planner in tracks(records):
        track = [r for r in records if (r.sensor, r.planner) == (sensor, planner)]
        summary["tracks"].append(
            {
                "sensor": sensor,
                "planner": planner,
                "rows": track_rows(track),
                "paired": paired_differences(track, reference),
                "gap_closed": gap_closed(track),
            }
        )
    planners = _ordered([r.planner for r in records])
    if len(planners) > 1:
        for sensor in _ordered([r.sensor for r in records]):
            mine = [r for r in records if r.sensor == sensor]
            rows = [
                _row(
                    [r for r in mine if (r.planner, r.predictor) == (planner, predictor)],
                    planner=planner,
                    predictor=predictor,
                )
                for planner in planners
                for predictor in _ordered([r.predictor for r in mine])
            ]
            paired = [
                {**row, "predictor": predictor}
                for predictor in _ordered([r.predictor for r in mine])
                for row in paired_differences([r for r in mine if r.predictor == predictor], planners[0], by="planner")
            ]
            summary["planners"].append({"sensor": sensor, "rows": [r for r in rows if r["episodes"]], "paired": paired})
    for sensor, planner in tracks(records):
        track = [r for r in records if (r.sensor, r.planner) == (sensor, planner)]
        for scenario in _ordered([r.scenario for r in track]):
            for predictor in _ordered([r.predictor for r in track]):
                group = [r for r in track if (r.scenario, r.predictor) == (scenario, predictor)]
                if group:
                    summary["scenarios"].append(
                        _row(group, sensor=sensor, planner=planner, scenario=scenario, predictor=predictor)
                    )
    summary["seed_estimate"] = seed_estimate(records, reference)
    return summary


def _jsonable(value: Any) -> Any:
    """Estimates as ``{"mean", "ci95", ...}``, NaN and inf as None, recursively."""
    if isinstance(value, Estimate):
        return value.to_json()
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# --- tables ----------------------------------------------------------------------------------------------


def _cell(estimate: Estimate, fmt: str, signed: bool = False) -> str:
    if not math.isfinite(estimate.mean):
        return "-"
    fmt = fmt.replace("{:", "{:+") if signed else fmt
    if not (math.isfinite(estimate.low) and math.isfinite(estimate.high)):
        return fmt.format(estimate.mean)
    return f"{fmt.format(estimate.mean)} [{fmt.format(estimate.low)}, {fmt.format(estimate.high)}]"


def _lead(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def format_table(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], columns: Sequence[Column]) -> str:
    """A markdown table: the ``keys`` columns, the episode count, then each column as ``mean [low, high]``."""
    header = [*keys, "n", *(c.header for c in columns)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for row in rows:
        cells = [*(_lead(row[k]) for k in keys), str(row["episodes"]), *(_cell(row[c.key], c.fmt) for c in columns)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _verdict(estimate: Estimate) -> str:
    return "no significant difference" if estimate.covers_zero else ("higher" if estimate.low > 0 else "lower")


def format_paired(rows: Sequence[Mapping[str, Any]], what: str = "predictor") -> str:
    """Paired differences (name minus reference) with intervals and, for collisions, what they say."""
    header = [what, "pairs", *(f"Δ {c.header}" for c in PAIRED), "collision difference"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for row in rows:
        within = f" ({row['predictor']})" if "predictor" in row else ""
        cells = [f"{row['name']} - {row['reference']}{within}", str(row["pairs"])]
        cells += [_cell(row[c.key], c.fmt, signed=True) for c in PAIRED]
        lines.append("| " + " | ".join([*cells, _verdict(row["collision_rate"])]) + " |")
    return "\n".join(lines)


def format_gap(rows: Sequence[Mapping[str, Any]]) -> str:
    """The share of the collision gap closed per predictor, with intervals."""
    lines = ["| predictor | none - oracle collision gap | share of the gap closed |", "|---|---|---|"]
    for row in rows:
        gap, share = row["gap"], row["gap_closed"]
        closed = "- (no gap resolved)" if gap.covers_zero else _cell(share, "{:.2f}")
        lines.append(f"| {row['name']} | {_cell(gap, '{:.2f}', signed=True)} | {closed} |")
    return "\n".join(lines)


# --- results files ---------------------------------------------------------------------------------------


def save_results(results: Sequence[EpisodeResult], path: str | Path, meta: Mapping[str, Any]) -> Path:
    """Write ``{"meta": ..., "episodes": [...]}`` (one record per episode, all metrics and seeds), atomically."""
    payload = {"meta": dict(meta), "episodes": [r.to_dict() for r in results]}
    return write_atomic(path, json.dumps(payload, indent=1, allow_nan=False))


def load_results(path: str | Path) -> tuple[list[EpisodeResult], dict[str, Any]]:
    """Read a file written by :func:`save_results`."""
    try:
        payload = json.loads(Path(path).read_text(encoding="utf-8"))
        return [EpisodeResult.from_dict(r) for r in payload["episodes"]], dict(payload.get("meta", {}))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataFormatError(f"{path}: not a results file of the closed-loop benchmark ({exc})") from None


# --- plots -------------------------------------------------------------------------------------------------


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_clearance(results: Sequence[EpisodeResult], path: str | Path) -> Path:
    """Box plots of ``min_clearance_m`` per predictor and drop rate, one panel per track, with 0 and 0.5 m lines."""
    plt = _pyplot()
    groups = tracks(results)
    predictors = _ordered([r.predictor for r in results])
    drops = sorted({r.drop_rate for r in results})
    width_in = max(6.0, 1.6 + 0.7 * len(predictors) * len(drops))
    figure, axes = plt.subplots(len(groups), 1, figsize=(width_in, 3.6 * len(groups)), squeeze=False)
    width = 0.8 / len(drops)
    colours = plt.get_cmap("viridis")(np.linspace(0.15, 0.85, len(drops)))
    for panel, (sensor, planner) in zip(axes[:, 0], groups, strict=True):
        for d, drop in enumerate(drops):
            data = [
                [
                    r.min_clearance_m
                    for r in results
                    if (r.predictor, r.drop_rate, r.sensor, r.planner) == (p, drop, sensor, planner)
                ]
                for p in predictors
            ]
            positions = np.arange(len(predictors)) + (d - (len(drops) - 1) / 2) * width
            kept = [(x, v) for x, v in zip(positions, data, strict=True) if v]
            if kept:
                boxes = panel.boxplot(
                    [v for _, v in kept], positions=[x for x, _ in kept], widths=width * 0.9, patch_artist=True
                )
                for box in boxes["boxes"]:
                    box.set_facecolor(colours[d])
            panel.plot([], [], color=colours[d], linewidth=8, label=f"drop rate {drop:g}")
        panel.axhline(0.0, color="tab:red", linewidth=1.0, linestyle="--")
        panel.axhline(0.5, color="tab:gray", linewidth=1.0, linestyle=":")
        panel.set_xticks(np.arange(len(predictors)), predictors)
        panel.set_ylabel("min clearance (m)")
        panel.set_title(f"Closest approach per episode (below 0: contact); sensor {sensor}, planner {planner}")
    axes[-1, 0].legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=len(drops), fontsize=8, frameon=False)
    figure.tight_layout()
    return _save(figure, path, plt)


def plot_rates_vs_drop_rate(summary: Mapping[str, Any], path: str | Path) -> Path:
    """Collision and success rates against the drop rate with 95 % intervals, per track, one line per predictor."""
    plt = _pyplot()
    groups = summary["tracks"]
    figure, axes = plt.subplots(len(groups), 2, figsize=(10.0, 3.4 * len(groups)), squeeze=False)
    for panels, track in zip(axes, groups, strict=True):
        rows = [row for row in track["rows"] if row["drop_rate"] != POOLED]
        for panel, key in zip(panels, ("collision_rate", "success_rate"), strict=True):
            for predictor in _ordered([row["predictor"] for row in rows]):
                mine = sorted((row for row in rows if row["predictor"] == predictor), key=lambda row: row["drop_rate"])
                x = np.array([row["drop_rate"] for row in mine])
                est = [row[key] for row in mine]
                mean = np.array([e.mean for e in est])
                err = np.array([[e.mean - e.low for e in est], [e.high - e.mean for e in est]])
                panel.errorbar(x, mean, yerr=np.nan_to_num(err), marker="o", capsize=3, label=predictor)
            panel.set_title(f"{key.replace('_', ' ')}: {track['sensor']}, {track['planner']}", fontsize=9)
            panel.set_xlabel("drop rate", fontsize=8)
            panel.set_ylim(-0.05, 1.05)
    axes[0, 0].legend(fontsize=7)
    figure.tight_layout()
    return _save(figure, path, plt)


def _save(figure: Any, path: str | Path, plt: Any) -> Path:
    """Save through a temporary name and a rename, so a reader never sees half a PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp.png")
    figure.savefig(temporary, dpi=110)
    plt.close(figure)
    temporary.replace(path)
    return path


# --- the report --------------------------------------------------------------------------------------------


def _track_section(track: Mapping[str, Any], reference: str) -> list[str]:
    title = f"## Sensor `{track['sensor']}`, planner `{track['planner']}`"
    lines = [
        title,
        "",
        "Safety:",
        "",
        format_table(track["rows"], ("predictor", "drop_rate"), SAFETY),
        "",
        "Efficiency and forecasts:",
        "",
        format_table(track["rows"], ("predictor", "drop_rate"), EFFICIENCY),
        "",
    ]
    if track["paired"]:
        lines += [
            f"Paired differences against `{reference}` (same scenario, seed and drop rate; drop rates pooled, "
            "intervals over (scenario, seed) clusters):",
            "",
            format_paired(track["paired"]),
            "",
        ]
    if track["gap_closed"]:
        lines += [
            "Share of the `none` -> `oracle` collision gap closed (paired episodes):",
            "",
            format_gap(track["gap_closed"]),
            "",
        ]
    return lines


def _planner_section(block: Mapping[str, Any]) -> list[str]:
    keys = ("planner", "predictor")
    lines = [
        f"## Planners, sensor `{block['sensor']}` (drop rates pooled)",
        "",
        format_table(block["rows"], keys, SAFETY[:3] + SAFETY[4:5] + EFFICIENCY[:2]),
        "",
    ]
    if block["paired"]:
        lines += [
            "Paired differences against the first planner, per predictor (same episodes):",
            "",
            format_paired(block["paired"], what="planner"),
            "",
        ]
    return lines


def _seed_section(estimate: Mapping[str, Any] | None) -> list[str]:
    if estimate is None:
        return []
    worst = estimate["worst"]
    return [
        "## Seeds needed",
        "",
        f"Taking these episodes as a pilot: to detect a {estimate['difference']:.0%} collision-rate difference "
        f"against `{estimate['reference']}` with 80 % power at the 95 % level, paired by (scenario, seed) with "
        f"drop rates pooled, needs about **{estimate['seeds_needed']} seeds** per scenario. The largest need is "
        f"{worst['predictor']} on sensor {worst['sensor']}, planner {worst['planner']} (per-cluster standard "
        f"deviation {worst['cluster_sd']:.2f} over {worst['pilot_clusters']} pilot clusters).",
        "",
    ]


def write_report(
    results: Sequence[EpisodeResult], out_dir: str | Path, meta: Mapping[str, Any], summary: Mapping[str, Any]
) -> Path:
    """Write ``report.md`` with the tables and the plots (written beside it), atomically; returns its path."""
    out_dir = Path(out_dir)
    clearance_png = plot_clearance(results, out_dir / "clearance.png")
    rates_png = plot_rates_vs_drop_rate(summary, out_dir / "rates_vs_drop_rate.png")
    reference = summary["reference"]
    lines = [
        f"# Closed-loop benchmark: suite `{meta.get('suite', '?')}`",
        "",
        f"{len(results)} episodes: predictors {', '.join(_ordered([r.predictor for r in results]))}; "
        f"planners {', '.join(_ordered([r.planner for r in results]))}; "
        f"sensors {', '.join(_ordered([r.sensor for r in results]))}; "
        f"drop rates {', '.join(f'{d:g}' for d in sorted({r.drop_rate for r in results}))}; "
        f"seeds {_seed_range(sorted({r.seed for r in results}))}. Command: `{meta.get('command', '')}`.",
        "",
        "Every figure is `estimate [95 % interval]`: rates and means over episodes, intervals from a bootstrap "
        "that resamples (scenario, seed) clusters, so that pooling drop rates does not overstate the sample. "
        "Time to goal averages the successful episodes, contact speed the collisions, min TTC the episodes "
        "with a closing person; definitions in docs/control.md. Where an interval holds 0 the difference is "
        "not significant at the 95 % level.",
        "",
    ]
    for track in summary["tracks"]:
        lines += _track_section(track, reference)
    for block in summary["planners"]:
        lines += _planner_section(block)
    lines += [
        "## Per scenario (drop rates pooled)",
        "",
        format_table(summary["scenarios"], ("sensor", "planner", "scenario", "predictor"), SAFETY[:2] + SAFETY[4:5]),
        "",
    ]
    lines += _seed_section(summary["seed_estimate"])
    lines += [
        "## Plots",
        "",
        f"![minimum clearance per predictor]({clearance_png.name})",
        "",
        f"![collision and success against the drop rate]({rates_png.name})",
        "",
    ]
    notes = meta.get("notes")
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    return write_atomic(out_dir / "report.md", "\n".join(lines))


def _seed_range(seeds: Sequence[int]) -> str:
    contiguous = seeds == list(range(seeds[0], seeds[0] + len(seeds))) if seeds else False
    return f"{seeds[0]}..{seeds[-1]}" if contiguous and len(seeds) > 2 else ", ".join(map(str, seeds))


def write_outputs(
    results: Sequence[EpisodeResult], out_dir: str | Path, meta: Mapping[str, Any], reference: str = DEFAULT_REFERENCE
) -> dict[str, Any]:
    """``results.json``, ``summary.json`` (every figure as ``{mean, ci95}``), ``report.md`` and its plots."""
    out_dir = Path(out_dir)
    summary = summarise(results, reference)
    save_results(results, out_dir / "results.json", meta)
    write_atomic(
        out_dir / "summary.json", json.dumps(_jsonable({"meta": dict(meta), **summary}), indent=1, allow_nan=False)
    )
    write_report(results, out_dir, meta, summary)
    return summary

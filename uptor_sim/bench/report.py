"""Tables, targets, plots and a markdown report from closed-loop episode results.

Rows aggregate episodes per (predictor, drop rate): rates over episodes, means over episodes (time to
goal over the successful ones), and the 5th percentile of ``min_clearance_m`` (the close calls). The
targets of the benchmark compare UPTor with the baselines on those rows; a target whose predictors were
not run is reported as not evaluated. Plots use matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.bench.closed_loop import EpisodeResult

__all__ = [
    "COLUMNS",
    "Target",
    "evaluate_targets",
    "format_table",
    "load_results",
    "plot_clearance",
    "plot_metrics_vs_drop_rate",
    "save_results",
    "scenario_rows",
    "summarise",
    "write_report",
]


@dataclass(frozen=True)
class Column:
    """One column of the summary table: its key in a row, its header and number format."""

    key: str
    header: str
    fmt: str


COLUMNS: tuple[Column, ...] = (
    Column("episodes", "n", "{:d}"),
    Column("success_rate", "success", "{:.2f}"),
    Column("collision_rate", "collision", "{:.2f}"),
    Column("min_clearance_mean_m", "clear mean m", "{:.3f}"),
    Column("min_clearance_p5_m", "clear p5 m", "{:.3f}"),
    Column("intrusion_time_mean_s", "intrusion s", "{:.2f}"),
    Column("time_to_goal_mean_s", "to goal s", "{:.1f}"),
    Column("path_length_mean_m", "path m", "{:.2f}"),
    Column("mean_abs_jerk_mps3", "jerk m/s3", "{:.2f}"),
    Column("ade_tr_m", "ade_tr m", "{:.3f}"),
    Column("mpjpe_global_m", "mpjpe_gl m", "{:.3f}"),
    Column("controller_ms_mean", "ctrl ms", "{:.1f}"),
)
PLOTTED = (
    ("success_rate", "success rate"),
    ("collision_rate", "collision rate"),
    ("min_clearance_mean_m", "mean min clearance (m)"),
    ("min_clearance_p5_m", "5th pct min clearance (m)"),
    ("intrusion_time_mean_s", "intrusion time (s)"),
    ("time_to_goal_mean_s", "time to goal (s)"),
    ("path_length_mean_m", "path length (m)"),
    ("mean_abs_jerk_mps3", "mean abs jerk (m/s^3)"),
    ("ade_tr_m", "online ade_tr (m)"),
    ("mpjpe_global_m", "online mpjpe_global (m)"),
)


def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _aggregate(group: Sequence[EpisodeResult]) -> dict[str, Any]:
    clearances = [r.min_clearance_m for r in group]
    finite = [c for c in clearances if math.isfinite(c)]
    return {
        "episodes": len(group),
        "success_rate": float(np.mean([r.success for r in group])),
        "collision_rate": float(np.mean([r.collision for r in group])),
        "wall_collision_rate": float(np.mean([r.wall_collision for r in group])),
        "min_clearance_mean_m": _mean(clearances),
        "min_clearance_p5_m": float(np.percentile(finite, 5)) if finite else math.nan,
        "intrusion_time_mean_s": _mean([r.intrusion_time_s for r in group]),
        "time_to_goal_mean_s": _mean([r.time_to_goal_s for r in group]),
        "path_length_mean_m": _mean([r.path_length_m for r in group]),
        "mean_abs_jerk_mps3": _mean([r.mean_abs_jerk_mps3 for r in group]),
        "ade_tr_m": _mean([r.ade_tr_m for r in group]),
        "mpjpe_global_m": _mean([r.mpjpe_global_m for r in group]),
        "controller_ms_mean": _mean([r.controller_ms_mean for r in group]),
        "predict_ms_mean": _mean([r.predict_ms_mean for r in group]),
    }


def _ordered(values: Sequence[Any]) -> list[Any]:
    """Distinct values in order of first appearance."""
    return list(dict.fromkeys(values))


def summarise(results: Sequence[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (predictor, drop rate), in the order the results list them."""
    rows = []
    for predictor in _ordered([r.predictor for r in results]):
        for drop in sorted({r.drop_rate for r in results if r.predictor == predictor}):
            group = [r for r in results if r.predictor == predictor and r.drop_rate == drop]
            rows.append({"predictor": predictor, "drop_rate": drop, **_aggregate(group)})
    return rows


def scenario_rows(results: Sequence[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (scenario, predictor), over every drop rate and seed."""
    rows = []
    for scenario in _ordered([r.scenario for r in results]):
        for predictor in _ordered([r.predictor for r in results]):
            group = [r for r in results if r.scenario == scenario and r.predictor == predictor]
            if group:
                rows.append({"scenario": scenario, "predictor": predictor, **_aggregate(group)})
    return rows


def _cell(value: Any, fmt: str) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "-"
    return fmt.format(value)


def format_table(rows: Sequence[Mapping[str, Any]], keys: Sequence[str] = ("predictor", "drop_rate")) -> str:
    """A markdown table of ``rows`` with the leading ``keys`` columns and :data:`COLUMNS`."""
    header = [*keys, *(c.header for c in COLUMNS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    for row in rows:
        lead = [f"{row[k]:g}" if isinstance(row[k], float) else str(row[k]) for k in keys]
        lines.append("| " + " | ".join([*lead, *(_cell(row[c.key], c.fmt) for c in COLUMNS)]) + " |")
    return "\n".join(lines)


# --- targets ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    """One benchmark target: what it asks, the measured figures, and whether it is met (None: not evaluated)."""

    name: str
    detail: str
    met: bool | None


def _pooled(rows: Sequence[Mapping[str, Any]], predictor: str, key: str) -> float | None:
    """``key`` of ``predictor`` averaged over its drop rates (None when the predictor was not run)."""
    values = [row[key] for row in rows if row["predictor"] == predictor]
    return float(np.mean(values)) if values else None


def _gap_closed(
    rows: Sequence[Mapping[str, Any]], key: str, higher_is_better: bool, names: Mapping[str, str]
) -> Target:
    none, oracle, uptor = (_pooled(rows, names[k], key) for k in ("none", "oracle", "uptor"))
    label = f"UPTor closes at least half of the none-to-oracle gap on {key}"
    if none is None or oracle is None or uptor is None:
        return Target(label, "not evaluated: needs none, oracle and uptor", None)
    gap = (oracle - none) if higher_is_better else (none - oracle)
    gained = (uptor - none) if higher_is_better else (none - uptor)
    share = gained / gap if abs(gap) > 1e-12 else math.nan
    detail = f"none {none:.3f}, uptor {uptor:.3f}, oracle {oracle:.3f}: gap closed {share:.0%}"
    if not math.isfinite(share):
        return Target(label, f"none {none:.3f}, uptor {uptor:.3f}, oracle {oracle:.3f}: no gap to close", None)
    return Target(label, detail, bool(share >= 0.5))


def evaluate_targets(rows: Sequence[Mapping[str, Any]], names: Mapping[str, str] | None = None) -> list[Target]:
    """The targets of the closed-loop benchmark on summary rows, pooled over drop rates.

    ``names`` maps the roles ``none``, ``constant_velocity``, ``uptor``, ``oracle`` to predictor names.
    """
    names = {**{k: k for k in ("none", "constant_velocity", "uptor", "oracle")}, **(names or {})}
    targets = []
    uptor = _pooled(rows, names["uptor"], "collision_rate")
    for baseline in ("constant_velocity", "none"):
        other = _pooled(rows, names[baseline], "collision_rate")
        label = f"UPTor's collision rate is no higher than {baseline}'s"
        if uptor is None or other is None:
            targets.append(Target(label, f"not evaluated: needs uptor and {baseline}", None))
        else:
            targets.append(Target(label, f"uptor {uptor:.3f}, {baseline} {other:.3f}", bool(uptor <= other + 1e-12)))
    targets.append(_gap_closed(rows, "collision_rate", False, names))
    targets.append(_gap_closed(rows, "min_clearance_p5_m", True, names))
    return targets


def format_targets(targets: Sequence[Target]) -> str:
    """Targets as markdown list items with MET / NOT MET / NOT EVALUATED."""
    status = {True: "MET", False: "NOT MET", None: "NOT EVALUATED"}
    return "\n".join(f"- **{status[t.met]}**: {t.name} ({t.detail})" for t in targets)


# --- results files ----------------------------------------------------------------------------------------


def save_results(results: Sequence[EpisodeResult], path: str | Path, meta: Mapping[str, Any]) -> Path:
    """Write ``{"meta": ..., "episodes": [...]}`` (one record per episode, all metrics and seeds) as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"meta": dict(meta), "episodes": [r.to_dict() for r in results]}
    path.write_text(json.dumps(payload, indent=1))
    return path


def load_results(path: str | Path) -> tuple[list[EpisodeResult], dict[str, Any]]:
    """Read a file written by :func:`save_results`."""
    payload = json.loads(Path(path).read_text())
    return [EpisodeResult.from_dict(r) for r in payload["episodes"]], dict(payload.get("meta", {}))


# --- plots ---------------------------------------------------------------------------------------------------


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_clearance(results: Sequence[EpisodeResult], path: str | Path) -> Path:
    """Box plots of ``min_clearance_m`` per predictor, one box per drop rate, with the 0 and 0.5 m lines."""
    plt = _pyplot()
    predictors = _ordered([r.predictor for r in results])
    drops = sorted({r.drop_rate for r in results})
    figure, axes = plt.subplots(figsize=(max(6.0, 1.6 + 0.7 * len(predictors) * len(drops)), 4.2))
    width = 0.8 / len(drops)
    colours = plt.get_cmap("viridis")(np.linspace(0.15, 0.85, len(drops)))
    for d, drop in enumerate(drops):
        data = [[r.min_clearance_m for r in results if r.predictor == p and r.drop_rate == drop] for p in predictors]
        positions = np.arange(len(predictors)) + (d - (len(drops) - 1) / 2) * width
        boxes = axes.boxplot(data, positions=positions, widths=width * 0.9, patch_artist=True, showfliers=True)
        for box in boxes["boxes"]:
            box.set_facecolor(colours[d])
        axes.plot([], [], color=colours[d], linewidth=8, label=f"drop rate {drop:g}")
    axes.axhline(0.0, color="tab:red", linewidth=1.0, linestyle="--")
    axes.axhline(0.5, color="tab:gray", linewidth=1.0, linestyle=":")
    axes.set_xticks(np.arange(len(predictors)), predictors)
    axes.set_ylabel("min clearance per episode (m)")
    axes.set_title("Closest approach to any person (below 0: contact)")
    axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=len(drops), fontsize=8, frameon=False)
    figure.tight_layout()
    return _save(figure, path, plt)


def plot_metrics_vs_drop_rate(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """One panel per metric of :data:`PLOTTED` against the drop rate, one line per predictor."""
    plt = _pyplot()
    columns = 5
    figure, axes = plt.subplots(2, columns, figsize=(3.2 * columns, 6.0))
    predictors = _ordered([row["predictor"] for row in rows])
    for panel, (key, label) in zip(axes.ravel(), PLOTTED, strict=True):
        for predictor in predictors:
            mine = sorted((row for row in rows if row["predictor"] == predictor), key=lambda row: row["drop_rate"])
            panel.plot([row["drop_rate"] for row in mine], [row[key] for row in mine], marker="o", label=predictor)
        panel.set_title(label, fontsize=9)
        panel.set_xlabel("drop rate", fontsize=8)
        panel.tick_params(labelsize=7)
    axes.ravel()[0].legend(fontsize=7)
    figure.tight_layout()
    return _save(figure, path, plt)


def _save(figure: Any, path: str | Path, plt: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


# --- the report --------------------------------------------------------------------------------------------


def write_report(results: Sequence[EpisodeResult], out_dir: str | Path, meta: Mapping[str, Any]) -> Path:
    """Write ``report.md`` with the tables, the targets and the plots (written beside it); returns its path."""
    out_dir = Path(out_dir)
    rows = summarise(results)
    clearance_png = plot_clearance(results, out_dir / "clearance.png")
    drop_png = plot_metrics_vs_drop_rate(rows, out_dir / "metrics_vs_drop_rate.png")
    names = meta.get("predictor_roles", {})
    lines = [
        f"# Closed-loop benchmark: suite `{meta.get('suite', '?')}`",
        "",
        f"{len(results)} episodes: predictors {', '.join(_ordered([r.predictor for r in results]))}; "
        f"drop rates {', '.join(f'{d:g}' for d in sorted({r.drop_rate for r in results}))}; "
        f"seeds {meta.get('seeds', '?')}. Command: `{meta.get('command', '')}`.",
        "",
        "Rates and means are over episodes; `clear p5` is the 5th percentile of the episodes' minimum clearance; "
        "time to goal averages the successful episodes; online forecast errors compare every forecast the "
        "controller used with the true future (see docs/control.md).",
        "",
        "## Per predictor and drop rate",
        "",
        format_table(rows),
        "",
        "## Targets (pooled over drop rates)",
        "",
        format_targets(evaluate_targets(rows, names)),
        "",
        "## Per scenario (all drop rates and seeds)",
        "",
        format_table(scenario_rows(results), keys=("scenario", "predictor")),
        "",
        "## Plots",
        "",
        f"![minimum clearance per predictor]({clearance_png.name})",
        "",
        f"![metrics against the drop rate]({drop_png.name})",
        "",
    ]
    notes = meta.get("notes")
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path

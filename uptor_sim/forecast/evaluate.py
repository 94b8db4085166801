"""Scoring predictors on a protocol's test windows: every metric, per activity, per horizon step, with drops and
under rigid motions of the input (the paper's Table 3), through the same :class:`Predictor` interface users get.

Each window becomes a :class:`History` (its observed frames, with the frames a
drop mask removes zeroed and marked invalid), every predictor forecasts it, and
the forecast is compared with the recorded future at the same timestamps.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uptor_sim.errors import UptorSimError
from uptor_sim.forecast.dataset import PhasedClip, Windows, drop_exact, load_phased, protocol_clips
from uptor_sim.forecast.metrics import METRIC_NAMES, STEP_ERRORS, step_errors, summarise_steps
from uptor_sim.forecast.predictor import (
    ConstantVelocityPredictor,
    History,
    Predictor,
    UPTorPredictor,
    ZeroVelocityPredictor,
    load_predictor,
)
from uptor_sim.forecast.protocols import Protocol, get_protocol
from uptor_sim.motion.sources import split_of

__all__ = [
    "ACTIVITIES",
    "EVAL_SPLITS",
    "WindowForecasts",
    "build_predictors",
    "coverage",
    "evaluate_windows",
    "evaluation_clips",
    "fit_baseline_spread",
    "forecast_windows",
    "rigid_motion_robustness",
    "run_evaluation",
    "window_sources",
]

ACTIVITIES = ("walk", "run", "turn", "stand")
EVAL_SPLITS = ("subjects", "trials", "stand")
SPLIT_CHOICES = {"subjects": ("subjects",), "trials": ("trials",), "stand": ("stand",), "both": ("subjects", "trials"),
                 "all": EVAL_SPLITS}  # fmt: skip
# The UPTor paper's CMU numbers at 1 s (its own split and 31-joint skeleton; shown beside ours, never as a target).
PAPER_CMU = {"ade_po_vec": 0.45, "fde_po_vec": 0.71, "ade_tr": 0.07, "fde_tr": 0.14}
# Ratios printed: (metric, reference predictor).
RATIOS = (("ade_tr", "constant_velocity"), ("mpjpe_pose", "zero_velocity"), ("mpjpe_global", "constant_velocity"))
LEVELS = ("0.5", "0.9")
ROBUSTNESS_TRANSLATION_M = 10.0


# --- predictors ------------------------------------------------------------------------------------


def build_predictors(spec: str, checkpoint: str | Path, protocol: Protocol) -> dict[str, Predictor]:
    """Predictors from a comma-separated spec (``uptor``, ``uptor_interp``, the baselines, ``NAME=CHECKPOINT``)."""
    predictors: dict[str, Predictor] = {}
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        name, _, path = item.partition("=")
        if name == "zero_velocity" and not path:
            predictors[name] = ZeroVelocityPredictor(protocol.rate_hz)
        elif name == "constant_velocity" and not path:
            predictors[name] = ConstantVelocityPredictor(protocol.rate_hz)
        elif name in ("uptor", "uptor_interp") or path:
            source = path or checkpoint
            gap_mode = "interpolate" if name.endswith("_interp") else "mask"
            predictors[name] = load_predictor(
                source, gap_mode=gap_mode, expected_protocol=protocol, expected_skeleton=protocol.skeleton
            )
        else:
            raise UptorSimError(f"--predictors: unknown predictor {name!r}; expected uptor, uptor_interp, "
                                "constant_velocity, zero_velocity or NAME=CHECKPOINT")  # fmt: skip
    if not predictors:
        raise UptorSimError("--predictors: no predictor given")
    return predictors


# --- forecasting and scoring --------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class WindowForecasts:
    """Forecasts of every window: ``keypoints [W, T_out, J, 3]`` and the 50 % / 90 % radii ``[W, T_out, J]``."""

    keypoints: np.ndarray
    radius50: np.ndarray
    radius90: np.ndarray


def forecast_windows(
    windows: Windows, keep: np.ndarray, predictor: Predictor, *, batch_size: int = 512
) -> WindowForecasts:
    """Forecasts of every window from its observed frames where ``keep [W, T_in]``, with their radii."""
    horizon_s = windows.protocol.horizon_s
    parts = []
    for start in range(0, len(windows), batch_size):
        part = slice(start, start + batch_size)
        history = History(
            keypoints=windows.observed[part] * keep[part, :, None, None],
            timestamps=windows.observed_times[part],
            valid=keep[part],
            skeleton=windows.skeleton,
        )
        forecast = predictor.predict(history, horizon_s)
        if forecast.keypoints.shape != windows.future[part].shape or not np.allclose(
            forecast.timestamps, windows.future_times[part], atol=1e-6
        ):
            raise UptorSimError(
                f"predictor {type(predictor).__name__}: forecast of shape {forecast.keypoints.shape} at its "
                f"timestamps does not match the protocol's future frames {windows.future[part].shape}"
            )
        parts.append((forecast.keypoints, forecast.radius50, forecast.radius90))
    keypoints, radius50, radius90 = (np.concatenate(column) for column in zip(*parts, strict=True))
    return WindowForecasts(keypoints, radius50, radius90)


def coverage(keypoints: np.ndarray, radius_m: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``[T]`` share of true joints within ``radius_m [W, T, J]`` of the forecast ``keypoints [W, T, J, 3]``."""
    inside = np.linalg.norm(keypoints.astype(np.float64) - truth, axis=-1) <= radius_m
    return inside.mean(axis=(0, 2))


def _horizons(protocol: Protocol) -> dict[str, int]:
    """Reported horizons: 1 s and 2 s where the protocol reaches them, and always its full horizon."""
    steps = {f"{h:.1f}s": protocol.steps_for(h) for h in (1.0, 2.0) if h <= protocol.horizon_s + 1e-9}
    steps.setdefault(f"{protocol.horizon_s:.1f}s", protocol.predicted)
    return steps


def window_sources(clip_ids: np.ndarray) -> np.ndarray:
    """``[W]`` data source of each window: ``cmu``, ``bandai:dataset-<n>`` or the clip id's prefix."""
    ids = np.asarray(clip_ids, dtype=str)
    prefix = np.char.partition(ids, ":")[:, 0]
    dataset = np.char.partition(np.char.partition(ids, ":")[:, 2], "_")[:, 0]
    return np.where(prefix == "bandai", np.char.add("bandai:", dataset), prefix)


def evaluate_windows(windows: Windows, forecasts: Mapping[str, WindowForecasts]) -> dict[str, Any]:
    """Every metric per predictor, overall and per activity, at each reported horizon, plus per-step curves and
    the coverage of the 50 % and 90 % regions per step."""
    root = windows.skeleton.root
    horizons = _horizons(windows.protocol)
    groups = {"overall": np.ones(len(windows), dtype=bool)}
    groups.update({a: windows.activity == a for a in ACTIVITIES})
    out: dict[str, Any] = {}
    for name, forecast in forecasts.items():
        errors = step_errors(forecast.keypoints, windows.future, root=root)
        per_window = {h: summarise_steps(errors, steps) for h, steps in horizons.items()}
        by_group = {}
        for group, mask in groups.items():
            if not mask.any():
                continue
            by_group[group] = {h: {m: float(v[m][mask].mean()) for m in METRIC_NAMES} for h, v in per_window.items()}
        radii = {"0.5": forecast.radius50, "0.9": forecast.radius90}
        sources = window_sources(windows.clip_ids)
        by_source = {
            source: {h: {m: float(v[m][sources == source].mean()) for m in METRIC_NAMES} for h, v in per_window.items()}
            for source in np.unique(sources)
        }
        out[name] = {
            "by_activity": by_group,
            "by_source": by_source,
            "per_step": {e: errors[e].mean(axis=0).tolist() for e in STEP_ERRORS},
            "coverage": {q: coverage(forecast.keypoints, radii[q], windows.future).tolist() for q in LEVELS},
        }
    return out


def rigid_motion_robustness(
    windows: Windows, predictors: Mapping[str, Predictor], keep: np.ndarray, rng: np.random.Generator
) -> dict[str, Any]:
    """Full-horizon metrics on inputs translated by up to 10 m, rotated by up to pi, and both (paper, Table 3)."""
    count = len(windows)
    angle = rng.uniform(-np.pi, np.pi, count)
    distance = rng.uniform(0.0, ROBUSTNESS_TRANSLATION_M, count)
    direction = rng.uniform(-np.pi, np.pi, count)
    shift = np.stack([distance * np.cos(direction), distance * np.sin(direction), np.zeros(count)], axis=1)
    conditions = {
        "original": windows,
        "translated": windows.transformed(shift, np.zeros(count)),
        "rotated": windows.transformed(np.zeros((count, 3)), angle),
        "both": windows.transformed(shift, angle),
    }
    out: dict[str, Any] = {}
    for condition, moved in conditions.items():
        scores = evaluate_windows(moved, {name: forecast_windows(moved, keep, p) for name, p in predictors.items()})
        full = f"{windows.protocol.horizon_s:.1f}s"
        out[condition] = {name: s["by_activity"]["overall"][full] for name, s in scores.items()}
    return out


# --- report ---------------------------------------------------------------------------------------------


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[f"{c:.3f}" if isinstance(c, float) else str(c) for c in row] for row in rows]
    widths = [max([len(h), *(len(r[i]) for r in cells)]) for i, h in enumerate(headers)]  # a table may have no rows
    line = lambda r: "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))  # noqa: E731
    return "\n".join([line(headers), line(["-" * w for w in widths]), *(line(r) for r in cells)])


def _metric_tables(title: str, scores: dict[str, Any]) -> list[str]:
    blocks = []
    horizons = next(iter(scores.values()))["by_activity"]["overall"].keys()
    for h in horizons:
        rows = [
            [name, group, *(s["by_activity"][group][h][m] for m in METRIC_NAMES)]
            for group in ("overall", *ACTIVITIES)
            for name, s in scores.items()
            if group in s["by_activity"]
        ]
        blocks.append(f"{title}, horizon {h} (metres)\n" + _table(["predictor", "activity", *METRIC_NAMES], rows))
    return blocks


def _steps(protocol: Protocol) -> list[int]:
    every = max(1, protocol.predicted // 10)
    return list(range(every - 1, protocol.predicted, every))


def _step_table(title: str, scores: dict[str, Any], protocol: Protocol) -> str:
    steps = _steps(protocol)
    headers = ["predictor", "error", *(f"{(k + 1) / protocol.rate_hz:.1f}s" for k in steps)]
    rows = [
        [name, err, *(s["per_step"][err][k] for k in steps)]
        for err in ("tr", "pose", "global")
        for name, s in scores.items()
    ]
    return f"{title}: error per horizon step, all windows (metres)\n" + _table(headers, rows)


def _coverage_table(title: str, scores: dict[str, Any], protocol: Protocol) -> str:
    steps = _steps(protocol)
    headers = ["predictor", "region", *(f"{(k + 1) / protocol.rate_hz:.1f}s" for k in steps)]
    rows = [
        [name, f"{100 * float(q):.0f} %", *(f"{100 * s['coverage'][q][k]:.1f}%" for k in steps)]
        for name, s in scores.items()
        for q in LEVELS
    ]
    return f"{title}: share of true joints inside the predicted 50 % and 90 % regions, per horizon step\n" + _table(
        headers, rows
    )


def _ratios(scores: dict[str, Any], protocol: Protocol) -> tuple[dict[str, Any], str]:
    """Measured ratios of every predictor's errors to the baselines' (no targets, no pass/fail)."""
    overall = {name: s["by_activity"]["overall"] for name, s in scores.items()}
    out: dict[str, Any] = {}
    rows = []
    for name in overall:
        for h in overall[name]:
            cells = []
            for metric, reference in RATIOS:
                if reference in overall and reference != name:
                    ratio = overall[name][h][metric] / overall[reference][h][metric]
                    out.setdefault(name, {})[f"{metric}/{reference}@{h}"] = ratio
                    cells.append(ratio)
                else:
                    cells.append("-")
            if any(c != "-" for c in cells):
                rows.append([name, h, *cells])
    blocks = []
    if rows:
        headers = ["predictor", "horizon", *(f"{m}/{r}" for m, r in RATIOS)]
        blocks.append("ratios to the baselines (clean input)\n" + _table(headers, rows))
    if protocol.name.startswith("cmu-paper") and "uptor" in overall:
        full = f"{protocol.horizon_s:.1f}s"
        paper_rows = [[m, overall["uptor"][full][m], PAPER_CMU[m]] for m in PAPER_CMU]
        out["paper_cmu"] = {m: {"this": overall["uptor"][full][m], "paper": PAPER_CMU[m]} for m in PAPER_CMU}
        blocks.append(
            f"beside the UPTor paper's CMU results at {full} (its own split, data volume and model; "
            "po_vec grows with the joint count: compare on the same skeleton)\n"
            + _table(["metric", "uptor (this)", "paper"], paper_rows)
        )
    return out, "\n\n".join(blocks)


def _source_table(title: str, scores: dict[str, Any], windows: Windows) -> str:
    """Ratios to the baselines per data source (the pooled tables weigh sources by their windows)."""
    sources, counts = np.unique(window_sources(windows.clip_ids), return_counts=True)
    if "constant_velocity" not in scores or "zero_velocity" not in scores:
        return ""
    rows = []
    for source, count in zip(sources, counts, strict=True):
        for name, s in scores.items():
            if name in ("constant_velocity", "zero_velocity"):
                continue
            for h, m in s["by_source"][source].items():
                cv = scores["constant_velocity"]["by_source"][source][h]
                zv = scores["zero_velocity"]["by_source"][source][h]
                rows.append([source, int(count), name, h, m["ade_tr"], cv["ade_tr"], m["ade_tr"] / cv["ade_tr"],
                             m["mpjpe_pose"], zv["mpjpe_pose"], m["mpjpe_pose"] / zv["mpjpe_pose"]])  # fmt: skip
    headers = ["source", "windows", "predictor", "horizon", "ade_tr", "cv", "ratio", "mpjpe_pose", "zv", "ratio"]
    return f"{title}: per data source, ratios to constant velocity (ade_tr) and zero velocity (mpjpe_pose)\n" + _table(
        headers, rows
    )


def _degradation(clean: dict[str, Any], dropped: dict[str, Any], rate: float) -> tuple[dict[str, Any], str]:
    out: dict[str, Any] = {}
    rows = []
    for name in dropped:
        for h, metrics in dropped[name]["by_activity"]["overall"].items():
            base = clean[name]["by_activity"]["overall"][h]
            change = {m: metrics[m] / base[m] - 1.0 for m in METRIC_NAMES}
            out.setdefault(name, {})[h] = change
            rows.append([name, h, *(f"{100 * change[m]:+.1f}%" for m in METRIC_NAMES)])
    title = f"change with {100 * rate:.0f} % of observed frames dropped vs clean input"
    return out, title + "\n" + _table(["predictor", "horizon", *METRIC_NAMES], rows)


def _robustness_table(table: dict[str, Any], protocol: Protocol) -> str:
    rows = [
        [name, condition, *(m[k] for k in ("ade_tr", "fde_tr", "mpjpe_pose", "mpjpe_global", "ade_po_vec"))]
        for name in next(iter(table.values()))
        for condition, m in ((c, table[c][name]) for c in table)
    ]
    title = (
        f"robustness (paper Table 3): inputs translated by up to {ROBUSTNESS_TRANSLATION_M:.0f} m, rotated by up to "
        f"pi, both; horizon {protocol.horizon_s:.1f} s (metres)"
    )
    return (
        title
        + "\n"
        + _table(["predictor", "input", "ade_tr", "fde_tr", "mpjpe_pose", "mpjpe_global", "ade_po_vec"], rows)
    )


def _side_by_side(reports: dict[str, dict[str, Any]], protocol: Protocol) -> str:
    """The headline numbers of every evaluated split in one table."""
    rows = []
    for split, report in reports.items():
        clean = report["results"]["clean"]
        condition = next((k for k in report["results"] if k != "clean"), None)
        for name, s in clean.items():
            for h, m in s["by_activity"]["overall"].items():
                drop = "-"
                if condition is not None:
                    dropped = report["results"][condition][name]["by_activity"]["overall"][h]["ade_tr"]
                    drop = f"{100 * (dropped / m['ade_tr'] - 1.0):+.1f}%"
                cov = s["coverage"]["0.9"]
                rows.append([split, name, h, m["ade_tr"], m["mpjpe_pose"], m["mpjpe_global"],
                             f"{100 * min(cov):.0f}-{100 * max(cov):.0f}%", drop])  # fmt: skip
    headers = ["split", "predictor", "horizon", "ade_tr", "mpjpe_pose", "mpjpe_global", "90% cover", "ade_tr dropped"]
    return f"splits side by side ({protocol.name}, clean input; coverage range over steps)\n" + _table(headers, rows)


# --- the command -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Run:
    windows: Windows
    keep: np.ndarray
    forecasts: dict[str, WindowForecasts]
    scores: dict[str, Any]


def _score(windows: Windows, keep: np.ndarray, predictors: Mapping[str, Predictor]) -> _Run:
    forecasts = {name: forecast_windows(windows, keep, p) for name, p in predictors.items()}
    return _Run(windows, keep, forecasts, evaluate_windows(windows, forecasts))


def _write_predictions(path: Path, run: _Run) -> None:
    w = run.windows
    np.savez_compressed(
        path,
        observed=w.observed * run.keep[..., None, None],
        observed_valid=run.keep,
        observed_times=w.observed_times,
        future=w.future,
        future_times=w.future_times,
        joint_names=np.asarray(w.skeleton.names),
        window_clip=w.clip_ids,
        window_start_s=w.start_s,
        window_activity=w.activity,
        **{f"pred_{name}": f.keypoints for name, f in run.forecasts.items()},
        **{f"radius90_{name}": f.radius90 for name, f in run.forecasts.items()},
        **{f"radius50_{name}": f.radius50 for name, f in run.forecasts.items()},
    )


def evaluation_clips(protocol: Protocol, split: str, fold: int | None = None) -> list[PhasedClip]:
    """Test clips of a split: ``subjects`` (the subject split's test part, or fold ``fold``'s), ``trials`` (the
    trial split's test clips of people the subject split trains on: new trials of people seen in training) or
    ``stand`` (every test clip of the subject split, locomotion or not, of which only standing windows count)."""
    scheme = "subjects" if fold is None else f"fold{fold}"
    if split == "subjects":
        return protocol_clips(protocol, "test", scheme=scheme, progress=True)
    if split == "stand":
        return [
            *protocol_clips(protocol, "test", scheme=scheme, progress=True),
            *protocol_clips(protocol, "test", scheme=scheme, locomotion=False, progress=True),
        ]
    if split == "trials":
        clips = protocol_clips(protocol, "test", scheme="trials", progress=True)
        return [c for c in clips if split_of(c.clip_id, scheme) == "train"]
    raise UptorSimError(f"--split: unknown split {split!r}; expected one of {', '.join(SPLIT_CHOICES)}")


def _trained_clips(models: Mapping[str, Predictor]) -> set[str]:
    """Every clip id any of the learned predictors was trained on (from their checkpoints)."""
    return {
        clip_id
        for p in models.values()
        if isinstance(p, UPTorPredictor)
        for clip_id in p.checkpoint.meta.get("train_clips", ())
    }


def _evaluate_split(
    phased: Sequence[PhasedClip],
    protocol: Protocol,
    models: Mapping[str, Predictor],
    *,
    drop_rate: float,
    stride: int,
    seed: int,
    robustness: bool,
    standing_only: bool = False,
) -> tuple[dict[str, Any], list[str], _Run]:
    """Scores, report blocks and the main run of one set of test clips (only its standing windows if asked)."""
    windows = Windows.from_clips(phased, protocol, stride=stride)
    if standing_only:
        windows = windows.select(windows.standing())
        if not len(windows):
            raise UptorSimError(f"protocol {protocol.name!r}: no standing windows in the {len(phased)} test clips")
    rng = np.random.default_rng(seed)
    all_kept = np.ones((len(windows), protocol.observed), dtype=bool)
    clean = _score(windows, all_kept, models)
    main = _score(windows, drop_exact(rng, len(windows), protocol.observed, drop_rate), models) if drop_rate else clean
    condition = f"drop_{drop_rate:g}" if drop_rate else "clean"
    ratios, ratios_text = _ratios(clean.scores, protocol)
    counts = {a: int((windows.activity == a).sum()) for a in np.unique(windows.activity)}
    report: dict[str, Any] = {
        "clips": sorted(set(windows.clip_ids.tolist())),
        "windows": len(windows),
        "activity_windows": counts,
        "results": {"clean": clean.scores, condition: main.scores},
        "ratios": ratios,
    }
    blocks = [
        f"{len(windows)} windows from {len(report['clips'])} clips ("
        + ", ".join(f"{k} {v}" for k, v in counts.items())
        + ")",
        *_metric_tables("clean", clean.scores),
        _step_table("clean", clean.scores, protocol),
        _coverage_table("clean", clean.scores, protocol),
    ]
    if ratios_text:
        blocks.append(ratios_text)
    source_text = _source_table("clean", clean.scores, windows)
    if source_text and len(np.unique(window_sources(windows.clip_ids))) > 1:
        blocks.append(source_text)
    if drop_rate:
        blocks.extend([*_metric_tables(condition, main.scores), _coverage_table(condition, main.scores, protocol)])
        report["drop_degradation"], text = _degradation(clean.scores, main.scores, drop_rate)
        blocks.append(text)
    if robustness:
        report["robustness"] = rigid_motion_robustness(windows, models, all_kept, np.random.default_rng(seed + 1))
        blocks.append(_robustness_table(report["robustness"], protocol))
    return report, blocks, main


def run_evaluation(
    *,
    checkpoint: str | Path = "default",
    protocol: str | Protocol = "nav-2s",
    clips: Sequence[str | Path] | None = None,
    predictors: str = "uptor,constant_velocity,zero_velocity",
    drop_rate: float = 0.0,
    stride: int = 1,
    seed: int = 0,
    robustness: bool = True,
    threads: int = 1,
    out_dir: str | Path | None = None,
    split: str = "all",
    fold: int | None = None,
) -> str:
    """``uptor-sim evaluate``: score the predictors on the subject split, the trial split and the standing windows
    of the subject split's test clips (``split``: one of ``SPLIT_CHOICES``), or on given files; write
    ``metrics.json`` and ``predictions.npz``, return the report.

    Clips any learned predictor trained on are left out (and counted), so no number reads training data.
    The first split evaluated fills the top level of ``metrics.json`` and ``predictions.npz``; every split is
    under ``splits`` (and ``predictions_<split>.npz``)."""
    import torch

    torch.set_num_threads(threads)
    protocol = get_protocol(protocol)
    if not 0.0 <= drop_rate < 1.0:
        raise UptorSimError(f"--drop-rate must be in [0, 1), got {drop_rate}")
    models = build_predictors(predictors, checkpoint, protocol)
    trained = _trained_clips(models)
    if clips:
        sets = {"files": load_phased(clips, protocol)}
    else:
        if split not in SPLIT_CHOICES:
            raise UptorSimError(f"--split: unknown split {split!r}; expected one of {', '.join(SPLIT_CHOICES)}")
        sets = {name: evaluation_clips(protocol, name, fold) for name in SPLIT_CHOICES[split]}
    reports: dict[str, dict[str, Any]] = {}
    blocks: list[str] = []
    first_run: _Run | None = None
    for name, phased in sets.items():
        unseen = [c for c in phased if c.clip_id not in trained]
        report, text, run = _evaluate_split(
            unseen,
            protocol,
            models,
            drop_rate=drop_rate,
            stride=stride,
            seed=seed,
            robustness=robustness and not reports,
            standing_only=name == "stand",
        )
        report["excluded_trained_clips"] = len(phased) - len(unseen)
        reports[name] = report
        first_run = first_run or run
        excluded = (
            f"; {report['excluded_trained_clips']} clips left out (trained on)" if len(unseen) < len(phased) else ""
        )
        blocks.append(f"== split {name}: protocol {protocol.name}, frames dropped {100 * drop_rate:.0f} %{excluded}")
        blocks.extend(text)
        if out_dir is not None and len(reports) > 1:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            _write_predictions(Path(out_dir) / f"predictions_{name}.npz", run)
    if len(reports) > 1:
        blocks.append(_side_by_side(reports, protocol))
    primary = next(iter(reports.values()))
    summary = {
        "protocol": protocol.to_dict(),
        "checkpoint": str(checkpoint),
        "data": [str(c) for c in clips]
        if clips
        else f"test clips, split {split}" + ("" if fold is None else f", fold {fold}"),
        "drop_rate": drop_rate,
        "seed": seed,
        **primary,
        "splits": reports,
    }
    if "uptor" in models:
        summary["checkpoint_meta"] = _checkpoint_summary(models["uptor"])
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(summary, indent=1) + "\n")
        _write_predictions(out / "predictions.npz", first_run)
        blocks.append(f"wrote {out / 'metrics.json'} and {out / 'predictions.npz'}")
    return "\n\n".join(blocks)


def _checkpoint_summary(predictor: Predictor) -> dict[str, Any]:
    if not isinstance(predictor, UPTorPredictor):
        return {}
    ckpt = predictor.checkpoint
    meta = ckpt.meta
    return {
        "path": str(ckpt.path),
        "config": ckpt.config.to_dict(),
        "motion_transform": ckpt.motion_transform,
        "commit": meta.get("commit"),
        "epoch": meta.get("epoch"),
        "settings": meta.get("settings"),
        "train_clips": len(meta.get("train_clips", ())),
    }


def fit_baseline_spread(
    windows: Windows, levels: Sequence[float] = (0.5, 0.9)
) -> dict[str, dict[float, tuple[float, float, float]]]:
    """Parabolas ``a + b * lead_s + c * lead_s ** 2`` (least squares) through the per-step quantiles of each
    baseline's joint errors on ``windows`` (clean input): the source of ``baselines.BASELINE_SPREAD_M``."""
    keep = np.ones((len(windows), windows.protocol.observed), dtype=bool)
    lead_s = (np.arange(windows.protocol.predicted) + 1) / windows.protocol.rate_hz
    out: dict[str, dict[float, tuple[float, float, float]]] = {}
    for name, predictor in (("constant_velocity", ConstantVelocityPredictor(windows.protocol.rate_hz)),
                            ("zero_velocity", ZeroVelocityPredictor(windows.protocol.rate_hz))):  # fmt: skip
        error = np.linalg.norm(forecast_windows(windows, keep, predictor).keypoints - windows.future, axis=-1)
        per_step = error.transpose(1, 0, 2).reshape(error.shape[1], -1)
        out[name] = {}
        for level in levels:
            c2, c1, c0 = np.polyfit(lead_s, np.quantile(per_step, level, axis=1), 2)
            out[name][level] = (round(float(c0), 3), round(float(c1), 3), round(float(c2), 3))
    return out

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
from uptor_sim.forecast.dataset import Windows, drop_exact, load_phased, protocol_clips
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

__all__ = [
    "ACTIVITIES",
    "TARGETS",
    "build_predictors",
    "evaluate_windows",
    "forecast_windows",
    "rigid_motion_robustness",
    "run_evaluation",
]

ACTIVITIES = ("walk", "run", "turn")
# Issue 3's targets: (predictor metric, reference predictor, ratio at most).
TARGETS = (("ade_tr", "constant_velocity", 0.75), ("mpjpe_pose", "zero_velocity", 0.70))
PAPER_CMU = {"ade_po_vec": 0.45, "fde_po_vec": 0.71, "ade_tr": 0.07, "fde_tr": 0.14}  # UPTor paper, CMU, 1 s
MAX_DROP_DEGRADATION = 0.15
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


def forecast_windows(windows: Windows, keep: np.ndarray, predictor: Predictor, *, batch_size: int = 512) -> np.ndarray:
    """``[W, T_out, J, 3]`` forecasts of every window from its observed frames where ``keep [W, T_in]``."""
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
        parts.append(forecast.keypoints)
    return np.concatenate(parts)


def _horizons(protocol: Protocol) -> dict[str, int]:
    """Reported horizons: 1 s and 2 s where the protocol reaches them, and always its full horizon."""
    steps = {f"{h:.1f}s": protocol.steps_for(h) for h in (1.0, 2.0) if h <= protocol.horizon_s + 1e-9}
    steps.setdefault(f"{protocol.horizon_s:.1f}s", protocol.predicted)
    return steps


def evaluate_windows(windows: Windows, predictions: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Every metric per predictor, overall and per activity, at each reported horizon, plus per-step curves."""
    root = windows.skeleton.root
    horizons = _horizons(windows.protocol)
    groups = {"overall": np.ones(len(windows), dtype=bool)}
    groups.update({a: windows.activity == a for a in ACTIVITIES})
    out: dict[str, Any] = {}
    for name, pred in predictions.items():
        errors = step_errors(pred, windows.future, root=root)
        per_window = {h: summarise_steps(errors, steps) for h, steps in horizons.items()}
        by_group = {}
        for group, mask in groups.items():
            if not mask.any():
                continue
            by_group[group] = {h: {m: float(v[m][mask].mean()) for m in METRIC_NAMES} for h, v in per_window.items()}
        out[name] = {
            "by_activity": by_group,
            "per_step": {e: errors[e].mean(axis=0).tolist() for e in STEP_ERRORS},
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
        predictions = {name: forecast_windows(moved, keep, p) for name, p in predictors.items()}
        scores = evaluate_windows(moved, predictions)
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


def _step_table(title: str, scores: dict[str, Any], protocol: Protocol) -> str:
    every = max(1, protocol.predicted // 10)
    steps = list(range(every - 1, protocol.predicted, every))
    headers = ["predictor", "error", *(f"{(k + 1) / protocol.rate_hz:.1f}s" for k in steps)]
    rows = [
        [name, err, *(s["per_step"][err][k] for k in steps)]
        for err in ("tr", "pose", "global")
        for name, s in scores.items()
    ]
    return f"{title}: error per horizon step, all windows (metres)\n" + _table(headers, rows)


def _targets(scores: dict[str, Any], protocol: Protocol) -> tuple[dict[str, Any], str]:
    if "uptor" not in scores:
        return {}, ""
    out: dict[str, Any] = {}
    rows = []
    overall = {name: s["by_activity"]["overall"] for name, s in scores.items()}
    for h in overall["uptor"]:
        for metric, reference, limit in TARGETS:
            if reference not in overall:
                continue
            ratio = overall["uptor"][h][metric] / overall[reference][h][metric]
            out[f"{metric}_vs_{reference}@{h}"] = {"ratio": ratio, "target": limit, "met": ratio <= limit}
            rows.append([f"{metric} / {reference}", h, ratio, f"<= {limit}", "yes" if ratio <= limit else "NO"])
    if protocol.name == "cmu-paper":
        full = f"{protocol.horizon_s:.1f}s"
        for metric, paper in PAPER_CMU.items():
            value = overall["uptor"][full][metric]
            out[f"{metric}_vs_paper@{full}"] = {"value": value, "paper": paper, "met": value <= paper}
            rows.append([f"{metric} vs paper", full, value, f"<= {paper}", "yes" if value <= paper else "NO"])
    if not rows:  # no baseline to compare with
        return out, ""
    return out, "targets (uptor, clean input)\n" + _table(["ratio", "horizon", "value", "target", "met"], rows)


def _degradation(clean: dict[str, Any], dropped: dict[str, Any], rate: float) -> tuple[dict[str, Any], str]:
    out: dict[str, Any] = {}
    rows = []
    for name in dropped:
        for h, metrics in dropped[name]["by_activity"]["overall"].items():
            base = clean[name]["by_activity"]["overall"][h]
            change = {m: metrics[m] / base[m] - 1.0 for m in METRIC_NAMES}
            out.setdefault(name, {})[h] = change
            rows.append([name, h, *(f"{100 * change[m]:+.1f}%" for m in METRIC_NAMES)])
    limit = f"{100 * MAX_DROP_DEGRADATION:.0f} %"
    title = f"change with {100 * rate:.0f} % of observed frames dropped vs clean input (uptor target: at most {limit})"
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


# --- the command -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Run:
    windows: Windows
    keep: np.ndarray
    predictions: dict[str, np.ndarray]
    scores: dict[str, Any]


def _score(windows: Windows, keep: np.ndarray, predictors: Mapping[str, Predictor]) -> _Run:
    predictions = {name: forecast_windows(windows, keep, p) for name, p in predictors.items()}
    return _Run(windows, keep, predictions, evaluate_windows(windows, predictions))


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
        **{f"pred_{name}": p for name, p in run.predictions.items()},
    )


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
) -> str:
    """``uptor-sim evaluate``: score the predictors, write ``metrics.json``/``predictions.npz``, return the report."""
    import torch

    torch.set_num_threads(threads)
    protocol = get_protocol(protocol)
    if not 0.0 <= drop_rate < 1.0:
        raise UptorSimError(f"--drop-rate must be in [0, 1), got {drop_rate}")
    phased = load_phased(clips, protocol) if clips else protocol_clips(protocol, "test", progress=True)
    windows = Windows.from_clips(phased, protocol, stride=stride)
    models = build_predictors(predictors, checkpoint, protocol)
    rng = np.random.default_rng(seed)
    all_kept = np.ones((len(windows), protocol.observed), dtype=bool)
    clean = _score(windows, all_kept, models)
    main = _score(windows, drop_exact(rng, len(windows), protocol.observed, drop_rate), models) if drop_rate else clean
    condition = f"drop_{drop_rate:g}" if drop_rate else "clean"
    targets, targets_text = _targets(clean.scores, protocol)
    counts = {a: int((windows.activity == a).sum()) for a in np.unique(windows.activity)}
    report = {
        "protocol": protocol.to_dict(),
        "checkpoint": str(checkpoint),
        "data": [str(c) for c in clips] if clips else "test split",
        "clips": sorted(set(windows.clip_ids.tolist())),
        "windows": len(windows),
        "activity_windows": counts,
        "drop_rate": drop_rate,
        "seed": seed,
        "results": {"clean": clean.scores, condition: main.scores},
        "targets": targets,
    }
    if "uptor" in models:
        report["checkpoint_meta"] = _checkpoint_summary(models["uptor"])
    header = (
        f"protocol {protocol.name}: {len(windows)} windows from {len(report['clips'])} clips "
        f"({', '.join(f'{k} {v}' for k, v in counts.items())}); input frames dropped: {100 * drop_rate:.0f} %"
    )
    blocks = [header, *_metric_tables("clean", clean.scores), _step_table("clean", clean.scores, protocol)]
    if targets_text:
        blocks.append(targets_text)
    if drop_rate:
        blocks.extend([*_metric_tables(condition, main.scores), _step_table(condition, main.scores, protocol)])
        report["drop_degradation"], text = _degradation(clean.scores, main.scores, drop_rate)
        blocks.append(text)
    if robustness:
        report["robustness"] = rigid_motion_robustness(windows, models, all_kept, np.random.default_rng(seed + 1))
        blocks.append(_robustness_table(report["robustness"], protocol))
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(report, indent=1) + "\n")
        _write_predictions(out / "predictions.npz", main)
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
    }

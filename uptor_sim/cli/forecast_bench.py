"""``uptor-sim bench forecast``: UPTor forward and end-to-end latency, parameter counts and training throughput."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uptor_sim.cli.args import non_negative_float, non_negative_int, output_folder, positive_int

CONFIGS = ("paper", "compact")
SHAPES = {"nav-2s": (10, 20), "cmu-paper": (5, 10)}  # protocol: (observed frames, predicted frames)
BATCHES = (1, 8, 32)
TRAIN_BATCH = 64
DT_S = 0.1
ROUNDS = 4  # latency rounds per case, alternating the configurations


def register(commands: Any, bench: Any) -> None:
    parser = bench.add_parser("forecast", help="UPTor latency (paper and compact), parameters, training windows/s")
    parser.add_argument("--out", type=output_folder, default=Path("runs/bench"), help="folder for bench_forecast.json")
    parser.add_argument("--threads", type=positive_int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--seconds", type=non_negative_float, default=2.0, help="seconds per case and model")
    parser.add_argument("--min-runs", type=positive_int, default=20, help="fewest timed runs per case (default 20)")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.set_defaults(func=_bench)


def _timed(fn: Callable[[], object], seconds: float, min_runs: int, warmup: int) -> list[float]:
    """Wall-clock durations (ms) of ``fn`` after ``warmup`` calls, for ``seconds`` and at least ``min_runs`` runs."""
    for _ in range(warmup):
        fn()
    durations: list[float] = []
    deadline = time.perf_counter() + seconds
    while len(durations) < min_runs or time.perf_counter() < deadline:
        start = time.perf_counter()
        fn()
        durations.append((time.perf_counter() - start) * 1e3)
    return durations


def _inputs(batch: int, steps_in: int, steps_out: int, generator: Any) -> tuple[Any, ...]:
    """Random canonical-frame inputs at the protocols' 10 Hz: observed, valid, obs_times_s, future_times_s."""
    import torch

    observed = torch.randn(batch, steps_in, 17, 3, generator=generator) * 0.5
    valid = torch.ones(batch, steps_in, dtype=torch.bool)
    obs_times = ((torch.arange(steps_in) - (steps_in - 1)) * DT_S).expand(batch, -1).contiguous()
    future_times = (torch.arange(1, steps_out + 1) * DT_S).expand(batch, -1).contiguous()
    return observed, valid, obs_times, future_times


def _latency(
    models: dict[str, Any], batch: int, shape: tuple[int, int], args: argparse.Namespace, generator: Any
) -> dict[str, dict]:
    """Forward latency of every model on the same inputs, measured in alternating rounds so load drifts cancel."""
    import torch

    inputs = _inputs(batch, *shape, generator)
    runs: dict[str, list[float]] = {name: [] for name in models}
    with torch.inference_mode():
        for round_ in range(ROUNDS):
            for name, model in models.items():
                runs[name] += _timed(
                    lambda model=model: model(*inputs), args.seconds / ROUNDS, -(-args.min_runs // ROUNDS),
                    warmup=10 if round_ == 0 else 2,
                )  # fmt: skip
    return {name: _summary(durations) for name, durations in runs.items()}


def _summary(durations: list[float]) -> dict[str, float]:
    """Median, 10th and 90th percentile and minimum of durations in ms, and their count."""
    ordered = sorted(durations)
    return {
        "median_ms": statistics.median(ordered),
        "p10_ms": ordered[len(ordered) // 10],
        "p90_ms": ordered[(9 * len(ordered)) // 10],
        "min_ms": ordered[0],
        "runs": len(ordered),
    }


def _training(model: Any, shape: tuple[int, int], args: argparse.Namespace, generator: Any) -> dict:
    """Forward, backward and AdamW step on random batches of ``TRAIN_BATCH`` windows."""
    import torch

    from uptor_sim.forecast.uptor import l2_loss

    observed, valid, obs_times, future_times = _inputs(TRAIN_BATCH, *shape, generator)
    target = torch.randn(TRAIN_BATCH, shape[1], 17, 3, generator=generator)
    optimiser = torch.optim.AdamW(model.parameters(), lr=1e-4)
    model.train()

    def step() -> None:
        loss = l2_loss(model(observed, valid, obs_times, future_times), target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()

    runs = _timed(step, args.seconds, min_runs=5, warmup=2)
    model.eval()
    step_ms = statistics.median(runs)
    return {"batch": TRAIN_BATCH, "step_ms": step_ms, "windows_per_s": TRAIN_BATCH / step_ms * 1e3, "steps": len(runs)}


def _walker_history(skeleton: Any) -> Any:
    """One person walking at 1.3 m/s for 1 s at 10 Hz: the input of an end-to-end prediction."""
    import numpy as np

    from uptor_sim.forecast.predictor import History

    rng = np.random.default_rng(0)
    pose = rng.normal(0.0, 0.3, (skeleton.num_joints, 3)) + np.array([0.0, 0.0, 1.0])
    times = np.arange(10) * DT_S
    keypoints = pose[None, None] + (times[:, None, None] * np.array([1.3, 0.0, 0.0]))[None]
    return History(keypoints.astype(np.float32), times[None], np.ones((1, 10), bool), skeleton)


def _end_to_end(args: argparse.Namespace, generator: Any) -> dict[str, Any]:
    """``load_predictor("default").predict(history)`` at batch 1, preprocessing included, against a forward pass
    of a paper-size ``torch.nn.Transformer`` (d 544, 3 + 3 layers, ff 2048), in alternating rounds."""
    import torch

    from uptor_sim.forecast.predictor import load_predictor

    predictor = load_predictor("default")
    history = _walker_history(predictor.skeleton)
    horizon_s = predictor.protocol.horizon_s
    torch.manual_seed(args.seed)
    reference = torch.nn.Transformer(
        d_model=544, nhead=8, num_encoder_layers=3, num_decoder_layers=3, dim_feedforward=2048, batch_first=True
    ).eval()
    source = torch.randn(1, predictor.protocol.observed, 544, generator=generator)
    target = torch.randn(1, predictor.protocol.predicted, 544, generator=generator)
    cases = {
        "predict_default_batch1": lambda: predictor.predict(history, horizon_s),
        "torch_transformer_paper_size": lambda: reference(source, target),
    }
    runs: dict[str, list[float]] = {name: [] for name in cases}
    with torch.inference_mode():
        for round_ in range(ROUNDS):
            for name, fn in cases.items():
                runs[name] += _timed(
                    fn, args.seconds / ROUNDS, -(-args.min_runs // ROUNDS), warmup=10 if round_ == 0 else 2
                )
    summary = {name: _summary(durations) for name, durations in runs.items()}
    ratio = summary["predict_default_batch1"]["median_ms"] / summary["torch_transformer_paper_size"]["median_ms"]
    return {**summary, "ratio": ratio, "checkpoint": str(predictor.checkpoint.path)}


def _bench(args: argparse.Namespace) -> int:
    import torch

    from uptor_sim.forecast.uptor import UPTor, UPTorConfig
    from uptor_sim.skeletons import get_skeleton

    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    generator = torch.Generator().manual_seed(args.seed)
    load_before = os.getloadavg()
    skeleton = get_skeleton("nav17")
    models = {}
    for name in CONFIGS:
        torch.manual_seed(args.seed)
        models[name] = UPTor(UPTorConfig.named(name), skeleton).eval()
    try:
        latency = [
            {"config": name, "protocol": protocol, "T_in": shape[0], "T_out": shape[1], "batch": batch, **summary}
            for protocol, shape in SHAPES.items()
            for batch in BATCHES
            for name, summary in _latency(models, batch, shape, args, generator).items()
        ]
        training = {name: _training(models[name], SHAPES["nav-2s"], args, generator) for name in CONFIGS}
        end_to_end = _end_to_end(args, generator)
    finally:
        torch.set_num_threads(threads)
    median = {(r["config"], r["protocol"], r["batch"]): r["median_ms"] for r in latency}
    ratios = {
        f"{protocol}/batch{batch}": median["compact", protocol, batch] / median["paper", protocol, batch]
        for protocol in SHAPES
        for batch in BATCHES
    }
    compact_ms = median["compact", "nav-2s", 1]
    result = {
        "threads": args.threads,
        "torch": torch.__version__,
        "cpu_count": os.cpu_count(),
        "load_average_1_5_15_min": {"before": load_before, "after": os.getloadavg()},
        "configs": {
            name: {"config": m.config.to_dict(), "width": m.width, "parameters": m.count_parameters()}
            for name, m in models.items()
        },
        "latency": latency,
        "end_to_end": end_to_end,
        "training": training,
        "ratio_compact_over_paper": ratios,
        "compact_nav2s_batch1_ms": compact_ms,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_forecast.json"
    path.write_text(json.dumps(result, indent=1))
    print(_report(result))
    print(f"wrote {path}")
    return 0


def _report(result: dict) -> str:
    """The latency table, parameter counts, training throughput and the targets, as plain text."""
    lines = [f"UPTor forward latency, median ms at {result['threads']} CPU threads (p10-p90 in brackets)"]
    columns = "  ".join(f"{name:>22}" for name in CONFIGS)
    header = f"{'protocol':<10} {'batch':>5}  {columns}  {'compact/paper':>13}"
    lines += [header, "-" * len(header)]
    rows: dict[tuple[str, int], dict[str, dict]] = {}
    for r in result["latency"]:
        rows.setdefault((r["protocol"], r["batch"]), {})[r["config"]] = r
    for (protocol, batch), by_config in rows.items():
        cells = [f"{c['median_ms']:8.2f} ({c['p10_ms']:.2f}-{c['p90_ms']:.2f})" for c in by_config.values()]
        ratio = result["ratio_compact_over_paper"][f"{protocol}/batch{batch}"]
        lines.append(f"{protocol:<10} {batch:>5}  " + "  ".join(f"{c:>22}" for c in cells) + f"  {ratio:13.3f}")
    lines.append("")
    lines.append(f"{'config':<8} {'width':>5} {'total params':>13} {'transformer':>12} {'train windows/s':>16}")
    for name, info in result["configs"].items():
        p, train = info["parameters"], result["training"][name]
        lines.append(
            f"{name:<8} {info['width']:>5} {p['total']:>13,} {p['transformer']:>12,} {train['windows_per_s']:>16.1f}"
        )
    load = result["load_average_1_5_15_min"]["before"][0]
    lines.append("")
    lines.append(
        f"nav-2s, batch 1: compact {result['compact_nav2s_batch1_ms']:.2f} ms, compact/paper "
        f"{result['ratio_compact_over_paper']['nav-2s/batch1']:.3f} (1-min load average {load:.2f})"
    )
    e2e = result["end_to_end"]
    predict, reference = e2e["predict_default_batch1"], e2e["torch_transformer_paper_size"]
    lines.append(
        f"end to end: load_predictor('default').predict(history), 1 person, {predict['median_ms']:.2f} ms median "
        f"({predict['p10_ms']:.2f}-{predict['p90_ms']:.2f}); torch.nn.Transformer d 544, 3+3 layers, ff 2048: "
        f"{reference['median_ms']:.2f} ms ({reference['p10_ms']:.2f}-{reference['p90_ms']:.2f}); "
        f"ratio {e2e['ratio']:.3f}"
    )
    return "\n".join(lines)

"""``uptor-sim train`` and ``uptor-sim evaluate``: fit UPTor on a protocol, and score predictors on its test windows."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from uptor_sim.cli.args import (
    file_with_suffix,
    fraction,
    non_negative_float,
    non_negative_int,
    output_folder,
    positive_float,
    positive_int,
)

PREDICTOR_HELP = (
    "comma-separated predictors: uptor (the --checkpoint), uptor_interp (the same checkpoint, gaps interpolated, "
    "mask all-valid), constant_velocity, zero_velocity, and NAME=CHECKPOINT for any other model, e.g. "
    "uptor_nograph=runs/nograph/best.pt,uptor_notransform=runs/notransform/best.pt"
)


def register(commands: Any, bench: Any) -> None:
    train = commands.add_parser("train", help="train UPTor on a forecasting protocol")
    train.add_argument("--protocol", default="nav-2s", help="cmu-paper, nav-2s or darko (default nav-2s)")
    train.add_argument("--data", default=None, help="comma-separated sources (default: the protocol's)")
    train.add_argument("--config", default="compact", help="model configuration: compact or paper")
    train.add_argument("--joint-dim", type=positive_int, default=None, help="override the configuration's joint_dim")
    train.add_argument("--out", type=output_folder, required=True, help="folder for best.pt, last.pt and log.jsonl")
    train.add_argument("--epochs", type=positive_int, default=40)
    train.add_argument("--batch-size", type=positive_int, default=64)
    train.add_argument("--lr", type=positive_float, default=1e-3)
    train.add_argument("--drop-max", type=fraction, default=0.5, help="largest fraction of observed frames dropped")
    train.add_argument("--seed", type=non_negative_int, default=0)
    train.add_argument("--time-budget-min", type=positive_float, default=None, help="stop (and save) after N minutes")
    train.add_argument("--no-transform", action="store_true", help="ablation: no motion transformation")
    train.add_argument("--no-graph", action="store_true", help="ablation: linear joint embedding, no graph network")
    train.add_argument("--stride", type=positive_int, default=1, help="frames between training windows")
    train.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads")
    train.add_argument(
        "--nproc",
        type=positive_int,
        default=1,
        help="data-parallel processes (DistributedDataParallel; --batch-size is the global batch; also under "
        "torchrun, see docs/scaling.md)",
    )
    train.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    train.add_argument("--resume", action="store_true", help="continue from --out/last.pt")
    train.add_argument("--max-steps-per-epoch", type=positive_int, default=None, help=argparse.SUPPRESS)
    train.add_argument("--fold", type=int, choices=range(5), default=None, help="train on cross-validation fold K")
    train.add_argument(
        "--sensors",
        default="all",
        help="sensor presets (comma-separated, 'all' or 'none') that training windows pass through (default all)",
    )
    train.add_argument("--sensor-share", type=fraction, default=0.5, help="share of windows seen through a sensor")
    train.add_argument("--still-share", type=fraction, default=0.05, help="share of windows with a standing person")
    train.add_argument("--spread-weight", type=non_negative_float, default=0.1, help="weight of the spread loss")
    train.add_argument("--no-motion-augment", action="store_true", help="no speed/time warping, stops, body size")
    train.set_defaults(func=_train)

    evaluate = commands.add_parser("evaluate", help="score predictors on a protocol's test windows")
    evaluate.add_argument("--checkpoint", default="default", help="checkpoint path or 'default' (the shipped one)")
    evaluate.add_argument("--protocol", default="nav-2s")
    evaluate.add_argument("--clips", type=Path, nargs="+", default=None, help="evaluate on these files instead")
    evaluate.add_argument("--predictors", default="uptor,constant_velocity,zero_velocity", help=PREDICTOR_HELP)
    evaluate.add_argument("--drop-rate", type=fraction, default=0.0, help="fraction of observed frames dropped")
    evaluate.add_argument("--stride", type=positive_int, default=1, help="frames between test windows")
    evaluate.add_argument("--seed", type=non_negative_int, default=0)
    evaluate.add_argument("--no-robustness", action="store_true", help="skip the translation/rotation table")
    evaluate.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads")
    evaluate.add_argument("--out", type=output_folder, default=None, help="write metrics.json and predictions.npz here")
    evaluate.add_argument(
        "--rerun",
        type=file_with_suffix(".rrd"),
        default=None,
        help="record observed, true and predicted skeletons of some test windows to this .rrd",
    )
    evaluate.add_argument("--rerun-windows", type=positive_int, default=8, help="windows, evenly spaced (default 8)")
    evaluate.add_argument(
        "--split",
        choices=("subjects", "trials", "stand", "both", "all"),
        default="all",
        help="test windows: new people (subjects), new trials of training people (trials), standing people of the "
        "subject split (stand), subjects and trials (both) or all three (default)",
    )
    evaluate.add_argument("--fold", type=int, choices=range(5), default=None, help="evaluate on fold K's test part")
    evaluate.set_defaults(func=_evaluate)


def _train(args: argparse.Namespace) -> int:
    from uptor_sim.bench.train_sweep import sensor_presets
    from uptor_sim.forecast.distributed import launch_env, train_parallel
    from uptor_sim.forecast.protocols import get_protocol
    from uptor_sim.forecast.train import TrainSettings

    protocol = get_protocol(args.protocol)
    sources = tuple(s.strip() for s in args.data.split(",")) if args.data else protocol.sources
    settings = TrainSettings(
        protocol=protocol.name,
        sources=sources,
        config=args.config,
        joint_dim=args.joint_dim,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        drop_max=args.drop_max,
        seed=args.seed,
        time_budget_min=args.time_budget_min,
        motion_transform=not args.no_transform,
        use_graph=not args.no_graph,
        stride=args.stride,
        max_steps_per_epoch=args.max_steps_per_epoch,
        threads=args.threads,
        device=args.device,
        scheme="subjects" if args.fold is None else f"fold{args.fold}",
        sensors=sensor_presets(args.sensors),
        sensor_share=args.sensor_share,
        still_share=args.still_share,
        spread_weight=args.spread_weight,
        augment_motion=not args.no_motion_augment,
    )
    result = train_parallel(settings, args.out, nproc=args.nproc, resume=args.resume)
    if (launch_env() or (0, 1))[0] != 0:
        return 0  # under torchrun, rank 0 reports
    best = min(result.log, key=lambda r: r["val_score"]) if result.log else {}
    print(f"best: {result.best_path} (epoch {best.get('epoch')}, val score {best.get('val_score', float('nan')):.4f})")
    print(f"last: {result.last_path}" + ("  (stopped by the time budget)" if result.stopped_early else ""))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from uptor_sim.forecast.evaluate import run_evaluation

    if args.rerun is not None and args.out is None:
        args.out = args.rerun.with_suffix("")  # the recording reads the predictions written here
    report = run_evaluation(
        checkpoint=args.checkpoint,
        protocol=args.protocol,
        clips=args.clips,
        predictors=args.predictors,
        drop_rate=args.drop_rate,
        stride=args.stride,
        seed=args.seed,
        robustness=not args.no_robustness,
        threads=args.threads,
        out_dir=args.out,
        split=args.split,
        fold=args.fold,
    )
    print(report)
    if args.rerun is not None:
        _record_windows(args.rerun, args.out / "predictions.npz", args.rerun_windows)
    return 0


def _record_windows(rrd_path: Path, predictions_path: Path, count: int) -> None:
    """Record ``count`` evenly spaced test windows of an evaluation to a rerun file."""
    import numpy as np

    from uptor_sim.viz.rerun import record_forecast_windows

    with np.load(predictions_path) as predictions:
        num_windows = predictions["future"].shape[0]
    windows = np.unique(np.linspace(0, num_windows - 1, min(count, num_windows)).round().astype(int))
    record_forecast_windows(rrd_path, predictions_path, windows.tolist())
    print(f"wrote {rrd_path} ({len(windows)} windows of {num_windows})")

"""``uptor-sim sweep train CONFIG.yaml``: training runs (seeds, configurations) as tasks, locally or on Ray.

The sweep lives in :mod:`uptor_sim.bench.train_sweep`; this module parses, checks and prints.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import Any

from uptor_sim.cli.args import non_negative_float, output_folder, positive_float, positive_int
from uptor_sim.errors import ConfigError


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    sweep = commands.add_parser("sweep", help="sweeps of training runs, locally or on a Ray cluster")
    kinds = sweep.add_subparsers(dest="sweep", required=True, metavar="SWEEP")
    parser = kinds.add_parser("train", help="every run of a sweep file (base settings x grid), one task each")
    parser.add_argument("config", type=Path, help="sweep file: base (training settings) and grid (lists of values)")
    parser.add_argument("--out", type=output_folder, required=True, help="folder for results.jsonl and runs/NAME/")
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="local processes or Ray tasks")
    parser.add_argument("--address", default=None, help="with --backend ray: the Ray cluster (default a local Ray)")
    parser.add_argument("--workers", type=positive_int, default=1, help="runs at once (default 1)")
    parser.add_argument(
        "--cpus-per-run", type=positive_float, default=1.0, help="with --backend ray: CPUs each run takes (default 1)"
    )
    parser.add_argument(
        "--gpus-per-run", type=non_negative_float, default=0.0, help="with --backend ray: GPUs each run takes"
    )
    parser.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    parser.set_defaults(func=_train_sweep)


def _backend(args: argparse.Namespace) -> Any:
    """The Ray backend running training runs, or None (local processes)."""
    if args.backend == "local":
        if args.address is not None:
            raise ConfigError("--address: only with --backend ray")
        return None
    from uptor_sim.bench.ray_backend import RayBackend
    from uptor_sim.bench.train_sweep import run_training

    return RayBackend(
        args.workers, address=args.address, runner=run_training, num_cpus=args.cpus_per_run, num_gpus=args.gpus_per_run
    )


def _command(args: argparse.Namespace) -> str:
    """The command that continues this sweep."""
    parts = ["uptor-sim", "sweep", "train", str(args.config), "--out", str(args.out), "--workers", str(args.workers)]
    if args.backend != "local":
        parts += ["--backend", args.backend, *(["--address", args.address] if args.address else [])]
        parts += ["--cpus-per-run", f"{args.cpus_per_run:g}", "--gpus-per-run", f"{args.gpus_per_run:g}"]
    return shlex.join([*parts, "--resume"])


def _train_sweep(args: argparse.Namespace) -> int:
    from uptor_sim.bench.records import write_atomic
    from uptor_sim.bench.sweep import SweepInterrupted
    from uptor_sim.bench.train_sweep import load_train_sweep, run_train_sweep

    runs = load_train_sweep(args.config, args.out)
    print(f"training sweep {args.config}: {len(runs)} runs on {args.workers} {args.backend} workers, into {args.out}")
    backend = _backend(args)
    start = time.perf_counter()
    try:
        outcomes = run_train_sweep(
            runs, args.out, backend=backend, workers=args.workers, resume=args.resume, progress=_progress
        )
    except SweepInterrupted as stop:
        print(f"uptor-sim: {stop}\nresume with: {_command(args)}", file=sys.stderr)
        return 128 + signal.Signals[stop.signal_name].value
    wall_s = time.perf_counter() - start
    rows = [outcome.to_dict() for outcome in outcomes]
    write_atomic(args.out / "results.json", json.dumps({"wall_s": round(wall_s, 1), "runs": rows}, indent=1))
    print(f"\n{len(runs)} runs in {wall_s:.0f} s\n\n| run | epochs | best epoch | best val score | last train loss |")
    print("|---|---|---|---|---|")
    for row in sorted(rows, key=lambda r: r["best_val_score"]):
        print(
            f"| {row['name']} | {row['epochs']} | {row['best_epoch']} | {row['best_val_score']:.4f} "
            f"| {row['last_train_loss']:.4f} |"
        )
    print(f"\nwrote {args.out / 'results.jsonl'}, results.json; checkpoints in {args.out / 'runs'}")
    return 0


def _progress(done: int, total: int) -> None:
    print(f"runs finished: {done}/{total}", flush=True)

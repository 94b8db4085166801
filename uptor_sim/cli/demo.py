"""``uptor-sim demo``: the README's main command, a short tour of what the testbed does on real data."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

from uptor_sim.errors import DataNotFoundError


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("demo", help="a short tour on real data: clips, forecasts, a simulated scene")
    parser.add_argument("--out", type=Path, default=Path("runs/demo"), help="folder for the demo's outputs")
    parser.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from uptor_sim.motion.sources import FETCH_HINT, catalog, data_root

    try:
        root = data_root()
    except DataNotFoundError as exc:
        print(f"uptor-sim demo needs motion data: {exc}\nSet UPTOR_SIM_DATA to the data folder, or run `{FETCH_HINT}`.")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, object] = {"data_root": str(root)}
    summary["data"] = _data_stage(catalog)
    (args.out / "demo.json").write_text(json.dumps(summary, indent=2))
    print(f"\nwrote {args.out / 'demo.json'}")
    return 0


def _data_stage(catalog: Callable[..., list]) -> dict[str, object]:
    """Load one clip of each kind, print what the data layer sees in them."""
    from uptor_sim.cli.data import clip_summary
    from uptor_sim.motion.io import load_clip

    entries = catalog("all", locomotion_only=True)
    print(f"== data: {len(entries)} locomotion clips in the catalog")
    counts: dict[str, int] = {}
    for entry in entries:
        key = f"{entry.source}/{entry.activity}/{entry.split}"
        counts[key] = counts.get(key, 0) + 1
    for key in sorted(counts):
        print(f"   {key:<28} {counts[key]:>4}")
    picks = [next(e for e in entries if e.source == "cmu" and e.activity == a) for a in ("walk", "run")]
    picks += [next(e for e in entries if e.source == "bandai" and e.activity == "walk")]
    rows = []
    for entry in picks:
        start = time.perf_counter()
        clip = load_clip(entry.path)
        info = clip_summary(clip)
        info["load_s"] = round(time.perf_counter() - start, 3)
        rows.append(info)
        print(f"   {entry.clip_id:<36} {clip.skeleton.name:<9} {clip.num_frames:>5} frames "
              f"{info['mean_speed_mps']:.2f} m/s mean, pelvis {info['pelvis_height_m']:.2f} m")  # fmt: skip
    return {"counts": counts, "clips": rows}

"""``uptor-sim data info|list|export-darko|fetch`` and ``uptor-sim bench data``: look at, list, convert, get data."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uptor_sim.cli.args import output_folder, positive_float, positive_int
from uptor_sim.errors import DataNotFoundError, UptorSimError
from uptor_sim.motion import sources
from uptor_sim.motion.clip import MotionClip
from uptor_sim.motion.fetch import (
    CMU_SUBJECTS,
    DEFAULT_BANDAI_URL,
    DEFAULT_CMU_INDEX_URL,
    DEFAULT_CMU_URL,
    bandai_files,
    cmu_index_rows,
    fetch,
    fetch_bandai,
)
from uptor_sim.motion.summary import PEAK_WINDOW_S, clip_summary

FETCH_SOURCES = ("cmu", "bandai", "demo")


def register(commands: Any, bench: Any) -> None:
    data = commands.add_parser("data", help="inspect, list, export and fetch motion data")
    actions = data.add_subparsers(dest="data_command", required=True, metavar="ACTION")

    info = actions.add_parser("info", help="skeleton, frames, rate, distance, speed and pelvis height of a file")
    info.add_argument("file", type=Path)
    info.add_argument(
        "--units-m", type=positive_float, default=None, help="length unit of a BVH file in metres (override)"
    )
    info.add_argument("--json", action="store_true", help="print JSON instead of a table")
    info.set_defaults(func=_info)

    listing = actions.add_parser("list", help="the catalog of clips with activity, locomotion tag and split")
    listing.add_argument("--source", choices=("cmu", "bandai", "all"), default="all")
    listing.add_argument("--locomotion", action="store_true", help="only locomotion clips")
    listing.add_argument("--split", choices=sources.SPLITS, default=None)
    listing.add_argument("--scheme", choices=sources.SCHEMES, default="subjects", help="split scheme")
    listing.add_argument("--root", type=Path, default=None, help="data root (default: $UPTOR_SIM_DATA)")
    listing.add_argument("--json", action="store_true", help="print JSON instead of a table")
    listing.set_defaults(func=_list)

    export = actions.add_parser("export-darko", help="write a clip as a DARKO trial (.npy + darko.yaml)")
    export.add_argument("file", type=Path)
    export.add_argument("out", type=output_folder, help="folder for <Train|Test>/<trial>.npy and darko.yaml")
    export.add_argument("--trial", default=None, help="trial name (default: the file name without suffix)")
    export.add_argument(
        "--split", choices=("train", "test"), default=None, help="default: the clip's split by trial (DARKO has no val)"
    )
    export.add_argument(
        "--units-m", type=positive_float, default=None, help="length unit of a BVH file in metres (override)"
    )
    export.set_defaults(func=_export_darko)

    getter = actions.add_parser(
        "fetch", help="download CMU trials, the Bandai datasets, or what `uptor-sim demo` needs (resume, sha256)"
    )
    getter.add_argument(
        "source", choices=FETCH_SOURCES, help="cmu (--subjects), bandai, or demo: both, as the demo needs"
    )
    getter.add_argument("--subjects", type=_subjects, default=None, help="cmu: comma-separated subject numbers: 7,9")
    getter.add_argument("--clips", default=None, help="bandai: comma-separated file stems (default: all listed)")
    getter.add_argument("--split", choices=sources.SPLITS, default=None, help="bandai: only this split's clips")
    getter.add_argument("--root", type=Path, default=None, help="data root (default: $UPTOR_SIM_DATA or user cache)")
    getter.add_argument("--base-url", default=None, help="mirror URL template (default: the source's public one)")
    getter.add_argument("--index-url", default=DEFAULT_CMU_INDEX_URL, help="cmu: text index, if no index.csv")
    getter.add_argument("--no-progress", action="store_true", help="no progress bar")
    getter.set_defaults(func=_fetch)

    bench_data = bench.add_parser("data", help="load times of every CMU BVH (text and cache) and ETH/UCY folds")
    bench_data.add_argument("--out", type=output_folder, default=Path("runs/bench"), help="folder for bench_data.json")
    bench_data.add_argument("--root", type=Path, default=None, help="data root (default: $UPTOR_SIM_DATA)")
    bench_data.add_argument("--repeat", type=positive_int, default=3, help="passes per measurement (best reported)")
    bench_data.set_defaults(func=_bench)


def _subjects(text: str) -> list[int]:
    try:
        subjects = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated subject numbers such as 7,9, found {text!r}"
        ) from None
    if not subjects or min(subjects) < 1:
        raise argparse.ArgumentTypeError(f"expected positive subject numbers such as 7,9, found {text!r}")
    return subjects


def _load(path: Path, units_m: float | None, **options: Any) -> MotionClip:
    from uptor_sim.motion.io import load_clip

    return load_clip(path, **options, **({} if units_m is None else {"units_m": units_m}))


# --- info ---------------------------------------------------------------------------------------


def _catalog_entry(clip_id: str) -> sources.CatalogEntry | None:
    """The catalog row of a clip under the configured data root, if there is one."""
    source = clip_id.partition(":")[0]
    if source not in sources.SOURCES:
        return None
    try:
        entries = sources.catalog(source, include_missing=True)
    except DataNotFoundError:
        return None
    return next((e for e in entries if e.clip_id == clip_id), None)


def _info(args: argparse.Namespace) -> int:
    clip = _load(args.file, args.units_m)
    summary = {"file": str(args.file), **clip_summary(clip)}
    entry = _catalog_entry(clip.meta.clip_id)
    if entry is not None:
        summary.update(
            description=entry.description, activity=entry.activity, locomotion=entry.locomotion, split=entry.split
        )
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    tags = f"{entry.activity}{' (locomotion)' if entry.locomotion else ''}: {entry.description}" if entry else ""
    rows = [
        ("file", summary["file"]),
        ("clip", summary["clip_id"] + (f", {entry.split} split" if entry else "")),
        *([("activity", tags)] if entry else []),
        ("skeleton", f"{summary['skeleton']} ({summary['joints']} joints)"),
        ("frames", f"{summary['frames']}"),
        ("rate", f"{summary['rate_hz']:.2f} Hz"),
        ("duration", f"{summary['duration_s']:.2f} s"),
        ("distance", f"{summary['distance_m']:.2f} m (horizontal root path)"),
        ("mean speed", f"{summary['mean_speed_mps']:.2f} m/s (horizontal root)"),
        ("peak speed", f"{summary['peak_speed_mps']:.2f} m/s (max of the {PEAK_WINDOW_S} s average)"),
        ("pelvis", f"{summary['pelvis_height_m']:.2f} m (median root height)"),
        ("valid", f"{100 * summary['valid_fraction']:.1f} % of frames"),
    ]
    print("\n".join(f"{name:<11} {value}" for name, value in rows))
    return 0


# --- list ---------------------------------------------------------------------------------------


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(c)) for c in column) for column in zip(header, *rows, strict=True)]
    lines = [header, ["-" * w for w in widths], *rows]
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in lines)


def _list(args: argparse.Namespace) -> int:
    entries = sources.catalog(
        args.source, locomotion_only=args.locomotion, split=args.split, scheme=args.scheme, root=args.root
    )
    if args.json:
        print(json.dumps([e.as_dict() for e in entries], indent=1))
        return 0
    rows = [
        (e.clip_id, e.activity, "yes" if e.locomotion else "no", e.split, e.style or "-", e.description[:60])
        for e in entries
    ]
    print(_table(("clip", "activity", "locomotion", "split", "style", "description"), rows))
    counts = {split: sum(e.split == split for e in entries) for split in sources.SPLITS}
    print(f"{len(entries)} clips ({args.scheme} split): " + ", ".join(f"{n} {s}" for s, n in counts.items()))
    return 0


# --- export -------------------------------------------------------------------------------------


def _export_darko(args: argparse.Namespace) -> int:
    from uptor_sim.motion.darko import save_darko

    clip = _load(args.file, args.units_m)
    split = args.split or sources.split_of(clip.meta.clip_id, "trials")
    written = save_darko(clip, args.out, trial=args.trial or args.file.stem, split=split.capitalize())
    print(f"wrote {written} ({clip.num_frames} frames, skeleton {clip.skeleton.name}, split {split})")
    return 0


# --- fetch --------------------------------------------------------------------------------------


def _fetch(args: argparse.Namespace) -> int:
    """Download, then say where the files are and how to use them."""
    root = args.root.expanduser().resolve() if args.root else sources.configured_data_root()
    show = not args.no_progress
    subjects, bandai = args.subjects, None if args.clips is None else _stems(args.clips)
    if args.source == "cmu" and subjects is None:
        raise UptorSimError("data fetch cmu: give --subjects, e.g. --subjects 7,9")
    if args.source == "demo":
        subjects, bandai = _demo_clips(root, args.index_url)
    if args.source in ("cmu", "demo"):
        base_url = args.base_url if args.source == "cmu" and args.base_url else DEFAULT_CMU_URL
        paths = fetch("cmu", subjects, root=root, base_url=base_url, index_url=args.index_url, progress=show)
        print(f"{len(paths)} CMU trials of subjects {','.join(map(str, subjects))} in {root / 'cmu' / 'bvh'}")
        _say_checksums(root / "cmu" / "manifest.json")
    if args.source in ("bandai", "demo"):
        stems = bandai_files() if bandai is None else bandai
        if args.split is not None:
            stems = [stem for stem in stems if sources.split_of(f"bandai:{stem}") == args.split]
        base_url = args.base_url if args.source == "bandai" and args.base_url else DEFAULT_BANDAI_URL
        paths = fetch_bandai(stems, root=root, base_url=base_url, progress=show)
        print(f"{len(paths)} Bandai clips in {root / 'bandai'}")
        _say_checksums(root / "bandai" / "manifest.json")
    if root != sources.configured_data_root():
        print(f"use them with: export {sources.DATA_ENV}={root}")
    return 0


def _say_checksums(manifest: Path) -> None:
    print(f"checksums in {manifest}" if manifest.is_file() else "all files were already there (none downloaded)")


def _stems(text: str) -> list[str]:
    return [part.strip().removeprefix("bandai:").removesuffix(".bvh") for part in text.split(",") if part.strip()]


def _demo_clips(root: Path, index_url: str) -> tuple[list[int], list[str]]:
    """What ``uptor-sim demo`` reads: the test subjects (of the project's CMU subjects) and Bandai test styles
    it evaluates on, and its scenarios' clips."""
    from uptor_sim.bench.closed_loop import load_suite
    from uptor_sim.sim.scenario import load_scenario

    clips = {person.clip for entry in load_suite("demo").scenarios for person in load_scenario(entry.scenario).people}
    rows = cmu_index_rows(root, index_url=index_url)
    subjects = {s for s, t, _, _ in rows if s in CMU_SUBJECTS and sources.split_of(f"cmu:{s:02d}_{t:02d}") == "test"}
    subjects |= {int(c.removeprefix("cmu:").split("_")[0]) for c in clips if c.startswith("cmu:")}
    stems = {stem for stem in bandai_files() if sources.split_of(f"bandai:{stem}") == "test"}
    stems |= {c.removeprefix("bandai:") for c in clips if c.startswith("bandai:")}
    return sorted(subjects), sorted(stems)


# --- bench --------------------------------------------------------------------------------------


def _bench(args: argparse.Namespace) -> int:
    from uptor_sim.bench.data import run_bench

    root = sources.data_root() if args.root is None else args.root.resolve()
    result = run_bench(root, args.repeat, lambda message: print(f"bench data: {message}", file=sys.stderr, flush=True))
    cmu = result["cmu_bvh"]
    rows = [
        ("bare np.fromstring parse", f"{cmu['bare_s']:.3f}", "1.00"),
        ("CMU BVH cold (parse, FK)", f"{cmu['cold_s']:.3f}", f"{cmu['cold_ratio']:.2f}"),
        ("CMU BVH cached", f"{cmu['cached_s']:.3f}", f"{cmu['cached_ratio']:.2f}"),
        ("CMU cache populate", f"{cmu['cache_populate_s']:.3f}", ""),
        *((f"ETH/UCY fold {name} ({fold['tracks']} tracks)", f"{fold['seconds']:.3f}", "")
          for name, fold in result.get("eth_ucy", {}).items()),
    ]  # fmt: skip
    print(f"{cmu['files']} CMU BVH files, {cmu['frames']:,} frames, under {root} (best of {args.repeat})")
    print(_table(("measurement", "seconds", "x bare parse"), rows))
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "bench_data.json"
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")
    return 0

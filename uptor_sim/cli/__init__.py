"""The ``uptor-sim`` command line: one module per command group, found automatically.

Each module in this package defines ``register(commands, bench)`` which adds its
sub-commands to the top-level parser (``commands``) and to ``uptor-sim bench``
(``bench``); a sub-command stores its handler as ``func`` and returns an exit code.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from uptor_sim.errors import UptorSimError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uptor-sim", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench_parser = commands.add_parser("bench", help="benchmarks that print a table and write JSON")
    bench = bench_parser.add_subparsers(dest="bench", required=True, metavar="BENCHMARK")
    for module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
        importlib.import_module(f"{__name__}.{module}").register(commands, bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UptorSimError as exc:
        print(f"uptor-sim: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The ``uptor-sim`` command line: one module per command group, listed in ``COMMAND_MODULES``.

Each listed module defines ``register(commands, bench)`` which adds its sub-commands to the
top-level parser (``commands``) and to ``uptor-sim bench`` (``bench``); a sub-command stores its
handler as ``func`` and returns an exit code. Bad input ends in one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from uptor_sim.errors import UptorSimError

COMMAND_MODULES = ("data", "forecast", "forecast_bench", "sim", "closed_loop", "demo", "planner", "sweep")
"""The command modules under ``uptor_sim.cli``, in the order their commands are listed in ``--help``."""

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as a shell reports it


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uptor-sim", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench_parser = commands.add_parser("bench", help="benchmarks that print a table and write JSON")
    bench = bench_parser.add_subparsers(dest="bench", required=True, metavar="BENCHMARK")
    for module in COMMAND_MODULES:
        importlib.import_module(f"{__name__}.{module}").register(commands, bench)
    return parser


def one_line(error: BaseException) -> str:
    """An error's message on one line (multi-line messages, e.g. validation reports, joined with '; ')."""
    return "; ".join(line.strip() for line in str(error).splitlines() if line.strip()) or type(error).__name__


def main(argv: list[str] | None = None) -> int:
    """Run one command; any :class:`UptorSimError` becomes one line on stderr and exit code 2, Ctrl-C exit 130."""
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except UptorSimError as exc:
        print(f"uptor-sim: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("uptor-sim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""The `mapfly` command: one subcommand per module in `mapfly/commands/` (each has add_parser and run)."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from compiler.errors import InfeasibleError
from mapf.errors import InputError, MapflyError
from mapfly import commands, exitcodes
from uploader.errors import FlightError, LinkError, PreflightError

#: Exit code of a MapflyError that escapes a command (most specific class first); any other one exits 1.
_ERROR_CODES: tuple[tuple[type[MapflyError], int], ...] = (
    (InputError, exitcodes.BAD_INPUT),
    (InfeasibleError, exitcodes.INFEASIBLE),
    (PreflightError, exitcodes.PREFLIGHT_FAILED),
    (LinkError, exitcodes.PREFLIGHT_FAILED),
    (FlightError, exitcodes.FLIGHT_FAILED),
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand found in `mapfly.commands`."""
    parser = argparse.ArgumentParser(
        prog="mapfly",
        description="Plan, compile, upload and fly collision-free Crazyflie swarms.",
        epilog=exitcodes.EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"mapfly.commands.{info.name}")
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; a user's mistake is one line on stderr and exit code 2, any other MapflyError one line and
    its code (see _ERROR_CODES), never a traceback."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except MapflyError as exc:
        print(f"mapfly {args.command}: {exc}", file=sys.stderr)
        return next((code for cls, code in _ERROR_CODES if isinstance(exc, cls)), exitcodes.INVALID)
    except KeyboardInterrupt:
        print(f"mapfly {args.command}: interrupted", file=sys.stderr)
        return exitcodes.INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())

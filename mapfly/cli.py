"""The `mapfly` command: one subcommand per module in `mapfly/commands/` (each has add_parser and run).

Command modules import their heavy dependencies (numpy stacks, cflib, matplotlib) inside `run`, so that building
the parser, `--help` and a mistake in the options cost well under a second."""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

from core.errors import InputError, MapflyError
from mapfly import commands, exitcodes

#: Exit code of a MapflyError that escapes a command (most specific class first, as "module:Class"); any other
#: one exits 1. Looked up in sys.modules only: an error of a module never imported cannot have been raised.
_ERROR_CODES: tuple[tuple[str, int], ...] = (
    ("core.errors:InputError", exitcodes.BAD_INPUT),
    ("compiler.errors:InfeasibleError", exitcodes.INFEASIBLE),
    ("uploader.errors:PreflightError", exitcodes.PREFLIGHT_FAILED),
    ("uploader.errors:LinkError", exitcodes.PREFLIGHT_FAILED),
    ("uploader.errors:FlightError", exitcodes.FLIGHT_FAILED),
)


#: Packages whose warnings (a large lattice, a speed above vmax, …) a command prints as "mapfly CMD: warning: …".
_WARNING_LOGGERS = ("core", "mapf", "formats", "compiler", "uploader", "analysis", "mapfly")


def error_code(exc: MapflyError) -> int:
    """The exit code of a MapflyError escaping a command (see _ERROR_CODES)."""
    for name, code in _ERROR_CODES:
        module, cls = name.split(":")
        loaded = sys.modules.get(module)
        if loaded is not None and isinstance(exc, getattr(loaded, cls)):
            return code
    return exitcodes.INVALID


class OptionError(InputError):
    """A malformed command line (argparse's complaint), raised by the parser of `prog` instead of exiting."""

    def __init__(self, prog: str, message: str) -> None:
        self.prog = prog
        super().__init__(message)


class _Parser(argparse.ArgumentParser):
    """argparse whose complaints are OptionErrors, which main() prints as one line (no usage block), exit code 2."""

    def error(self, message: str) -> NoReturn:
        raise OptionError(self.prog, f"{message} (see {self.prog} --help)")


def _report_error(prog: str, message: str, code: int, as_json: bool, exc: MapflyError | None = None) -> None:
    """One line on stderr; with --json also {"ok": false, "error", "exit_code", "file", "line"} on stdout."""
    print(f"{prog}: {message}", file=sys.stderr)
    if as_json:
        record = {"ok": False, "error": message, "exit_code": code,
                  "file": getattr(exc, "file", None), "line": getattr(exc, "line", None)}
        print(json.dumps(record), flush=True)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand found in `mapfly.commands`."""
    parser = _Parser(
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


def _refuse_empty_values(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """OptionError for an option or argument given as '' (an unset shell variable): no command means it."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = sub.choices[args.command]
    for action in command._actions:
        value = getattr(args, action.dest, None)
        if value == "" or (isinstance(value, list) and "" in value):
            name = action.option_strings[-1] if action.option_strings else action.metavar or action.dest
            raise OptionError(command.prog, f"{name}: expected a value, got '' (see {command.prog} --help)")


def _stdout_closed() -> int:
    """The reader of stdout went away (`mapfly eval --json | head`): stop quietly, as a Unix filter does."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's final flush would raise again
    except (OSError, ValueError):
        pass
    return exitcodes.PIPE_CLOSED


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; a user's mistake is one line on stderr and exit code 2, any other MapflyError one line and
    its code (see _ERROR_CODES), never a traceback; Ctrl-C exits 130 and a closed stdout 141, quietly."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _refuse_empty_values(parser, args)
    except OptionError as exc:
        _report_error(exc.prog, str(exc), exitcodes.BAD_INPUT, "--json" in argv, exc)
        return exitcodes.BAD_INPUT
    except KeyboardInterrupt:
        return exitcodes.INTERRUPTED
    as_json = bool(getattr(args, "json", False))
    prog = f"mapfly {args.command}"
    warnings = logging.StreamHandler(sys.stderr)
    warnings.setLevel(logging.WARNING)
    warnings.setFormatter(logging.Formatter(f"{prog}: warning: %(message)s"))
    for name in _WARNING_LOGGERS:
        logging.getLogger(name).addHandler(warnings)
    try:
        return int(args.run(args))
    except MapflyError as exc:
        code = error_code(exc)
        _report_error(prog, str(exc), code, as_json, exc)
        return code
    except KeyboardInterrupt:
        _report_error(prog, "interrupted", exitcodes.INTERRUPTED, as_json)
        return exitcodes.INTERRUPTED
    except BrokenPipeError:
        return _stdout_closed()
    except OSError as exc:  # a path the OS refuses (name too long, device, permissions) that no check foresaw
        where = f"{exc.filename}: " if exc.filename else ""
        _report_error(prog, f"{where}{exc.strerror or exc}", exitcodes.BAD_INPUT, as_json)
        return exitcodes.BAD_INPUT
    finally:
        for name in _WARNING_LOGGERS:
            logging.getLogger(name).removeHandler(warnings)


if __name__ == "__main__":
    sys.exit(main())

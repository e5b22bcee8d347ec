"""`mapfly stop`: the emergency stop, from any terminal: cut every drone's motors now (they fall)."""

from __future__ import annotations

import argparse

from mapfly import exitcodes
from mapfly.commands import _fleet

EPILOG = exitcodes.epilog(
    exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.PREFLIGHT_FAILED, exitcodes.INTERRUPTED,
    c0="the stop command went out to every drone",
    c2="bad input: no drones named, unreadable bundle or crazyflies.yaml (file and line named)",
    c6="a drone's link could not be opened (named): it was not stopped")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "stop", help="emergency stop: cut every drone's motors now, from another terminal (they fall)",
        description="Send the high-level stop command (motors off at once, every group) to every drone three\n"
        "times, over cflib's link driver alone, whatever else talks to them: the drones fall from where they\n"
        "are. The explicit emergency stop; a second Ctrl-C within 2 s in `mapfly go` does the same. To bring\n"
        "drones down on a landing profile instead, use `mapfly land`.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _fleet.add_target_arguments(parser)
    parser.add_argument("--json", action="store_true",
                        help='print {"ok", "drones": [{name, uri, sent, error}]} on stdout')
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mapfly.commands.land import send

    return send(args, 1.0, stop=True)

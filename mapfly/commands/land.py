"""`mapfly land`: land every drone now (or cut its motors), from any terminal, while another process flies."""

from __future__ import annotations

import argparse
import json
import sys

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands import _fleet

EPILOG = exitcodes.epilog(
    exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.PREFLIGHT_FAILED, exitcodes.INTERRUPTED,
    c0="the land (or stop) command went out to every drone",
    c2="bad input: no drones named, unreadable bundle or crazyflies.yaml (file and line named)",
    c6="a drone's link could not be opened (named): it was not told to land")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "land", help="land every drone of a bundle or crazyflies.yaml now, from another terminal",
        description="Send the high-level land command (descend to the floor in --duration s, every group) to\n"
        "every drone three times, over cflib's link driver alone (no TOC download: milliseconds, not seconds),\n"
        "whatever else talks to them; --stop cuts the motors instead (they fall). A `mapfly go` flying them sees\n"
        "them leave their trajectories and lands the others itself.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _fleet.add_target_arguments(parser)
    parser.add_argument("--duration", type=float, default=3.0, metavar="S",
                        help="seconds to descend (default %(default)s)")
    parser.add_argument("--stop", action="store_true", help="cut the motors at once instead of landing")
    parser.add_argument("--json", action="store_true",
                        help='print {"ok", "drones": [{name, uri, sent, error}]} on stdout')
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not 0.5 <= args.duration <= 30:
        raise InputError(f"--duration: expected 0.5..30 s, got {args.duration}")
    return send(args, args.duration, stop=args.stop)


def send(args: argparse.Namespace, duration: float, stop: bool) -> int:
    """Land (or stop) every drone `args` names now and report each (`mapfly land`, `mapfly stop`)."""
    from uploader.landnow import land_now

    names, fleet, _ = _fleet.targets(args)
    uris = [fleet.uris[n] for n in names]
    sent = land_now(uris, duration, stop=stop)
    verb = "stop" if stop else "land"
    rows = [{"name": n, "uri": u, "sent": sent[u] is None, "error": sent[u]} for n, u in zip(names, uris, strict=True)]
    if args.json:
        json.dump({"ok": all(r["sent"] for r in rows), "drones": rows}, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for r in rows:
            print(f"drone {r['name']} ({r['uri']}): " + (f"{verb} sent" if r["sent"] else f"FAILED: {r['error']}"))
    return exitcodes.OK if all(r["sent"] for r in rows) else exitcodes.PREFLIGHT_FAILED

"""`mapfly status`: does every drone answer, and is it ready — battery, position estimate, firmware, memory."""

from __future__ import annotations

import argparse
import json
import sys

from mapfly import exitcodes
from mapfly.commands import _fleet

EPILOG = exitcodes.epilog(
    exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.PREFLIGHT_FAILED, exitcodes.INTERRUPTED,
    c0="every drone answered, its battery at or above 3.8 V and its estimate settled",
    c2="bad input: no drones named, unreadable bundle or crazyflies.yaml (file and line named)",
    c6="a drone did not answer, or its battery or estimate would refuse a flight (named)")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "status", help="connect to every drone and report battery, estimate, firmware and trajectory memory",
        description="Connect every drone in parallel (the drones of a bundle, every enabled robot of a\n"
        "crazyflies.yaml, or the URIs given), listen to its state and health for a second, and report: whether it\n"
        "answered, its battery (V), its position estimate and whether it has settled (the preflight's check),\n"
        "its firmware revision and its trajectory memory (bytes, and free after the bundle's trajectory).\n"
        "Nothing is changed on the drones.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _fleet.add_target_arguments(parser)
    parser.add_argument("--json", action="store_true",
                        help='print {"ok", "drones": [{name, uri, ok, error, battery_v, position, settled, firmware, '
                        'trajectory_memory_bytes, trajectory_memory_free}]} on stdout')
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from uploader.preflight import PreflightLimits
    from uploader.status import read_status

    names, fleet, bundle = _fleet.targets(args)
    used = [len(d.data) for d in bundle.drones] if bundle is not None else None
    err = Console(stderr=True)
    with err.status(f"connecting {len(names)} drones"):
        statuses = read_status([fleet.uris[n] for n in names], used=used)
    minimum = PreflightLimits().min_battery
    ready = [s.error is None and s.battery is not None and s.battery >= minimum and bool(s.settled)
             for s in statuses]
    if args.json:
        json.dump({"ok": all(ready), "drones": [{"name": n, **s.to_json()} for n, s in zip(names, statuses,
                                                                                             strict=True)]},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
    elif all(s.error for s in statuses) and len({s.error for s in statuses}) == 1:  # none answered, one reason
        Console(soft_wrap=True).print(f"[red]drones {escape(', '.join(names))}: {escape(statuses[0].error or '')}"
                                      "[/red]", highlight=False)
    else:
        table = Table(title_justify="left")
        for col in ("drone", "uri", "battery", "estimate", "settled", "firmware", "memory free", "problem"):
            table.add_column(col)
        for n, s, ok in zip(names, statuses, ready, strict=True):
            pos = ", ".join(f"{v:.2f}" for v in s.position) if s.position else ""
            firmware = " ".join(f"{k.split('.')[-1]}={v}" for k, v in (s.firmware or {}).items())
            problem = s.error or ("" if ok else "battery low" if (s.battery or 0) < minimum else "estimate unsettled")
            table.add_row(escape(n), escape(s.uri), f"{s.battery:.2f} V" if s.battery else "", pos,
                          "" if s.settled is None else "yes" if s.settled else "no", escape(firmware),
                          f"{s.memory_free}/{s.memory_bytes}" if s.memory_bytes else "",
                          f"[red]{escape(problem)}[/red]" if problem else "[green]ready[/green]")
        Console(soft_wrap=True).print(table)
    return exitcodes.OK if all(ready) else exitcodes.PREFLIGHT_FAILED

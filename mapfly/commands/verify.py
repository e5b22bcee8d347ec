"""`mapfly verify`: is a bundle what was compiled, and do its bytes still pass the compiler's checks?"""

from __future__ import annotations

import argparse
import json
import sys

from mapfly import exitcodes


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="check a bundle is what was compiled and still passes the compiler's checks",
        description="Compare the manifest's content digests and each .bin's sha256 with what is in the folder,\n"
        "decode the trajectories from the .bin bytes (what `mapfly go` uploads) and re-run the compiler's\n"
        "verification: separation of every pair, clearance (or the tube), speed and acceleration limits, start\n"
        "and end at each drone's start and goal, and the manifest's duration = the pieces' sum. `mapfly go`\n"
        "does the same before anything connects. Also lists where each drone must stand before take-off\n"
        "(its pad: below its start unless another drone's column is there) and where it will land, and\n"
        "verifies the abort contingency again (what every drone does if the flight is aborted at any\n"
        "instant from motors on: during the take-off and the move to start, brake and go back down onto its\n"
        "pad; during the trajectories, brake, move above a landing spot, land; during the landing, land),\n"
        "naming an unsafe instant (s since the trajectories' start, negative before) and pair.\n"
        "Prints the error budget of the positioning system the bundle was compiled for (its scene's\n"
        "localisation:), line by line with each figure's source, and whether the margin covers it.",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.INVALID, exitcodes.BAD_INPUT, exitcodes.INTERRUPTED,
                                c0="the bundle is as compiled and passes every check",
                                c1="a drone has no safe pad or landing spot, the abort contingency is missing or "
                                "not safe (named), or the margin is below the error budget: `mapfly go` would "
                                "refuse it",
                                c2="unreadable, changed since it was compiled, or failing a check (file named)"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("bundle", metavar="BUNDLE", help="bundle folder written by `mapfly compile`")
    parser.add_argument("--json", action="store_true",
                        help='print {"ok", "duration", "min_separation", "min_clearance", "max_tube", "max_speed", '
                        '"max_accel", "contingency", "pads", "landing_spots", "budget"} on stdout')
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from rich.console import Console
    from rich.markup import escape

    from compiler.pads import bundle_pads
    from compiler.recheck import recheck
    from core.errorbudget import SKEW
    from formats.bundle import read_bundle
    from uploader.preflight import budget_problem

    with Console(stderr=True).status("verifying…"):  # shown on a terminal only; large bundles take a second
        bundle = read_bundle(args.bundle)
        checked = recheck(bundle)
        figures = checked.to_json()
        pads = bundle_pads(bundle)
    aborts = checked.contingency_problem
    need = bundle.manifest.budget()
    margin = bundle.manifest.margins.margin
    short = budget_problem(margin, need)
    ok = pads.problem is None and aborts is None and short is None
    if args.json:
        json.dump({"bundle": args.bundle, "drones": len(bundle.drones), **figures, "ok": ok,
                   "contingency_problem": aborts,
                   "pads": {d.name: [round(float(v), 3) for v in p] for d, p in zip(bundle.drones, pads.pads,
                                                                                    strict=True)},
                   "landing_spots": {d.name: [round(float(v), 3) for v in p]
                                     for d, p in zip(bundle.drones, pads.landings, strict=True)},
                   "pad_problem": None if pads.problem is None else
                   f"drone {bundle.drones[pads.problem[0]].name}: {pads.problem[1]}",
                   "budget": {"localisation": str(need.system), "margin": margin, "total": need.total,
                              "phase": need.worst, "covered": short is None, "phases": need.phases,
                              "lines": [{"phase": ln.phase, "what": ln.what, "m": round(ln.metres, 6),
                                         "source": ln.source} for ln in need.lines]}},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
        return exitcodes.OK if ok else exitcodes.INVALID

    def show(key: str, unit: str) -> str:
        value = figures[key]
        return "n/a" if value is None else f"{value:.3f}{unit}"

    Console(soft_wrap=True).print(
        f"{args.bundle}: [green]ok[/green] as compiled  drones {len(bundle.drones)}  duration "
        f"{show('duration', ' s')}  min separation {show('min_separation', '')}  min clearance "
        f"{show('min_clearance', ' m')}  max tube {show('max_tube', ' m')}  max speed {show('max_speed', ' m/s')}  "
        f"max accel {show('max_accel', ' m/s²')}")
    for d, pad, spot in zip(bundle.drones, pads.pads, pads.landings, strict=True):
        if not np.allclose(pad[:2], d.start[:2]):
            Console(soft_wrap=True).print(f"drone {d.name}: stands on a pad beside its start, at ({pad[0]:.2f}, "
                                          f"{pad[1]:.2f})")
        if not np.allclose(spot[:2], d.goal[:2]):
            Console(soft_wrap=True).print(f"drone {d.name}: lands beside its goal, at ({spot[0]:.2f}, {spot[1]:.2f})")
    Console(soft_wrap=True, highlight=False).print(
        f"error budget of {need.label} (localisation {need.system}) at this flight's {need.speed:.2f} m/s relative "
        f"and {need.accel:.2f} m/s²:")
    for line in need.describe():
        Console(soft_wrap=True, highlight=False).print(f"  {escape(line)}")
    if short is None:
        Console(soft_wrap=True).print(
            f"margin {margin * 100:.1f} cm covers it: a pair's p99 positioning error in every phase, a start skew up "
            f"to {SKEW.value * 1000:g} ms and the controller lag at {need.accel:.2f} m/s² ({need.worst}, the "
            f"largest, with {(margin - need.total) * 100:.1f} cm to spare)")
    else:
        Console(soft_wrap=True).print(f"[red]{escape(short)}[/red]")
    for check in (checked.contingency, *checked.phases):
        if check is not None and check.ok:
            Console(soft_wrap=True).print(check.describe([d.name for d in bundle.drones]))
    if aborts is not None:
        Console(soft_wrap=True).print(f"[red]{escape(aborts)}[/red]")
    if pads.problem is not None:
        Console(soft_wrap=True).print(f"[red]drone {bundle.drones[pads.problem[0]].name}: {pads.problem[1]}[/red]")
    return exitcodes.OK if ok else exitcodes.INVALID

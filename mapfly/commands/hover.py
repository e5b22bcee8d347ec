"""`mapfly hover`: the hover test before a flight day — take off, hover, land; each drone's hover error."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands import _fleet, _mocap
from mapfly.commands._defaults import SIM_LOCALISATION, SIM_LOCALISATIONS

EPILOG = exitcodes.epilog(
    exitcodes.OK, exitcodes.INVALID, exitcodes.BAD_INPUT, exitcodes.PREFLIGHT_FAILED, exitcodes.FLIGHT_FAILED,
    exitcodes.INTERRUPTED,
    c0="every drone hovered and landed, its hover error within --max-error",
    c1="every drone flew and landed, but a drone's mean hover error exceeds --max-error (named)",
    c2="bad input: no drones named, unreadable crazyflies.yaml (file and line named), bad option",
    c6="refused before take-off (a drone unreachable, estimate, battery, two drones too close): none flew",
    c7="a drone failed in the air: every drone was landed",
    c130="interrupted (Ctrl-C or SIGTERM): every drone was landed")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "hover", help="take off, hover and land every drone; report each one's hover error",
        description="The check before a flight day. Read where each drone sits (its estimate, or crazyflies.yaml's\n"
        "initial_position), then fly every drone straight up to --height, hold --time s and land, with every\n"
        "check and abort of `mapfly go`: estimate settled, battery, the columns of any two drones apart, tracking,\n"
        "silence, motion capture with --mocap. Reports each drone's hover error: the mean and largest distance of\n"
        "its estimate from its hover point while it holds (and, with --sim, of its true position).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bundle", metavar="BUNDLE", nargs="?", help="a bundle folder: hover its drones")
    _fleet.add_arguments(parser, sim=False)
    parser.add_argument("--sim", type=int, metavar="N", help="hover N simulated drones (in a row, 0.5 m apart)")
    parser.add_argument("--sim-localisation", choices=SIM_LOCALISATIONS, default=None,
                        help=f"with --sim: the simulated drones' positioning system (default {SIM_LOCALISATION}; "
                        "external with --mocap)")
    parser.add_argument("--height", type=float, default=0.5, metavar="M", help="hover height (default %(default)s)")
    parser.add_argument("--time", type=float, default=5.0, metavar="S", help="seconds to hold (default %(default)s)")
    parser.add_argument("--max-error", type=float, default=0.05, metavar="M",
                        help="largest acceptable mean hover error (default %(default)s)")
    parser.add_argument("--run-dir", metavar="DIR", help="keep the logs here (default: a temporary folder)")
    _mocap.add_arguments(parser)
    parser.add_argument("--json", action="store_true",
                        help='print {"ok", "reason", "run_dir", "drones": [{name, uri, outcome, reason, hover_point, '
                        'mean_error, max_error, true_mean_error}]} on stdout')
    parser.set_defaults(run=run, dry_run=False)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from uploader.errors import PreflightError
    from uploader.flight import FlightOptions
    from uploader.hover import hover

    logging.getLogger("cflib").addHandler(logging.NullHandler())
    if not 0.2 <= args.height <= 3.0:
        raise InputError(f"--height: expected 0.2..3 m, got {args.height}")
    if not 1.0 <= args.time <= 120.0:
        raise InputError(f"--time: expected 1..120 s, got {args.time}")
    if not 0 < args.max_error <= 1:
        raise InputError(f"--max-error: expected 0..1 m, got {args.max_error}")
    if args.sim is not None and (args.bundle or args.uris or args.crazyflies or not 1 <= args.sim <= 50):
        raise InputError("--sim N: 1..50 simulated drones, without BUNDLE, --uris or --crazyflies")
    mocap_spec = _mocap.check(args)
    with contextlib.ExitStack() as stack:
        swarm = None
        if args.sim is not None:
            from sim.server import SimSwarm, find_free_base_port

            localisation = args.sim_localisation or ("external" if mocap_spec is not None else SIM_LOCALISATION)
            swarm = stack.enter_context(SimSwarm(args.sim, base_port=find_free_base_port(args.sim),
                                                 localisation=localisation))
            names = [str(i + 1) for i in range(args.sim)]
            fleet = _fleet.Fleet(dict(zip(names, swarm.uris, strict=True)))
        else:
            names, fleet, _ = _fleet.targets(args)
        pads = fleet.pads
        if pads is None and swarm is not None:
            pads = swarm.snapshot().pos * [1, 1, 0]
        mocap = None
        if mocap_spec is not None:
            if pads is None:
                raise InputError("--mocap: needs where the drones sit (crazyflies.yaml's initial_position, or --sim)")
            mocap = _mocap.open_stream(mocap_spec, args, names, fleet.bodies, pads, swarm, fleet.untracked)
        options = FlightOptions(limits=_fleet.limits(fleet))
        try:
            result = hover(fleet.uris, args.height, args.time, options, pads=pads, run_dir=args.run_dir,
                           mocap=mocap, params=fleet.params)
        except PreflightError as exc:  # before anything connected for the flight: nothing flew
            if mocap is not None:
                mocap.stop()
            if args.json:
                json.dump({"ok": False, "reason": f"refused before take-off: {exc}", "run_dir": None,
                           "drones": [{"name": n, "uri": fleet.uris[n], "outcome": "refused",
                                       "reason": exc.reasons.get(n)} for n in names]}, sys.stdout, indent=2)
                sys.stdout.write("\n")
                return exitcodes.PREFLIGHT_FAILED
            raise
        true_error: dict[str, float] = {}
        if swarm is not None and result.run.started_at is not None:
            truth = swarm.truth()
            t = truth.unix - result.run.started_at
            during = (t >= 0) & (t <= args.time)
            for i, n in enumerate(names):
                if during.any():
                    true_error[n] = float(np.linalg.norm(truth.pos[i, during] - result.points[n], axis=1).mean())
    flew = result.run.ok
    within = flew and all(result.mean_error.get(n, np.inf) <= args.max_error for n in names)
    rows = [{"name": d.name, "uri": d.uri, "outcome": d.outcome, "reason": d.reason,
             "hover_point": [round(float(v), 4) for v in result.points[d.name]],
             "mean_error": result.mean_error.get(d.name), "max_error": result.max_error.get(d.name),
             "true_mean_error": true_error.get(d.name)} for d in result.run.drones]
    reason = result.run.reason
    if flew and not within:
        worst = max(names, key=lambda n: result.mean_error.get(n, np.inf))
        reason = (f"drone {worst}: mean hover error {result.mean_error.get(worst, np.inf):.3f} m above "
                  f"--max-error {args.max_error:g} m")
    if args.json:
        json.dump({"ok": within, "reason": reason, "run_dir": result.run.run_dir, "drones": rows}, sys.stdout,
                  indent=2)
        sys.stdout.write("\n")
    else:
        for d in result.run.drones:
            mean, top = result.mean_error.get(d.name), result.max_error.get(d.name)
            figures = f"mean {1e2 * mean:.1f} cm, max {1e2 * (top or 0.0):.1f} cm" if mean is not None else ""
            print(f"drone {d.name} ({d.uri}): {d.outcome} {figures} {d.reason or ''}".rstrip())
        print("ok" if within else reason)
    if within:
        return exitcodes.OK
    if flew:
        return exitcodes.INVALID
    return {"preflight": exitcodes.PREFLIGHT_FAILED, "interrupted": exitcodes.INTERRUPTED}.get(
        result.run.stage, exitcodes.FLIGHT_FAILED)

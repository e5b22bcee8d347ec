"""`mapfly sim`: run N simulated Crazyflies that the real cflib reaches at udp://HOST:PORT+i, until stopped."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from types import FrameType
from typing import TYPE_CHECKING

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands._defaults import POSITIONING, SIM_LOCALISATIONS
from mapfly.commands._defaults import SIM_BASE_PORT as DEFAULT_BASE_PORT
from mapfly.commands._defaults import SIM_LOCALISATION as DEFAULT_LOCALISATION

if TYPE_CHECKING:
    import numpy as np

    from sim.faults import Faults

#: Bounds of the options: beyond them a value is a typing mistake, not an experiment.
MAX_DRONES = 1000
MAX_NOISE = 10.0  # m
MAX_VBAT = 10.0  # V (a 1S LiPo reads at most 4.2 V)
MAX_OFFSET = 100.0  # m
MAX_COORDINATE = 1e4  # m

EPILOG = exitcodes.epilog(exitcodes.OK, exitcodes.BAD_INPUT, c0="clean exit (stopped by Ctrl-C or SIGTERM)",
                         c2="bad input: malformed option, unreadable positions or scene file, port in use")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="run simulated Crazyflies that cflib connects to over UDP",
        description="Simulate N Crazyflie 2.1 with the firmware's high-level commander, log, param and memory\n"
        "services, one UDP port each (cflib URI udp://HOST:PORT+i). Prints the URIs, then runs in real time\n"
        "until Ctrl-C or SIGTERM. With --bundle each drone stands on its pad (as `mapfly go --sim` places it),\n"
        "with --scene on the floor below its start, in the bundle's (scene's) order and with its name; otherwise\n"
        "drones are named 1..N. Fault options name\n"
        "drones as `mapfly go` does (I = the drone's name); fault times are seconds since the simulator started.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--drones", type=int, metavar="N", help="number of drones (default: one per start position)")
    parser.add_argument("--port", type=int, default=DEFAULT_BASE_PORT, help="UDP port of drone 0 (default %(default)s)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default %(default)s)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--positions", metavar="FILE", help="start positions: one 'x y z' or 'x,y,z' line per drone, m")
    where.add_argument("--scene", metavar="S.yaml", help="one drone below each start of a mapfly scene's agents")
    where.add_argument("--bundle", metavar="BUNDLE", help="one drone on each pad of a compiled bundle's drones")
    parser.add_argument("--localisation", choices=SIM_LOCALISATIONS, default=None,
                        help="positioning system the drones' Kalman filter fuses (default: the bundle's or the "
                        f"scene's localisation:, {POSITIONING} when it names none; {DEFAULT_LOCALISATION} with "
                        "--positions or neither)")
    parser.add_argument("--noise", type=float, default=None, metavar="M",
                        help="the positioning system's measurement σ in m (positions, or ranges for lps-*), "
                             "0 = ideal drones with an exact estimate (default: the preset's calibrated value)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    parser.add_argument("--silence", action="append", default=[], metavar="I@SECONDS",
                        help="drone named I stops answering SECONDS after start (repeatable)")
    parser.add_argument("--loss", type=float, default=0.0, metavar="P", help="drop each datagram with probability P")
    parser.add_argument("--vbat", action="append", default=[], metavar="I@VOLTS",
                        help="drone named I reports this battery voltage (repeatable)")
    parser.add_argument("--offset", action="append", default=[], metavar="I@DX,DY,DZ",
                        help="drone named I starts this far (m) from its given position (repeatable)")
    parser.add_argument("--lose-start", action="append", default=[], metavar="I",
                        help="drop every start-trajectory packet to the drone named I (a lost start; repeatable)")
    parser.add_argument("--json", action="store_true", help="print the URIs as a JSON object on stdout")
    parser.set_defaults(run=run)


def _named(spec: str, option: str, n_values: int, names: list[str]) -> tuple[int, tuple[float, ...]]:
    """Parse 'I@V' or 'I@A,B,C' (I a drone's name) into the drone's index and its finite values."""
    name, sep, values = spec.partition("@")
    shape = "I@" + ",".join(["X"] * n_values)
    try:
        parsed = tuple(float(v) for v in values.split(","))
    except ValueError:
        parsed = ()
    if not sep or len(parsed) != n_values or not all(math.isfinite(v) for v in parsed):
        raise InputError(f"{option} {spec!r}: expected {shape} (I a drone's name, X finite numbers)")
    return _drone(name, option, names, repr(spec)), parsed


def _drone(name: str, option: str, names: list[str], spec: str | None = None) -> int:
    """The index of the drone named `name` (as `mapfly go` names drones); `spec` is the option's whole value."""
    if name not in names:
        shown = ", ".join(names[:10]) + (", …" if len(names) > 10 else "")
        raise InputError(f"{option} {spec or repr(name)}: no drone named {name!r} (drones: {shown})")
    return names.index(name)


def _floor(starts: np.ndarray) -> np.ndarray:
    """Where drones stand before take-off: below their starts, on the floor (as `mapfly go --sim` places them)."""
    import numpy as np

    return np.column_stack([starts[:, :2], np.zeros(len(starts))])


def _positions(args: argparse.Namespace) -> tuple[np.ndarray, list[str], str]:
    """Start positions (n, 3) m, the drones' names and the positioning system: --localisation, else the bundle's or
    the scene's, else the simulator's default."""
    import numpy as np

    if args.bundle:
        from compiler.pads import bundle_pads
        from formats.bundle import read_bundle

        bundle = read_bundle(args.bundle)  # its drones where `mapfly go --sim` stands them
        return (bundle_pads(bundle).pads, [d.name for d in bundle.drones],
                args.localisation or str(bundle.manifest.localisation))
    if args.scene:
        from formats.scene import load_scene

        problem = load_scene(args.scene)
        return (_floor(problem.start_positions()), [a.name for a in problem.agents],
                args.localisation or str(problem.localisation))
    if args.positions:
        from core.files import read_text

        rows = []
        for number, line in enumerate(read_text(args.positions).splitlines(), start=1):
            if not line.strip() or line.startswith("#"):
                continue
            try:
                row = [float(v) for v in line.replace(",", " ").split()]
            except ValueError:
                row = []
            if len(row) != 3 or not np.all(np.isfinite(row)):
                raise InputError(f"expected 'x y z' or 'x,y,z' in metres, got {line.strip()!r}", args.positions,
                                 number)
            if max(map(abs, row)) > MAX_COORDINATE:
                raise InputError(f"expected coordinates within ±{MAX_COORDINATE:g} m, got {line.strip()!r}",
                                 args.positions, number)
            rows.append(row)
        if not rows:
            raise InputError("expected one 'x y z' line per drone, found none", args.positions)
        return np.array(rows), [str(i + 1) for i in range(len(rows))], args.localisation or DEFAULT_LOCALISATION
    if args.drones is None:
        raise InputError("give --drones N, --positions FILE, --scene S.yaml or --bundle BUNDLE")
    n = args.drones
    return (np.column_stack([0.5 * np.arange(n), np.zeros(n), np.zeros(n)]), [str(i + 1) for i in range(n)],
            args.localisation or DEFAULT_LOCALISATION)


def _faults(args: argparse.Namespace, names: list[str]) -> Faults:
    from sim.faults import Faults

    silence = dict(_named(s, "--silence", 1, names) for s in args.silence)
    vbat = dict(_named(s, "--vbat", 1, names) for s in args.vbat)
    offsets = dict(_named(s, "--offset", 3, names) for s in args.offset)
    for i, (t,) in silence.items():
        if t < 0:
            raise InputError(f"--silence {names[i]}@{t:g}: expected seconds >= 0")
    for i, (v,) in vbat.items():
        if not 0 <= v <= MAX_VBAT:
            raise InputError(f"--vbat {names[i]}@{v:g}: expected volts in 0..{MAX_VBAT:g}")
    for i, off in offsets.items():
        if max(map(abs, off)) > MAX_OFFSET:
            raise InputError(f"--offset {names[i]}@…: expected each of DX,DY,DZ within ±{MAX_OFFSET:g} m")
    return Faults(
        silence={i: v[0] for i, v in silence.items()},
        packet_loss=args.loss,
        vbat={i: v[0] for i, v in vbat.items()},
        start_offset={i: (v[0], v[1], v[2]) for i, v in offsets.items()},
        lose_start=frozenset(_drone(name, "--lose-start", names) for name in args.lose_start),
    )


def run(args: argparse.Namespace) -> int:
    if args.drones is not None and not 1 <= args.drones <= MAX_DRONES:
        raise InputError(f"--drones: expected 1..{MAX_DRONES}, got {args.drones}")
    if args.noise is not None and (not args.noise >= 0 or args.noise > MAX_NOISE):
        raise InputError(f"--noise: expected metres >= 0 (at most {MAX_NOISE:g}), got {args.noise}")
    if not 0 <= args.loss < 1:
        raise InputError(f"--loss: expected a probability in [0, 1), got {args.loss}")
    if not 0 <= args.seed < 2**32:
        raise InputError(f"--seed: expected 0..{2**32 - 1}, got {args.seed}")
    positions, names, localisation = _positions(args)
    if args.drones is not None:
        if args.drones > len(positions):
            raise InputError(f"--drones {args.drones} but only {len(positions)} start positions")
        positions, names = positions[: args.drones], names[: args.drones]
    if not 1 <= args.port <= 65536 - len(positions):
        raise InputError(f"--port: expected 1..{65536 - len(positions)} for {len(positions)} drones, got {args.port}")
    faults = _faults(args, names)
    from sim.server import SimSwarm

    try:
        faults.check(len(positions))
        swarm = SimSwarm(positions=positions, base_port=args.port, host=args.host, noise=args.noise,
                         localisation=localisation, seed=args.seed, faults=faults)
        swarm.start()
    except (OSError, OverflowError) as exc:  # the Faults and the swarm raise InputError themselves
        raise InputError(f"{exc}; choose another --port" if isinstance(exc, OSError) else str(exc)) from None
    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.json:
            print(json.dumps({"uris": swarm.uris, "names": names}), flush=True)
        else:
            for uri in swarm.uris:
                print(uri, flush=True)
        warned = False
        while not stop.wait(0.2):
            if not warned and (warned := swarm.lag().matters):  # once, as it happens: it may run for hours
                print("mapfly sim: warning: running behind real time (a busy machine); the figures come at the "
                      "end", file=sys.stderr, flush=True)
    finally:
        swarm.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    lag = swarm.lag()
    print(f"mapfly sim: stopped {len(swarm.uris)} drones", file=sys.stderr)
    if lag.matters:
        print(f"mapfly sim: warning: {lag.describe()}", file=sys.stderr)
    return exitcodes.OK

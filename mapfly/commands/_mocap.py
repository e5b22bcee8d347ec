"""`--mocap TYPE[:HOST]` of the flying commands: which motion-capture system streams to the drones."""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from core.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from uploader.mocap import MocapStream

#: uploader.mocap.LIBRARY_TYPES plus the simulator's; uploader.mocap.LOST_AFTER (s).
MOCAP_TYPES = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "nokov", "vrpn", "motionanalysis",
               "fzmotion", "mock", "sim")
MOCAP_LOST_AFTER = 0.25


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """--mocap, --mocap-pose, --mocap-lost."""
    parser.add_argument("--mocap", metavar="TYPE[:HOST]",
                        help="stream each drone's rigid body from motion capture to it as external position, from "
                        "connect to motors off (the motioncapture library, as Crazyswarm2: "
                        f"{', '.join(MOCAP_TYPES[:-2])}; mock: fixed bodies on the pads, --dry-run only; sim: the "
                        "simulated drones' true poses, 0.5 mm noise, 10 ms latency, with --sim). Bodies are matched "
                        "by name (robot name, drone name), else by nearest position to where each drone should sit")
    parser.add_argument("--mocap-pose", action="store_true",
                        help="send the body's orientation too (extpose) rather than its position (extpos)")
    parser.add_argument("--mocap-lost", type=float, default=MOCAP_LOST_AFTER, metavar="S",
                        help="a flying drone whose body is unseen this long (s) lands everyone "
                        "(default %(default)s)")


def check(args: argparse.Namespace) -> tuple[str, str | None] | None:
    """The parsed --mocap (type, host), or None; InputError for a mistake, before any radio traffic."""
    if args.mocap is None:
        if args.mocap_pose:
            raise InputError("--mocap-pose: goes together with --mocap")
        return None
    from uploader.mocap import parse_spec

    try:
        kind, host = parse_spec(args.mocap)
    except ValueError as exc:
        raise InputError(f"--mocap: {exc}") from None
    if not 0 < args.mocap_lost <= 5:
        raise InputError(f"--mocap-lost: expected 0..5 s, got {args.mocap_lost}")
    sim = bool(getattr(args, "sim", False))
    if kind == "sim" and not sim:
        raise InputError("--mocap sim: goes together with --sim")
    if kind == "mock" and not getattr(args, "dry_run", False):
        raise InputError("--mocap mock: its bodies never move, so it cannot fly a drone; only with --dry-run")
    if kind not in ("sim", "mock"):
        if sim:
            raise InputError(f"--mocap {kind}: simulated drones are seen by --mocap sim")
        try:
            import motioncapture  # noqa: F401
        except ImportError:
            raise InputError(f"--mocap {kind}: needs the motioncapture library (pip install 'mapfly[mocap]')") from None
    return kind, host


def open_stream(spec: tuple[str, str | None], args: argparse.Namespace, names: Sequence[str],
                bodies: Mapping[str, Sequence[str]], pads: np.ndarray, sim: Any = None,
                untracked: Sequence[str] = ()) -> MocapStream:
    """The stream for --mocap: the simulated swarm's poses (sim), fixed bodies on `pads` (mock) or a real system."""
    from uploader.mocap import LibrarySource, MocapSource, MocapStream, mock_config

    kind, host = spec
    source: MocapSource
    if kind == "sim":
        from sim.mocap import SimMocap

        source = SimMocap(sim, [next(iter(bodies.get(n, ())), n) for n in names])
    elif kind == "mock":
        source = LibrarySource("mock", mock_config(
            {next(iter(bodies.get(n, ())), n): pad for n, pad in zip(names, pads, strict=True)}))
    else:
        from uploader.errors import PreflightError

        config = {"hostname": host} if host else {}
        try:
            source = LibrarySource(kind, config)
        except RuntimeError as exc:  # the system is not there: nothing connected, nothing flew
            raise PreflightError({n: f"motion capture {kind}: {exc}" for n in names}) from None
    return MocapStream(source, names=bodies, pose=args.mocap_pose, lost_after=args.mocap_lost, untracked=untracked)

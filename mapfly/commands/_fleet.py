"""Which drones a flying command talks to, from --uris, --crazyflies, --sim or the bundle, and what the lab's
crazyflies.yaml adds: where each drone sits, its firmware parameters, battery limits and rigid body names."""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from core.errors import InputError

logger = logging.getLogger("mapfly.fleet")


def add_arguments(parser: argparse.ArgumentParser, sim: bool = True) -> None:
    """--uris, --crazyflies (and --sim) as one exclusive group."""
    who = parser.add_mutually_exclusive_group()
    who.add_argument("--uris", nargs="+", metavar="URI", help="one cflib URI per drone, in bundle order")
    who.add_argument("--crazyflies", metavar="crazyflies.yaml",
                     help="Crazyswarm2 robot file: drones by robot name (NAME or cfNAME), else by the nearest "
                     "initial_position to where each should sit; initial_position is where it sits, the robot's "
                     "firmware_params (all < type < robot) are set and read back before take-off, the type's "
                     "battery limits apply; keys mapfly does not use are printed as warnings")
    if sim:
        who.add_argument("--sim", action="store_true", help="start simulated drones at the bundle's start positions")


@dataclass
class Fleet:
    """Per bundle drone (by name): URI, and from crazyflies.yaml where it sits, its parameters, its rigid body
    names and whether motion capture tracks it; the battery limits (V) of its types."""

    uris: dict[str, str]
    pads: Any = None  # (n, 3) in bundle order, or None: planned
    params: dict[str, Any] = field(default_factory=dict)
    bodies: dict[str, list[str]] = field(default_factory=dict)
    untracked: list[str] = field(default_factory=list)
    min_battery: float | None = None
    flight_battery: float | None = None
    localisation: str | None = None  # the positioning system crazyflies.yaml says they fly with, if it says


def from_args(args: argparse.Namespace, bundle: Any, names: Sequence[str]) -> Fleet:
    """The fleet for the bundle's drones `names` from --crazyflies, --uris or the bundle (not --sim), checked
    before any radio traffic (InputError: file, line, key)."""
    from uploader import map_by_bundle, map_by_order

    if getattr(args, "crazyflies", None):
        return from_crazyflies(args.crazyflies, bundle, names)
    if getattr(args, "uris", None):
        try:
            return Fleet(map_by_order(names, args.uris))
        except InputError as exc:
            raise InputError(f"--uris: {exc}") from None
    return Fleet(map_by_bundle(bundle))


def from_crazyflies(path: str, bundle: Any, names: Sequence[str]) -> Fleet:
    """The fleet from a crazyflies.yaml (uploader.crazyflies), its ignored keys logged as warnings."""

    from compiler.pads import bundle_pads
    from uploader.crazyflies import load_config, positioning
    from uploader.mapping import map_robots

    config = load_config(path)
    for line in config.ignored:
        logger.warning(line)
    planned = bundle_pads(bundle).pads
    robots = map_robots(names, config, planned)
    fleet = _robots_fleet([robots[n] for n in names], names, planned)
    fleet.localisation = positioning(config, [robots[n] for n in names])
    return fleet


def given_pads(fleet: Fleet | None, names: Sequence[str]) -> Any:
    """The fleet's pads (where crazyflies.yaml says the robots sit) as `compiler.pads.GivenPads`, or None."""
    from compiler.pads import GivenPads

    return None if fleet is None or fleet.pads is None else GivenPads.at(names, fleet.pads)


def _robots_fleet(robots: Sequence[Any], names: Sequence[str] | None = None, planned: Any = None) -> Fleet:
    """The fleet of these robots (as drones `names`, default the robots' names): where they sit (initial_position,
    else `planned`; None if neither), parameters, body names, untracked types, the strictest battery limits."""
    import numpy as np

    names = list(names) if names is not None else [r.name for r in robots]
    pads = None
    if any(r.initial_position is not None for r in robots) and (
            planned is not None or all(r.initial_position is not None for r in robots)):
        pads = np.array([r.initial_position if r.initial_position is not None else planned[i]
                         for i, r in enumerate(robots)], dtype=float)
    warn = [r.type.voltage_warning for r in robots if r.type is not None and r.type.voltage_warning is not None]
    crit = [r.type.voltage_critical for r in robots if r.type is not None and r.type.voltage_critical is not None]
    return Fleet({n: r.uri for n, r in zip(names, robots, strict=True)}, pads,
                 {n: r.params for n, r in zip(names, robots, strict=True)},
                 {n: [r.name] for n, r in zip(names, robots, strict=True)},
                 [n for n, r in zip(names, robots, strict=True) if r.type is not None and not r.type.mocap],
                 max(warn) if warn else None, max(crit) if crit else None)


def add_target_arguments(parser: argparse.ArgumentParser) -> None:
    """[BUNDLE] with --uris or --crazyflies: the drones a daily command talks to."""
    parser.add_argument("bundle", metavar="BUNDLE", nargs="?",
                        help="a bundle folder: its drones (URIs from the bundle, --uris or --crazyflies)")
    add_arguments(parser, sim=False)


def targets(args: argparse.Namespace) -> tuple[list[str], Fleet, Any]:
    """(drone names, fleet, bundle or None) for [BUNDLE] [--uris | --crazyflies]: a bundle's drones, else every
    enabled robot of crazyflies.yaml, else the URIs given (named by their position, 1…)."""
    if args.bundle is not None:
        from formats.bundle import read_bundle

        bundle = read_bundle(args.bundle)
        names = [d.name for d in bundle.drones]
        return names, from_args(args, bundle, names), bundle
    if args.crazyflies:
        from uploader.crazyflies import load_config

        config = load_config(args.crazyflies)
        for line in config.ignored:
            logger.warning(line)
        robots = [r for r in config.robots.values() if r.enabled]
        if not robots:
            raise InputError("no enabled robot", args.crazyflies)
        return [r.name for r in robots], _robots_fleet(robots), None
    if args.uris:
        from uploader.mapping import map_by_order

        names = [str(i + 1) for i in range(len(args.uris))]
        try:
            return names, Fleet(map_by_order(names, args.uris)), None
        except InputError as exc:
            raise InputError(f"--uris: {exc}") from None
    raise InputError("expected a BUNDLE, --uris or --crazyflies: which drones?")


def limits(fleet: Fleet) -> Any:
    """The preflight limits with the fleet's battery limits: take-off needs the types' voltage_warning (at least
    the default 3.8 V at rest), a drone under its types' voltage_critical in flight fails."""
    import dataclasses

    from uploader.preflight import PreflightLimits

    lim = PreflightLimits()
    if fleet.min_battery is not None:
        lim = dataclasses.replace(lim, min_battery=max(lim.min_battery, fleet.min_battery))
    if fleet.flight_battery is not None:
        lim = dataclasses.replace(lim, flight_battery=fleet.flight_battery)
    return lim

"""The preflight of a connected swarm, step by step: firmware parameters checked against the drones' TOCs, then per
drone (in parallel, `Swarm.each`) memory, motion capture, parameters set and read back, the estimate converged,
battery, at its start or pad; then the take-off, move to start, moves to the landing spots and landing checked
pairwise with the drones' ellipsoids. The checks themselves are pure (`uploader.preflight`, `compiler.verticals`)."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import numpy as np

from compiler.verticals import Planned, Uncertainty, judge_verticals
from core.errors import InputError
from uploader import preflight
from uploader.crazyflies import TRIGGERS, FirmwareParam
from uploader.errors import LinkError, PreflightError
from uploader.link import HEALTH_WINDOW
from uploader.mocap import MocapStream
from uploader.observer import Observer
from uploader.options import FlightOptions
from uploader.protocol import DroneLink
from uploader.results import REFUSED
from uploader.swarm import Drone, Refused, Swarm, mean_position
from uploader.upload import FORMATS

#: s of state samples averaged into where a drone sits (the estimate's white noise, cm per sample, averages out)
PAD_AVERAGE = 0.5


def check_params(swarm: Swarm, params: Mapping[str, Sequence[FirmwareParam]]) -> None:
    """Every firmware parameter to set exists on its drone and takes its value (the drones' TOCs, which arrived
    at connection: no radio traffic); else an InputError naming the file, the line and the parameter."""
    for d in swarm.drones:
        for p in params.get(d.name, ()):
            problem = swarm.link(d).param_problem(p.name, p.value)
            if problem is not None:
                raise InputError(f"firmware_params {p.name} for drone {d.name} ({d.uri}): {problem}", p.file,
                                 p.line)


def set_params(d: Drone, link: DroneLink, params: Sequence[FirmwareParam], observer: Observer) -> None:
    """Set the drone's firmware parameters (each confirmed by its echo), then read each back from the drone."""
    for p in params:
        link.set_param(p.name, p.value)
    for p in params:
        if p.name in TRIGGERS:
            continue
        back = float(link.read_param(p.name))
        if not np.isclose(back, p.value, rtol=1e-6, atol=1e-9):
            raise Refused(f"firmware parameter {p.name} reads back {back:g} after setting {p.value:g}")
    if params:
        observer.status(d.name, f"{len(params)} firmware parameters set and read back")


def check_drone(d: Drone, link: DroneLink, pad: np.ndarray, options: FlightOptions, mocap: MocapStream | None,
                params: Sequence[FirmwareParam], observer: Observer) -> None:
    """One drone's preflight (`Refused` with the first problem): memory and format, motion capture at rest, its
    parameters, the estimate reset and converged, battery, motion capture agreeing, at its start (or pad, unless
    goto_start); then where it sits is averaged into `d.sits_at`."""
    lim = options.limits
    problem = preflight.memory_problem(len(d.plan.data), d.plan.n_pieces, d.plan.format, link.trajectory_memory_size)
    if problem is None and d.plan.format not in FORMATS:
        problem = f"unknown trajectory format {d.plan.format!r}"
    if problem is None and mocap is not None:
        problem = mocap.rest_problem(d.name, pad, lim.start_tolerance)
    if problem is not None:
        raise Refused(problem)
    set_params(d, link, params, observer)
    if options.reset_estimator:
        observer.status(d.name, "resetting the position estimate")
        link.set_param("kalman.resetEstimation", 1)
        link.set_param("kalman.resetEstimation", 0)
        time.sleep(HEALTH_WINDOW * 0.1)  # a fresh window of variances after the reset
    observer.status(d.name, "waiting for the position estimate")
    deadline = time.monotonic() + options.converge_timeout
    while (problem := preflight.estimate_problem(link.health, HEALTH_WINDOW, lim)) is not None:
        if time.monotonic() > deadline:
            raise Refused(f"{problem} after {options.converge_timeout:g} s")
        if link.lost:
            raise LinkError(link.uri, f"link lost: {link.lost}")
        time.sleep(0.05)
    if not np.all(np.isfinite(link.state[1])):
        raise Refused("no state estimate received")
    problem = preflight.battery_problem(link.health, lim)
    if problem is None and mocap is not None:
        problem = mocap.agree_problem(d.name, mean_position(link, PAD_AVERAGE))
    if problem is None and not options.goto_start:
        start = np.asarray(d.plan.start, float)
        what = "start" if np.allclose(pad[:2], start[:2]) else "pad"
        problem = preflight.start_problem(link.state[1][:3], pad, lim, what)
    if problem is not None:
        raise Refused(problem)
    d.sits_at = mean_position(link, PAD_AVERAGE)
    observer.status(d.name, "preflight passed")


def check_verticals(swarm: Swarm, pads: np.ndarray, sat: np.ndarray, landings: np.ndarray, need: Uncertainty
                    ) -> None:
    """Judge take-off, the move to start, the move to above the landing spots and the landing with the planned pads
    and landing spots (n, 3), the estimates of where the drones sit (`sat`, n × 3) and the uncertainty `need`
    together (`compiler.verticals.judge_verticals`); refuse (PreflightError saying which of them refused, the
    pair and the figures) what is not safe."""
    drones = swarm.drones
    starts = np.array([np.asarray(d.plan.start[:3], float) for d in drones])
    goals = np.array([np.asarray(d.plan.goal[:3], float) for d in drones])
    radii = np.array([np.asarray(d.plan.body_radii, float) for d in drones])
    refusal = judge_verticals(Planned(pads, starts, goals, landings, radii), sat, need)
    if refusal is not None:
        a, b = swarm.drones[refusal.a], swarm.drones[refusal.b]
        why = refusal.describe(a.name, b.name)
        for d in (a, b):
            d.outcome, d.reason = REFUSED, why
            swarm.observer.status(d.name, f"refused: {why}")
        raise PreflightError({a.name: why, b.name: why})

"""Bad arguments to the public library functions raise the project's errors at the call (ARCHITECTURE.md: every
error mapfly raises on purpose is a MapflyError): InputError naming the argument, never ValueError or TypeError."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from analysis.metrics import polyline_distance
from compiler import compile_schedule
from core.errors import InputError, MapflyError
from core.model import CRAZYFLIE_BODY, Action, Agent, Problem, Roadmap, Schedule
from core.trajectory import Trajectory
from formats.boox import load_problem
from mapf.planning import plan
from sim.fastforward import fly
from sim.faults import Faults
from sim.localisation import preset
from sim.server import SimSwarm
from sim.swarm import Swarm
from uploader.flight import FlightOptions
from uploader.preflight import PreflightLimits

BOOX = Path(__file__).parents[1] / "data" / "boox"


def _schedule() -> Schedule:
    rm = Roadmap(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]), np.array([[0, 1]]))
    pb = Problem(rm, (Agent("1", 0, 1, 1.0, CRAZYFLIE_BODY, 0.15),))
    return Schedule(pb, ((Action(0, 1, 0.0, 1.0),),))


def _trajectory() -> Trajectory:
    ctrl = np.zeros((1, 4, 8))
    ctrl[0, 0] = np.linspace(0.0, 1.0, 8)
    return Trajectory.from_bezier(ctrl, np.array([1.0]))


def _problem() -> Problem:
    return load_problem(BOOX / "grid_4x4.mapR", BOOX / "grid_4x4_k4.kruR")


#: call → what the message must say (the argument and what was expected)
CASES: dict[str, tuple[Callable[[], object], str]] = {
    "compile_schedule(mode='x')": (lambda: compile_schedule(_schedule(), mode="x"), "mode: expected"),
    "compile_schedule(tube=0)": (lambda: compile_schedule(_schedule(), tube=0.0), "tube: expected"),
    "compile_schedule(iterations=-1)": (lambda: compile_schedule(_schedule(), iterations=-1), "iterations: expected"),
    "compile_schedule(workers=0)": (lambda: compile_schedule(_schedule(), workers=0), "workers: expected"),
    "compile_schedule(margin=-1)": (lambda: compile_schedule(_schedule(), margin=-1.0), "margin: expected"),
    "Trajectory.eval(order=9)": (lambda: _trajectory().eval(0.5, 9), "order: expected"),
    "FlightOptions(log_rate=0)": (lambda: FlightOptions(log_rate=0), "log_rate: expected"),
    "FlightOptions(on_fault='x')": (lambda: FlightOptions(on_fault="x"), "on_fault: expected"),
    "FlightOptions(start_mode='x')": (lambda: FlightOptions(start_mode="x"), "start_mode: expected"),
    "FlightOptions(group=0)": (lambda: FlightOptions(group=0), "group, trajectory_id: expected"),
    "FlightOptions(close_timeout=0)": (lambda: FlightOptions(close_timeout=0.0), "close_timeout: expected"),
    "PreflightLimits(silence=0)": (lambda: PreflightLimits(silence=0), "PreflightLimits: expected"),
    "plan(algorithm='x')": (lambda: plan(_problem(), algorithm="x"), "unknown algorithm 'x': expected"),
    "plan(timeout=0)": (lambda: plan(_problem(), timeout=0), "timeout: expected"),
    "plan(margin=-1)": (lambda: plan(_problem(), margin=-1.0), "margin: expected"),
    "polyline_distance(no vertices)": (lambda: polyline_distance(np.zeros((1, 3)), np.zeros((0, 3))),
                                       "vertices: expected"),
    "Swarm(no positions)": (lambda: Swarm(np.zeros((0, 3))), "positions: expected"),
    "Faults(packet_loss=1.5)": (lambda: Faults(packet_loss=1.5), "packet_loss: expected"),
    "Swarm(faults on drone 5 of 2)": (lambda: Swarm(np.zeros((2, 3)), faults=Faults(silence={5: 1.0})),
                                      "silence names drone"),
    "preset('gps')": (lambda: preset("gps"), "choose from"),
    "Localisation.with_noise(-1)": (lambda: preset("mocap").with_noise(-1.0), "noise: expected"),
    "SimSwarm(n=0)": (lambda: SimSwarm(n=0), "n: expected"),
    "fastforward.fly(2 plans, 1 drone)": (lambda: fly([[], []], np.zeros((1, 3))), "plan: 2 command lists"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_argument_raises_the_projects_input_error(case: str) -> None:
    call, message = CASES[case]
    with pytest.raises(InputError, match=message) as err:
        call()
    assert isinstance(err.value, MapflyError) and not isinstance(err.value, ValueError | TypeError)

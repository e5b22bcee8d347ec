"""The take-off's abort contingency in the flight (`uploader.ascent`), against the in-memory fake swarm: planned
and verified at take-off from where the drones sit, refused when not safe, flown by an abort before the
trajectories."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from _fakelink import FAST, FakeBundle, FakeSwarm

from core.model import Box, Limits, Pad, Scene
from sim.commands import GoTo
from uploader import Flight, PreflightError, ascent, contingency
from uploader.stages import BACK_ABOVE_PADS, MOVE_TO_START
from uploader.timeline import abort_plan, ascent_times, plan_flight


@dataclasses.dataclass(frozen=True)
class _Compiled(FakeBundle):
    """A fake bundle with the limits a compiled one carries in its manifest."""

    manifest: object = dataclasses.field(default_factory=lambda: SimpleNamespace(limits=Limits()))


def _bundle(starts: list[list[float]], pads: list[list[float]]) -> _Compiled:
    """Drones hovering 0.3 s at their starts, taking off from the scene's shared `pads`."""
    scene = Scene(Box(np.zeros(3), np.array([3.0, 3.0, 2.0])), (), pads=tuple(Pad(np.array(p, float)) for p in pads))
    fake = FakeBundle.moves(np.array(starts, float), np.array(starts, float), scene=scene, margin=0.03)
    return _Compiled(fake.drones, fake.duration, fake.scene, fake.margin)


def _flight(bundle: FakeBundle, swarm: FakeSwarm, **options: object) -> Flight:
    return Flight(bundle, swarm.uris, dataclasses.replace(FAST, **options), link_factory=swarm.factory)


def test_a_take_off_whose_abort_is_not_safe_is_refused_at_the_preflight() -> None:
    """Drone 2 moves to its start where drone 1 sits atop its climb: safe while both fly together (the checked
    take-off), not if drone 1 were lost then and never moved on."""
    bundle = _bundle([[2.5, 1.5, 1.0], [1.5, 1.5, 1.0]], [[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    swarm = FakeSwarm(bundle)
    with _flight(bundle, swarm) as flight:
        flight.connect()
        with pytest.raises(PreflightError, match=r"take-off and move-to-start abort contingency not safe at t = -"):
            flight.preflight()  # where the drones sit is known: before anything is uploaded
    assert not any({"takeoff", "write"} & set(swarm.commands(i)) for i in range(2))
    assert "--unsafe-aborts" in (flight.drones[0].reason or flight.drones[1].reason or "")


def test_an_abort_during_the_move_to_start_brakes_on_its_path_and_lands_on_its_pad() -> None:
    bundle = _bundle([[2.0, 1.5, 1.0], [1.0, 1.5, 1.0]], [[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    swarm = FakeSwarm(bundle)
    statuses: list[tuple[str, str]] = []
    flight = _flight(bundle, swarm)

    class Stop(Exception):
        pass

    def status(name: str, text: str) -> None:
        statuses.append((name, text))
        if text == "moving to start" and name == "2":
            raise Stop

    flight.observer = flight.swarm.observer = SimpleNamespace(status=status, upload=lambda *a: None)  # type: ignore[assignment]
    with pytest.raises(Stop), flight:
        flight.connect()
        flight.preflight()
        flight.upload()
        flight.takeoff()
        flight.move_to_start()
    assert flight.ascent is not None and flight.ascent.check.ok
    for i, pad in enumerate(np.array([[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])):
        names = swarm.commands(i)
        after = names[names.index("takeoff") + 1:]
        assert after.count("go_to") == 3, names  # its move to start, its brake, back above its pad
        assert (str(i + 1), "braking") in statuses
        assert np.allclose(swarm.drones[i].at(0.0)[:2], pad[:2], atol=0.01)  # down on its pad
        assert swarm.drones[i].height() < 0.1


def test_the_abort_instant_follows_the_take_off_as_sent_not_the_clock() -> None:
    """An abort while the PC is late sending the move to start flies an instant at rest atop the climbs; once the
    move went out (late), the plan's clock runs from it."""
    bundle = _bundle([[2.0, 1.5, 1.0], [1.0, 1.5, 1.0]], [[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    plan = ascent.plan(bundle, np.array([[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]]), 2.0, 2.0, 0.5)
    assert plan is not None and plan.check.ok and (plan.rest_from, plan.move_at) == (2.0, 2.5)
    times = plan.contingency.times
    k, origin = plan.instant(1.0, None, 0.03)  # climbing, on time
    assert origin == 0.0 and times[k] == pytest.approx(1.2)
    k, origin = plan.instant(4.0, None, 0.03)  # 1.5 s late sending the move: still atop the climbs
    assert origin == 0.0 and 2.0 <= times[k] <= 2.5
    k, origin = plan.instant(4.0, 0.5, 0.03)  # the move went out 1 s late, 0.5 s ago
    assert origin == pytest.approx(1.0) and times[k] == pytest.approx(3.2)


def test_drones_not_on_their_planned_pads_get_the_take_off_verified_again() -> None:
    """The drones sit 0.3 m off the pads the contingency was planned for, where drone 2's move to start crosses
    drone 1's climb: verified again from where they sit at the preflight, and refused."""
    bundle = _bundle([[2.0, 1.5, 1.0], [1.0, 1.5, 1.0]], [[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    swarm = FakeSwarm(bundle)
    swarm.drones[1].position = np.array([0.2, 1.5, 0.0])
    swarm.drones[0].position = np.array([1.2, 1.5, 0.0])
    with _flight(bundle, swarm, limits=dataclasses.replace(FAST.limits, start_tolerance=0.5)) as flight:
        flight.connect()
        assert flight.ascent is not None and flight.ascent.check.ok  # on the pads planned
        with pytest.raises(PreflightError, match=r"take-off and move-to-start abort contingency not safe"):
            flight.preflight()
    assert flight.ascent is not None and np.allclose(flight.ascent.pads[:, 0], [1.2, 0.2])


def test_the_fast_forward_abort_before_the_trajectories_flies_the_take_offs_contingency() -> None:
    """The plan the fast-forward flight flies (`uploader.timeline.abort_plan`), aborted during the move to start,
    sends the take-off contingency's instant (brake onto its own move, back above its pad), as `Flight.abort`
    flies it, not the unchecked move back above the pads."""
    bundle = _bundle([[2.0, 1.5, 1.0], [1.0, 1.5, 1.0]], [[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    pads = np.array([[1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    starts = np.array([d.start for d in bundle.drones], float)
    options = ascent.with_bundle_limits(FAST, bundle)
    times = ascent_times(pads, starts, options)
    climb = ascent.plan(bundle, pads, *times, options.settle)
    assert climb is not None and climb.check.ok
    plan = plan_flight(pads, starts, starts, pads, bundle.duration, options, times)
    move = plan.step(MOVE_TO_START)
    assert move is not None
    at = move.at + 0.4  # s since motors on, during the move
    aborted = abort_plan(plan, None, at - plan.t0, pads, starts, options, climb.contingency)
    k = contingency.instant(climb.contingency, at, lost=False)
    expected: list[list[GoTo]] = [[], []]
    for m in contingency.moves(climb.contingency, k):
        x, y, z = (float(v) for v in m.target)
        expected[m.drone].append(GoTo(m.at, x, y, z, 0.0, m.duration))
    sent = [[c for c in own if isinstance(c, GoTo) and c.t >= at] for own in aborted.commands()]
    assert sent == expected and all(sent)
    assert aborted.step(BACK_ABOVE_PADS) is None

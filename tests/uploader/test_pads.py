"""Pads and landing spots (`compiler.pads`): the compile's margin kept in take-off and landing, pads named by the
scene or another source, two drones never on one pad."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _fakelink import FAST, FakeBundle, FakeSwarm

from compiler.pads import GivenPads, PadDrones, bundle_pads, plan_pads
from compiler.verticals import stage_separation
from core.bodies import separation_radii
from core.model import Box, Pad, Scene
from uploader import Flight, PreflightError

BODY = np.array([0.12, 0.12, 0.3])  # a Crazyflie: two side by side touch 0.24 m apart
#: Drone 2 starts 0.25 m beside drone 1 and a metre higher: their columns are 1.04 apart, 0.93 with a 3 cm margin.
SIDE = np.array([[1.0, 1.0, 0.5], [1.25, 1.0, 1.5]])


def _pads(starts: np.ndarray, margin: float, scene: Scene | None = None, given: GivenPads | None = None,
          goals: np.ndarray | None = None):
    n = len(starts)
    return plan_pads(PadDrones(starts, starts if goals is None else goals, np.tile(BODY, (n, 1)), np.full(n, 0.15)),
                     scene, margin, given=given)


def _climb_separation(pads: np.ndarray, starts: np.ndarray, margin: float) -> float:
    tops = np.column_stack([pads[:, :2], starts[:, 2]])
    return stage_separation(pads[None], tops[None], np.tile(BODY, (len(pads), 1)), margin)[0]


def test_the_take_off_keeps_the_compiles_margin_between_drones() -> None:
    """Side-by-side columns 0.25 m apart are safe without a margin, not with 3 cm: drone 2 then gets a pad
    farther away, and its climb keeps the grown envelope."""
    bare = _pads(SIDE, 0.0)
    assert bare.problem is None and np.allclose(bare.pads[:, :2], SIDE[:, :2])
    kept = _pads(SIDE, 0.03)
    assert kept.problem is None and np.allclose(kept.pads[0, :2], SIDE[0, :2])
    assert not np.allclose(kept.pads[1, :2], SIDE[1, :2])
    assert _climb_separation(kept.pads, SIDE, 0.03) >= 1 - 5e-3
    assert _climb_separation(bare.pads, SIDE, 0.03) < 0.95  # what the margin-less pads would have flown


def test_the_pads_keep_the_margin_from_the_obstacles() -> None:
    """A box 0.16 m from below the start: clear for the 0.15 m obstacle sphere, not with a 3 cm margin."""
    start = np.array([[1.0, 1.0, 1.0]])
    scene = Scene(Box([0, 0, 0], [3, 3, 2.5]), (Box([1.16, 0.5, 0.0], [1.5, 1.5, 0.5]),))
    assert np.allclose(_pads(start, 0.0, scene).pads[0, :2], [1.0, 1.0])
    moved = _pads(start, 0.03, scene).pads[0]
    assert not np.allclose(moved[:2], [1.0, 1.0])
    assert Box([1.16, 0.5, 0.0], [1.5, 1.5, 0.5]).distance(moved[None])[0] >= 0.18 - 1e-9


def test_the_flight_refuses_a_take_off_inside_the_margin() -> None:
    """Drones standing below their starts, 0.25 m apart, with --goto-start: a bundle compiled with 3 cm of
    margin is refused naming the pair; the same drones with no margin take off."""
    for margin, refused in ((0.03, True), (0.0, False)):
        bundle = FakeBundle.moves(SIDE, SIDE + np.array([0.0, 0.5, 0.0]), margin=margin)
        swarm = FakeSwarm(bundle)
        for drone, start in zip(swarm.drones, SIDE, strict=True):
            drone.position = np.array([start[0], start[1], 0.0])
        with Flight(bundle, swarm.uris, dataclasses.replace(FAST, goto_start=True),
                    link_factory=swarm.factory) as flight:
            flight.connect()
            if refused:
                with pytest.raises(PreflightError, match=r"take-off not safe by the estimates: they put drones 1 and "
                                   r"2 0\.25 m apart, under the 0\.27 m they need \(envelopes 0\.24 m \+ the 0\.03 m "
                                   r"margin − the 0\.00 m"):
                    flight.preflight()
            else:
                flight.preflight()


def test_a_landing_keeps_the_margin() -> None:
    """Goals side by side as SIDE: drone 2 lands on a spot away from below its goal only with the margin."""
    goals = SIDE
    starts = SIDE + np.array([3.0, 0.0, 0.0])
    assert np.allclose(_pads(starts, 0.0, goals=goals).landings[1, :2], goals[1, :2])
    kept = _pads(starts, 0.03, goals=goals)
    assert kept.problem is None and not np.allclose(kept.landings[1, :2], goals[1, :2])


def test_given_pads_are_used_and_refused_when_unsafe() -> None:
    """A pad named for a drone (from any source) is where it takes off; one inside another's column is refused
    naming the drone and its pad."""
    given = GivenPads({"2": np.array([2.0, 0.4, 0.0])})
    pads = _pads(SIDE, 0.03, given=given)
    assert pads.problem is None and np.allclose(pads.pads[1], [2.0, 0.4, 0.0])
    bad = _pads(SIDE, 0.03, given=GivenPads({"1": np.array([1.25, 1.0, 0.0]), "2": np.array([1.25, 1.0, 0.0])}))
    assert bad.problem is not None and bad.problem[0] == 1 and bad.problem[1].startswith("its pad (1.25, 1, 0)")


def test_a_scene_pad_list_is_where_drones_take_off_and_land() -> None:
    """With a `pads:` list every drone without its own pad takes off from a free listed one and every drone lands
    on a free one (its own counts), never two on one; a list too short is refused."""
    spots = [Pad([0.5, 0.5, 0.0]), Pad([1.5, 0.5, 0.0]), Pad([2.5, 0.5, 0.0])]
    scene = Scene(Box([0, 0, 0], [3, 3, 2.5]), (), "", (*spots, Pad([0.5, 2.5, 0.0], "2")))
    starts = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [1.0, 2.0, 1.5]])
    bundle = FakeBundle.moves(starts, starts + np.array([0.0, 0.5, 0.0]), scene=scene)
    pads = bundle_pads(bundle)
    assert pads.problem is None
    listed = np.array([p.position for p in scene.pads])
    assert np.allclose(pads.pads[1], [0.5, 2.5, 0.0])  # its own
    for chosen in (pads.pads, pads.landings):
        assert all(np.any(np.all(np.isclose(listed, p), axis=1)) for p in chosen)
        assert len({tuple(p) for p in chosen}) == 3
    short = dataclasses.replace(scene, pads=spots[:1])
    assert bundle_pads(dataclasses.replace(bundle, scene=short)).problem is not None


def test_the_fake_flight_lands_on_the_listed_pads() -> None:
    """End to end on the fake swarm: the drones stand on listed pads and end on listed pads."""
    scene = Scene(Box([0, 0, 0], [3, 3, 2.5]), (), "", (Pad([0.3, 0.3, 0.0]), Pad([2.7, 0.3, 0.0])))
    starts = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]])
    bundle = FakeBundle.moves(starts, starts + np.array([0.0, 1.0, 0.0]), scene=scene)
    swarm = FakeSwarm(bundle)
    assert {tuple(d.position) for d in swarm.drones} == {(0.3, 0.3, 0.0), (2.7, 0.3, 0.0)}
    with Flight(bundle, swarm.uris, FAST, link_factory=swarm.factory) as flight:
        for step in (flight.connect, flight.preflight, flight.upload, flight.takeoff, flight.move_to_start,
                     flight.start, flight.wait, flight.land):
            step()
    assert flight.result("done", None).ok
    ends = {tuple(np.round(d.position[:2], 3)) for d in swarm.drones}
    assert ends == {(0.3, 0.3), (2.7, 0.3)}


def test_separation_radii_of_the_side_case() -> None:
    """The figures the tests above rest on: 0.25 m side by side is 1.04 of the envelope, 0.93 grown by 3 cm."""
    c = separation_radii(BODY, BODY)[0]
    assert 0.25 / c == pytest.approx(1.0417, abs=1e-3) and 0.25 / (c + 0.03) == pytest.approx(0.9259, abs=1e-3)


def test_a_flight_takes_off_from_pads_given_by_another_source() -> None:
    """`Flight(..., pads=GivenPads(...))` (how crazyflies.yaml's pads plug in): the drone standing on its given
    pad passes the preflight and lands below its goal; standing below its start instead, it is refused as off
    its pad."""
    starts = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]])
    bundle = FakeBundle.moves(starts, starts + np.array([0.0, 0.5, 0.0]))
    given = GivenPads({"2": np.array([2.5, 0.4, 0.0])})
    for on_pad in (True, False):
        swarm = FakeSwarm(bundle)
        if on_pad:
            swarm.drones[1].position = np.array([2.5, 0.4, 0.0])
        with Flight(bundle, swarm.uris, FAST, link_factory=swarm.factory, pads=given) as flight:
            flight.connect()
            if not on_pad:
                with pytest.raises(PreflightError, match=r"drone 2: .* from its pad"):
                    flight.preflight()
                continue
            for step in (flight.preflight, flight.upload, flight.takeoff, flight.move_to_start, flight.start,
                         flight.wait, flight.land):
                step()
        assert flight.result("done", None).ok
        assert np.allclose(swarm.drones[1].position[:2], [2.0, 1.5], atol=1e-3)
        assert flight.result("done", None).drones[1].pad == (2.5, 0.4, 0.0)

"""The flight as data (`uploader.timeline`): one plan of timed commands per drone, stage by stage, that `Flight`,
the fast-forward flight and `analysis` share; aborts cut it where they happen; run.json's timeline reads back as
stages. Pure: no links, no simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from analysis.runs import Run
from core.errors import InputError
from sim.commands import GoTo, Land, StartTrajectory, Stop, Takeoff
from uploader.options import FlightOptions
from uploader.stages import FlightStage as S
from uploader.timeline import abort_plan, plan_flight, send

OPTIONS = FlightOptions()
PADS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
STARTS = np.array([[0.0, 0.6, 0.8], [1.0, 0.0, 0.5]])  # drone 1 climbs straight to its start
GOALS = np.array([[2.0, 0.6, 0.8], [3.0, 0.0, 0.5]])
LANDINGS = np.array([[2.0, 0.6, 0.0], [3.0, 1.0, 0.0]])  # drone 1 lands beside its goal


def test_the_plan_flies_every_stage_in_order_with_the_options_timing() -> None:
    plan = plan_flight(PADS, STARTS, GOALS, LANDINGS, 4.0, OPTIONS)
    assert [s.stage for s in plan.steps] == [S.TAKE_OFF, S.MOVE_TO_START, S.TRAJECTORY, S.TO_LANDING_SPOTS,
                                             S.LANDING, S.DOWN]
    t_up, t_move, settle = OPTIONS.climb_time(0.8), OPTIONS.move_time(0.6), OPTIONS.settle
    assert plan.t0 == pytest.approx(t_up + settle + t_move + settle)
    take_off, move, trajectory, spots, landing, down = plan.steps
    assert [c for own in take_off.commands for c in own] == [Takeoff(0.0, 0.8, t_up), Takeoff(0.0, 0.5, t_up)]
    assert move.commands[0] == (GoTo(t_up + settle, 0.0, 0.6, 0.8, 0.0, t_move),)
    assert trajectory.commands[1] == (StartTrajectory(plan.t0, OPTIONS.trajectory_id),)
    assert trajectory.until == pytest.approx(plan.t0 + 4.0 + settle)
    assert spots.commands[0] == () and spots.commands[1] == (GoTo(trajectory.until, 3.0, 1.0, 0.5, 0.0,
                                                                  OPTIONS.move_time(1.0)),)
    assert plan.stages() == {s.stage: round(s.at - plan.t0, 4) for s in plan.steps}
    assert plan.stages()[S.TRAJECTORY] == 0.0 and plan.stages()[S.TAKE_OFF] == pytest.approx(-plan.t0, abs=1e-4)
    assert landing.commands[0] == (Land(spots.until, 0.0, OPTIONS.land_time(0.8)),)
    assert plan.end == pytest.approx(down.until + settle)


def test_the_motors_are_cut_only_once_the_landing_is_over() -> None:
    """The plan's Stop comes after its drone's landing has ended, nominal or aborted at any stage."""
    plan = plan_flight(PADS, STARTS, GOALS, LANDINGS, 4.0, OPTIONS)
    for p in (plan, *(abort_plan(plan, None, a, PADS, STARTS, OPTIONS) for a in (-2.5, -0.7, 1.0))):
        for own in p.commands():
            land = next(c for c in own if isinstance(c, Land))
            stop = next(c for c in own if isinstance(c, Stop))
            assert stop.t >= land.t + land.duration, (p.stages(), land, stop)


def test_no_drone_moving_to_a_landing_spot_is_no_such_stage() -> None:
    plan = plan_flight(PADS, STARTS, GOALS, np.column_stack([GOALS[:, :2], np.zeros(2)]), 4.0, OPTIONS)
    assert plan.step(S.TO_LANDING_SPOTS) is None
    assert plan.step(S.LANDING).at == plan.step(S.TRAJECTORY).until  # type: ignore[union-attr]


def test_an_abort_cuts_the_plan_where_it_happens() -> None:
    """Taking off: the stages begun, then land where they are; moving to the start: back above the pads at the
    height flown, then land; nothing planned after the abort is sent but the abort's own commands."""
    plan = plan_flight(PADS, STARTS, GOALS, LANDINGS, 4.0, OPTIONS)
    up = abort_plan(plan, None, -plan.t0 + 0.5, PADS, STARTS, OPTIONS)
    assert [s.stage for s in up.steps] == [S.TAKE_OFF, S.LANDING, S.DOWN] and up.t0 == plan.t0
    assert up.step(S.LANDING).at == pytest.approx(0.5)  # type: ignore[union-attr]
    move = plan.step(S.MOVE_TO_START)
    assert move is not None
    at = move.at + 1.0  # halfway to the start
    back = abort_plan(plan, None, at - plan.t0, PADS, STARTS, OPTIONS)
    assert [s.stage for s in back.steps] == [S.TAKE_OFF, S.MOVE_TO_START, S.BACK_ABOVE_PADS, S.LANDING, S.DOWN]
    home = back.step(S.BACK_ABOVE_PADS)
    assert home is not None and home.at == pytest.approx(at)
    go = home.commands[0][0]
    assert isinstance(go, GoTo) and (go.x, go.y, go.z) == pytest.approx((0.0, 0.0, 0.8))  # above its pad, at its height
    cut = [c for s in back.steps[:2] for own in s.commands for c in own]
    assert cut and all(c.t < at for c in cut)


class _Recorder:
    """A high-level commander that records each call."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[object, ...], dict[str, object]]] = []

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return lambda *args, **kw: self.calls.append((name, args, kw))


def test_each_planned_command_is_its_own_call_to_that_drone_alone() -> None:
    hl = _Recorder()
    for c in (Takeoff(0.0, 0.8, 2.0), GoTo(1.0, 1.0, 2.0, 0.8, 0.0, 1.5), Land(3.0, 0.0, 2.5), Stop(6.0)):
        send(hl, c)  # type: ignore[arg-type]
    assert hl.calls == [("takeoff", (0.8, 2.0), {"group_mask": 0, "yaw": 0.0}),
                        ("go_to", (1.0, 2.0, 0.8, 0.0, 1.5), {"group_mask": 0}),
                        ("land", (0.0, 2.5), {"group_mask": 0, "yaw": 0.0}), ("stop", (), {"group_mask": 0})]
    with pytest.raises(TypeError):
        send(hl, StartTrajectory(0.0, 1))  # type: ignore[arg-type]  # the synchronised start is uploader.start's


def test_a_runs_timeline_reads_back_as_stages(tmp_path: Path) -> None:
    """run.json's timeline keys (the same strings since runs first had one) read as FlightStage; a key no flight
    writes is an InputError naming the file."""
    run = Run(tmp_path, {"timeline": {"take-off": -3.2, "trajectory": 0.0, "landing": 7.5}}, None, ())  # type: ignore[arg-type]
    assert run.timeline == {S.TAKE_OFF: -3.2, S.TRAJECTORY: 0.0, S.LANDING: 7.5}
    assert all(isinstance(k, S) for k in run.timeline)
    bad = Run(tmp_path, {"timeline": {"hover": 1.0}}, None, ())  # type: ignore[arg-type]
    with pytest.raises(InputError, match="unknown stage 'hover'") as info:
        _ = bad.timeline
    assert info.value.file == str(tmp_path / "run.json")

"""The planner against the firmware's formulas: take-off profile, time scale, relative start, reverse, hold, land."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest
from cflib.crazyflie.mem import CompressedSegment, CompressedStart, Poly4D

from sim import pptraj
from sim.commands import DefineTrajectory, GoTo, Land, StartTrajectory, Stop, Takeoff, TrajectoryKind
from sim.planner import Planner, State


def _planner(pos=(0.0, 0.0, 0.0), yaw: float = 0.0) -> Planner:
    planner = Planner(bytearray(4096))
    assert planner.tick(0.0, np.array(pos, dtype=float), np.zeros(3), yaw) is None
    return planner


def _at(planner: Planner, t: float) -> pptraj.Flat:
    segment = planner.tick(t, np.zeros(3), np.zeros(3), 0.0)
    assert segment is not None
    flat = pptraj.evaluate_one(segment.coeffs, t - segment.origin)
    planner.remember(flat.pos[0], flat.vel[0], float(flat.yaw[0]))  # as the swarm does after its batched eval
    return flat


def _smoothstep(s: np.ndarray) -> np.ndarray:
    return 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7


def _curve_bytes() -> tuple[bytes, list[Poly4D]]:
    """Two poly4d pieces: a cubic in x then a parabola in y, durations 1.5 s and 2 s."""
    first = Poly4D(1.5, Poly4D.Poly([1, 0.5, 0, 0.1, 0, 0, 0, 0]), Poly4D.Poly([2] + [0] * 7),
                   Poly4D.Poly([1] + [0] * 7), Poly4D.Poly([0.2, 0.1] + [0] * 6))
    x_end = 1 + 0.5 * 1.5 + 0.1 * 1.5**3
    second = Poly4D(2.0, Poly4D.Poly([x_end] + [0] * 7), Poly4D.Poly([2, 0, 0.25] + [0] * 5),
                    Poly4D.Poly([1] + [0] * 7), Poly4D.Poly([0.35] + [0] * 7))
    pieces = [first, second]
    return b"".join(bytes(p.pack()) for p in pieces), pieces


def _reference(t: float) -> np.ndarray:
    """x, y, z of `_curve_bytes` at t s from its start (t in [0, 3.5])."""
    if t <= 1.5:
        return np.array([1 + 0.5 * t + 0.1 * t**3, 2.0, 1.0])
    u = t - 1.5
    return np.array([1 + 0.5 * 1.5 + 0.1 * 1.5**3, 2 + 0.25 * u**2, 1.0])


def _started(planner: Planner, t0: float, **start: object) -> None:
    data, _ = _curve_bytes()
    assert planner.apply(DefineTrajectory(0.0, 3, offset=132, n_pieces=2, data=data))
    assert planner.apply(StartTrajectory(t0, 3, **start))  # type: ignore[arg-type]


def test_takeoff_is_the_rest_to_rest_degree7_profile() -> None:
    planner = _planner(pos=(0.3, -0.2, 0.05))
    assert planner.apply(Takeoff(1.0, height=1.2, duration=2.0))
    for s in np.linspace(0.0, 1.0, 11):
        flat = _at(planner, 1.0 + 2.0 * s)
        assert flat.pos[0] == pytest.approx([0.3, -0.2, 0.05 + 1.15 * _smoothstep(s)], abs=1e-9)
    assert _at(planner, 1.0).vel[0] == pytest.approx(np.zeros(3), abs=1e-12)
    assert _at(planner, 3.0).vel[0] == pytest.approx(np.zeros(3), abs=1e-9)
    assert _at(planner, 2.0).vel[0, 2] == pytest.approx(1.15 * 35 / 16 / 2.0)  # peak speed at s = 1/2


def test_takeoff_is_refused_unless_idle_and_land_ends_idle() -> None:
    planner = _planner()
    assert planner.apply(Takeoff(0.0, 1.0, 1.0))
    assert not planner.apply(Takeoff(0.5, 2.0, 1.0))
    _at(planner, 2.0)
    assert planner.apply(Land(2.0, 0.0, 1.5))
    assert not planner.apply(Land(2.1, 0.0, 1.5))
    assert _at(planner, 3.49).pos[0, 2] == pytest.approx(0.0, abs=1e-6)
    assert planner.state is State.LANDING
    assert planner.tick(3.5, np.zeros(3), np.zeros(3), 0.0) is None  # finished: idle, motors off
    assert planner.state is State.IDLE


def test_trajectory_follows_the_polynomials_and_holds_the_end() -> None:
    planner = _planner()
    _started(planner, 10.0)
    for tau in (0.0, 0.7, 1.5, 1.5 + 1e-6, 2.9, 3.5):
        assert _at(planner, 10.0 + tau).pos[0] == pytest.approx(_reference(tau), abs=1e-5)
    end = _at(planner, 10.0 + 3.5)  # exactly the total duration: still the last piece
    after = _at(planner, 30.0)
    assert after.pos[0] == pytest.approx(end.pos[0], abs=1e-6)
    assert after.vel[0] == pytest.approx(np.zeros(3))
    assert after.acc[0] == pytest.approx(np.zeros(3))
    assert after.yaw[0] == pytest.approx(0.35)
    assert planner.state is State.FLYING  # holding, not landed


def test_time_scale_stretches_time() -> None:
    slow, normal = _planner(), _planner()
    _started(slow, 0.0, time_scale=2.0)
    _started(normal, 0.0)
    for tau in (0.3, 1.4, 2.2, 3.4):
        a, b = _at(slow, 2 * tau), _at(normal, tau)
        assert a.pos[0] == pytest.approx(b.pos[0], abs=1e-6)
        assert a.vel[0] == pytest.approx(b.vel[0] / 2, abs=1e-6)
        assert a.acc[0] == pytest.approx(b.acc[0] / 4, abs=1e-6)
    assert slow.trajectory is not None and slow.trajectory.duration == pytest.approx(7.0)


def test_relative_start_shifts_to_the_current_setpoint() -> None:
    planner = _planner(pos=(5.0, 5.0, 0.0))
    assert planner.apply(GoTo(0.0, 5.0, 5.0, 1.0, 0.0, 1.0))
    _at(planner, 1.5)  # hovering at (5, 5, 1): the last setpoint
    _started(planner, 2.0, relative=True)
    shift = np.array([5.0, 5.0, 1.0]) - _reference(0.0)
    for tau in (0.0, 1.0, 3.0):
        assert _at(planner, 2.0 + tau).pos[0] == pytest.approx(_reference(tau) + shift, abs=1e-5)


def test_relative_yaw_rotates_about_the_origin_like_the_firmware() -> None:
    planner = _planner(pos=(0.0, 0.0, 1.0), yaw=np.pi / 2)
    assert planner.apply(GoTo(0.0, 0.0, 0.0, 1.0, np.pi / 2, 0.5))
    _at(planner, 1.0)  # hovering at (0, 0, 1), yaw 90°
    _started(planner, 2.0, relative=True, relative_yaw=True)
    angle = np.pi / 2 - 0.2  # from the trajectory's start yaw (0.2 rad) to the drone's
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    shift = np.array([0.0, 0.0, 1.0]) - _reference(0.0)  # computed before rotating (traj_eval_transform)
    for tau in (0.0, 1.0, 3.0):
        flat = _at(planner, 2.0 + tau)
        assert flat.pos[0] == pytest.approx(rotation @ _reference(tau) + shift, abs=1e-5)
    assert _at(planner, 2.0).yaw[0] == pytest.approx(np.pi / 2, abs=1e-6)


def test_reversed_walks_the_pieces_backwards() -> None:
    planner = _planner()
    _started(planner, 0.0, reversed=True)
    forward = _planner()
    _started(forward, 0.0)
    for tau in (0.0, 0.5, 2.5, 3.4):  # (2.0 is a corner of this curve)
        back, ahead = _at(planner, tau), _at(forward, 3.5 - tau)
        assert back.pos[0] == pytest.approx(ahead.pos[0], abs=1e-5)
        assert back.vel[0] == pytest.approx(-ahead.vel[0], abs=1e-5)
    assert _at(planner, 9.0).pos[0] == pytest.approx(_reference(0.0), abs=1e-6)


def test_undefined_or_out_of_memory_trajectories_are_refused() -> None:
    planner = _planner()
    assert not planner.apply(StartTrajectory(0.0, 7))
    assert planner.apply(DefineTrajectory(0.0, 7, offset=4000, n_pieces=2))
    assert not planner.apply(StartTrajectory(0.0, 7))
    assert planner.state is State.IDLE


def test_go_to_linear_has_constant_velocity_and_stop_idles() -> None:
    planner = _planner(pos=(0.0, 0.0, 1.0))
    assert planner.apply(GoTo(0.0, 2.0, 0.0, 1.0, 0.0, 4.0, linear=True))
    for t in (0.0, 1.3, 2.0, 4.0):
        flat = _at(planner, t)
        assert flat.vel[0] == pytest.approx([0.5, 0.0, 0.0], abs=1e-9)
        assert flat.pos[0, 0] == pytest.approx(0.5 * t, abs=1e-9)
    assert planner.apply(Stop(4.1))
    assert planner.tick(4.2, np.zeros(3), np.zeros(3), 0.0) is None


def test_non_finite_plans_are_refused() -> None:
    planner = _planner(pos=(0.0, 0.0, 1.0))
    assert not planner.apply(GoTo(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, linear=True))  # zero-duration linear: ∞ speed
    assert not planner.apply(Takeoff(0.0, float("nan"), 1.0))
    assert planner.state is State.IDLE


def test_pack_poly4d_matches_cflib() -> None:
    data, pieces = _curve_bytes()
    assert pptraj.pack_poly4d(pptraj.parse_poly4d(data, 0, 2)) == data
    assert len(pieces) == 2


def test_go_to_while_flying_starts_from_the_plan_state() -> None:
    planner = _planner()
    assert planner.apply(Takeoff(0.0, 1.0, 2.0))
    moving = _at(planner, 1.0)
    assert planner.apply(GoTo(1.0, 1.0, 0.0, 0.5, 0.0, 2.0, relative=True))
    start = _at(planner, 1.0)
    assert start.pos[0] == pytest.approx(moving.pos[0], abs=1e-9)
    assert start.vel[0] == pytest.approx(moving.vel[0], abs=1e-9)
    assert _at(planner, 3.0).pos[0] == pytest.approx(moving.pos[0] + [1.0, 0.0, 0.5], abs=1e-9)


def _compressed() -> bytes:
    start = CompressedStart(0.5, -0.5, 1.0, 0.0)
    segments = [
        CompressedSegment(1.0, [1.0], [], [], []),  # linear x, rest constant
        CompressedSegment(2.0, [1.0, 1.5, 2.0], [0.0, 0.5, 0.5], [], []),  # cubic Bézier x and y
    ]
    return bytes(start.pack()) + b"".join(bytes(s.pack()) for s in segments) + bytes(3)


def test_compressed_trajectory_chains_bezier_pieces() -> None:
    data = _compressed()
    pieces = pptraj.parse_compressed(data, 0)
    assert [p.duration for p in pieces] == [1.0, 2.0]
    planner = _planner()
    assert planner.apply(DefineTrajectory(0.0, 1, 0, 0, TrajectoryKind.COMPRESSED, data=data))
    assert not planner.apply(StartTrajectory(0.0, 1, time_scale=2.0))  # firmware: ENOEXEC
    assert planner.apply(StartTrajectory(0.0, 1))
    assert _at(planner, 0.5).pos[0] == pytest.approx([0.75, -0.5, 1.0], abs=1e-6)
    s = 0.5  # Bézier midpoint of the second piece
    x = (1 - s) ** 3 * 1.0 + 3 * (1 - s) ** 2 * s * 1.0 + 3 * (1 - s) * s**2 * 1.5 + s**3 * 2.0
    y = (1 - s) ** 3 * -0.5 + 3 * (1 - s) * s**2 * 0.5 + s**3 * 0.5
    assert _at(planner, 2.0).pos[0] == pytest.approx([x, y, 1.0], abs=1e-6)
    assert _at(planner, 10.0).pos[0] == pytest.approx([2.0, 0.5, 1.0], abs=1e-6)
    assert _at(planner, 10.0).vel[0] == pytest.approx(np.zeros(3), abs=1e-9)


def test_bezier_conversion_matches_bernstein_form() -> None:
    points = np.random.default_rng(3).uniform(-1, 1, 8)
    coeffs = pptraj.bezier_to_poly(points, 2.0)
    for s in np.linspace(0, 1, 7):
        expected = sum(points[i] * comb(7, i) * s**i * (1 - s) ** (7 - i) for i in range(8))
        assert np.polynomial.polynomial.polyval(2.0 * s, coeffs) == pytest.approx(expected, abs=1e-9)

"""core.hlcommander is the polynomial the simulated high-level commander flies (sim.planner uses it)."""

import numpy as np

from core import hlcommander
from core.trajectory import Trajectory
from sim.commands import GoTo
from sim.planner import Planner


def test_go_to_from_motion_ends_at_rest_on_target_and_matches_the_planner() -> None:
    pos, vel, acc = np.array([0.2, 0.3, 1.0]), np.array([0.6, -0.2, 0.1]), np.array([0.5, 0.0, -0.3])
    coeffs = hlcommander.go_to(pos, vel, acc, 0.0, 0.0, np.array([1.0, 0.0, 1.2]), 0.0, 2.0)
    piece = Trajectory(coeffs[None], np.array([2.0]))
    assert np.allclose(piece.eval(0.0)[0, :3], pos) and np.allclose(piece.eval(0.0, 1)[0, :3], vel)
    assert np.allclose(piece.eval(0.0, 2)[0, :3], acc)
    assert np.allclose(piece.eval(2.0)[0, :3], [1.0, 0.0, 1.2])
    assert np.allclose(piece.eval(2.0, 1)[0, :3], 0.0, atol=1e-12)
    planner = Planner(bytearray(4096))
    planner.last_pos, planner.last_vel = pos, vel
    assert planner.apply(GoTo(5.0, 1.0, 0.0, 1.2, yaw=0.0, duration=2.0))
    goal = planner.current_goal(6.0)
    assert goal is not None
    zero = hlcommander.go_to(pos, vel, np.zeros(3), 0.0, 0.0, np.array([1.0, 0.0, 1.2]), 0.0, 2.0)
    assert np.allclose(goal.pos[0], Trajectory(zero[None], np.array([2.0])).eval(1.0)[0, :3])

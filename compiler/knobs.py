"""The compiler's tuning knobs, in one frozen value (`KNOBS`); the measurements behind them: compiler/README.md."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stretch:
    """How a stretch stage runs: up to `rounds` rounds, each solving the steps over the limits stretched by their
    demand to each of `powers`."""

    rounds: int
    powers: tuple[float, ...]


@dataclass(frozen=True)
class Knobs:
    """Every tuning constant of the smoothing and its timing (units: s, m/s, m/s², variables of one QP)."""

    # the QP's cost (compiler.smoother)
    accel_weight: float = 1.0  # weight of ∫‖a‖² dt
    snap_weight: float = 5e-3  # weight of ∫‖snap‖² dt (Hönig et al. 2018) at a median piece of snap_ref_piece s
    snap_ref_piece: float = 0.5  # s: the median piece at which snap_weight holds as given
    cost_min_fraction: float = 0.25  # pieces shorter than this × the median piece are costed as if that long
    reg: float = 1e-6  # pull towards the seed, so the QP stays strictly convex where the cost is flat
    cost_scale: float = 1e8  # the cost's unit: a piece flown at 1 m/s² costs about this (Clarabel's accuracy)
    # the time stages (compiler.timing)
    min_step_compressed: float = 0.3  # s: shortest piece of a drone stored compressed (int16 mm points)
    compressed_headroom: float = 0.95  # compressed drones' peaks count 1 / this (fitted with headroom)
    fit_margin: float = 1.005  # the fit aims this much below the limits (the verifier samples more densely)
    near_pace: float = 1.02  # by default retime only when the pace stretch flies longer than this × the pace
    far_pace: float = 1.15  # the same for whole-swarm QPs (more than cheap_vars variables)
    cheap_vars: int = 20_000  # a QP with more variables is whole-swarm: toppra on demand, settling, two processes
    squeeze: float = 0.03  # a candidate meeting the limits is re-solved only for a flight this much shorter
    pace: Stretch = Stretch(1, (2.0, 3.0))  # the pace stretch (at the plan's pace): 1 round, powers 2 and 3
    refine: Stretch = Stretch(3, (1.0,))  # the refine stretch (after toppra's retiming): 3 rounds, power 1
    final_rounds: int = 4  # re-solves of the final uniform stretch (bisection on it)
    final_spread: float = 0.03  # whole-swarm QPs also try the final stretch this much shorter, in the same batch
    settle: float = 0.5  # s: with a whole-swarm QP a drone's window runs on this long into its hold at the goal
    # `--fastest` (compiler.fastest)
    retime_rounds: int = 3  # re-solves at toppra's optimum of the last solve's path, while that shortens
    max_vars: int = 150_000  # largest QP on which those re-solves and the finer grid run
    fine_ratio: float = 1.10  # the finer grid runs when the best flight is more than this × its own optimum
    fine_first_vars: int = 10_000  # on larger QPs the finer grid goes first, the retimed pipeline only if still far
    substeps: int = 2  # the finer grid: equal parts of every schedule step
    reserve: int = 4  # pieces a poly4d drone keeps free on the finer grid for the relative refinement
    layout_tries: int = 3  # finer layouts tried, each keeping more pieces free where the last went compressed
    track_weight: float = 4.2e4  # the finer grid's pull towards toppra's profile, against ≈ ‖a‖² of the cost
    retrack: int = 2  # rounds of toppra on the finer solution's own path, each followed by a tracking solve
    samples: int = 12  # samples per piece of that pull
    headroom: float = 0.99  # the finer grid's candidate is fitted this far below the limits


KNOBS = Knobs()

"""How a planner's search ended: one outcome type shared by SMT-CBS^R, prioritized planning and `plan`, and the
error of a planner that broke its own invariants."""

from enum import StrEnum

from core.errors import MapflyError


class PlanStatus(StrEnum):
    """A search outcome; a str, so it prints and serialises as its value ("solved", "timeout", "unsolvable")."""

    SOLVED = "solved"
    TIMEOUT = "timeout"
    UNSOLVABLE = "unsolvable"


class PlanningError(MapflyError):
    """A planner broke its own invariants (e.g. returned a schedule that fails the exact collision check): a bug,
    never a result."""

"""How a planner's search ended: one outcome type shared by SMT-CBS^R, prioritized planning and `plan`."""

from enum import StrEnum


class PlanStatus(StrEnum):
    """A search outcome; a str, so it prints and serialises as its value ("solved", "timeout", "unsolvable")."""

    SOLVED = "solved"
    TIMEOUT = "timeout"
    UNSOLVABLE = "unsolvable"

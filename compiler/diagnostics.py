"""What a compile's smoothing did, kept apart from its seconds: typed counts and flags, the timer, progress."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

CompileProgress = Callable[[str, float], None]


@dataclass
class Diagnostics:
    """Counts and flags of one compile's smoothing (filled in as the stages run; `CompileResult.diagnostics`).

    refined_units: relative units whose rows the seed broke (each cut the layout once more); relaxed_drones /
    fine_relaxed_drones: drones left one piece per action on the coarse / finer grid (Smoother.relaxed);
    relax_failed / fine_relax_failed: a relaxed QP failed there and the timing ran again on the refined layout;
    reused_solves: solves answered from the cache; seed_fallbacks: QPs that failed numerically and flew their seed;
    cost: the flown solution's QP cost (None for a linear plan)."""

    refined_units: int = 0
    relaxed_drones: int = 0
    fine_relaxed_drones: int = 0
    relax_failed: bool = False
    fine_relax_failed: bool = False
    reused_solves: int = 0
    seed_fallbacks: int = 0
    cost: float | None = None


@dataclass(frozen=True, eq=False)
class Recorder:
    """Where the stages record: seconds per named part (`timings`, the timer), the typed diagnostics, progress."""

    timings: dict[str, float] = field(default_factory=dict)
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    report: CompileProgress = lambda stage, frac: None

    def add(self, key: str, seconds: float) -> None:
        """Add `seconds` to the timer's `key`."""
        self.timings[key] = self.timings.get(key, 0.0) + seconds

"""A figure that rounds to zero reads 0.000, never -0.000 (the compile summary, the compiler's refusals, benchmarks)."""

from __future__ import annotations

import math

from core.rounding import rounded


def test_a_tiny_negative_rounds_to_plus_zero() -> None:
    for x in (-1e-9, -0.0004, -0.0):
        r = rounded(x, 3)
        assert r == 0.0 and math.copysign(1.0, r) == 1.0 and f"{r:.3f}" == "0.000"


def test_other_values_round_as_round_does() -> None:
    for x, nd in ((-0.0006, 3), (1.23456, 4), (-2.5, 0), (0.0015, 3)):
        assert rounded(x, nd) == round(x, nd) and f"{rounded(x, nd):.{nd}f}" == f"{x:.{nd}f}"

"""Rounding for figures a person reads: a value that rounds to zero is 0, never -0 ("-0.000 m" of room reads as a
violation where there is none)."""

from __future__ import annotations


def rounded(x: float, ndigits: int) -> float:
    """`x` rounded to `ndigits` decimals, with -0.0 made 0.0 (so "%.3f" of it never prints "-0.000")."""
    return round(float(x), ndigits) + 0.0  # IEEE: -0.0 + 0.0 == +0.0

"""The error budget: its table is the benchmark's figures, and `mapfly go` refuses a margin below the budget of
the system it flies with (exit 6, the numbers named) unless --below-budget, which run.json records."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from core.errorbudget import ERROR, LAG, PHASES, SKEW, Positioning, budget, default_margin
from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from uploader.preflight import budget_problem

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results" / "error_budget.txt"


def _measured() -> dict[tuple[str, str], float]:
    """(system, phase) → the p99 error (m) benchmarks/error_budget.py wrote."""
    out, system = {}, ""
    for line in RESULTS.read_text().splitlines():
        if m := re.match(r"^(\S+)  \(published", line):
            system = m.group(1)
        elif m := re.match(r"^  (pad|take-off|move to start|trajectory|landing) +error +[\d.]+ / +([\d.]+) /", line):
            out[(system, m.group(1))] = float(m.group(2)) / 100
    return out


def test_every_figure_of_the_table_is_the_benchmarks_and_names_its_source() -> None:
    measured = _measured()
    for system in Positioning:
        for phase in PHASES:
            figure = ERROR[system][phase]
            assert figure.value == pytest.approx(measured[(str(system), phase)], abs=1e-4), (system, phase)
            assert figure.source.startswith("benchmarks/results/error_budget.txt")
    assert f"p99 {LAG.value:.4f}" in RESULTS.read_text().split("lighthouse")[0]  # mocap's lag
    assert (ROOT / SKEW.source.split(":")[0]).is_file() and (ROOT / LAG.source.split(":")[0]).is_file()


def test_the_budget_adds_skew_and_lag_to_the_trajectory_and_refuses_a_margin_below_it() -> None:
    still, fast = budget("mocap", 0.0, 0.0), budget("mocap", 2.0, 2.0)
    assert still.phases["take-off"] == fast.phases["take-off"] == pytest.approx(2 ** 0.5 * 0.0331)
    assert fast.phases["trajectory"] > still.phases["trajectory"] == pytest.approx(2 ** 0.5 * 0.0187)
    assert default_margin("mocap", 1.0, 2.0) == fast.total >= still.total
    assert budget("lps-twr", 1.0, 1.0).total > budget("lighthouse", 1.0, 1.0).total > budget("mocap", 1.0, 1.0).total
    need = budget("lps-twr", 1.0, 1.0)
    why = budget_problem(0.03, need)
    assert why is not None and "margin 3.0 cm is below the Loco TWR error budget" in why
    assert f"{need.total * 100:.1f} cm" in why and need.worst in why and "--below-budget" in why
    assert budget_problem(need.total, need) is None


@pytest.mark.realtime
def test_go_refuses_a_margin_below_the_budget_of_the_system_it_flies_and_records_an_override(bundles, tmp_path,
                                                                                            capsys) -> None:
    """thesis4 keeps motion capture's budget: flown with Lighthouse it is refused before anything connects (exit
    6, the budget named); --below-budget flies it (a dry run: its pads and moves pass with Lighthouse's error),
    and run.json says so."""
    path = bundles["thesis4"]
    assert read_bundle(path).manifest.localisation == "mocap"
    code = main(["go", str(path), "--sim", "--sim-localisation", "lighthouse", "--dry-run", "--json",
                 "--run-dir", str(tmp_path / "refused")])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED
    assert "below the Lighthouse error budget" in out["reason"]
    assert all(d["outcome"] == "refused" and "Lighthouse" in d["reason"] for d in out["drones"])
    meta = json.loads((tmp_path / "refused" / "run.json").read_text())
    assert meta["budget"]["localisation"] == "lighthouse" and meta["budget"]["below_budget"]
    assert not meta["budget"]["override"] and meta["budget"]["budget_m"] > meta["budget"]["margin_m"]
    code = main(["go", str(path), "--sim", "--sim-localisation", "lighthouse", "--dry-run", "--below-budget",
                 "--json", "--run-dir", str(tmp_path / "override")])
    assert code == exitcodes.OK, capsys.readouterr()
    capsys.readouterr()
    meta = json.loads((tmp_path / "override" / "run.json").read_text())
    assert meta["budget"]["override"] and meta["budget"]["below_budget"]
    # Loco TWR's error is too much for thesis4's pads and moves even when flown below its budget: named as such
    code = main(["go", str(path), "--sim", "--sim-localisation", "lps-twr", "--dry-run", "--below-budget",
                 "--json", "--run-dir", str(tmp_path / "loco")])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.PREFLIGHT_FAILED
    assert "not safe for the planned" in out["reason"] and "Loco TWR's error" in out["reason"]

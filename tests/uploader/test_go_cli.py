"""`mapfly go` without drones: help with exit codes, and bad input as one line with exit code 2."""

from __future__ import annotations

import pytest

from mapfly import exitcodes
from mapfly.cli import main


def test_help_documents_the_exit_codes(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["go", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for line in ("  2    bad input", "  6    refused before take-off", "  7    a drone failed", "  130  interrupted"):
        assert line in out
    for flag in ("--uris", "--crazyflies", "--sim", "--on-fault", "--log-rate", "--goto-start", "--dry-run", "--json"):
        assert flag in out


def test_log_rate_out_of_range_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["go", "B", "--sim", "--log-rate", "500"])
    assert info.value.code == exitcodes.BAD_INPUT
    assert "expected 1..100 Hz" in capsys.readouterr().err


def test_one_drone_source_is_required(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["go", "B"])
    assert info.value.code == exitcodes.BAD_INPUT
    assert "one of the arguments --uris --crazyflies --sim is required" in capsys.readouterr().err


def test_missing_bundle_is_one_line(tmp_path, capsys) -> None:
    code = main(["go", str(tmp_path / "nope"), "--sim"])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT
    assert len(err.splitlines()) == 1 and "manifest.json" in err and "cannot read" in err


def test_wrong_number_of_uris_is_one_line(bundles, capsys) -> None:
    code = main(["go", str(bundles["thesis4"]), "--uris", "udp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT
    assert err == "mapfly go: expected 4 URIs (one per drone of the bundle, in bundle order), got 1"


def test_sim_noise_needs_sim_and_a_sane_value(bundles, capsys) -> None:
    for extra in (["--uris", "udp://127.0.0.1:1", "--sim-noise", "0.1"], ["--sim", "--sim-noise", "-1"]):
        assert main(["go", str(bundles["thesis4"]), *extra]) == exitcodes.BAD_INPUT
        assert capsys.readouterr().err.strip() == "mapfly go: --sim-noise: expected metres >= 0, together with --sim"

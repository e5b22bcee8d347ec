"""`mapfly go` on the command line: help with exit codes, bad input as one line (exit 2), the bundle's own URIs."""

from __future__ import annotations

import json
import shutil

import pytest

from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from uploader.simlink import simulate

pytestmark = pytest.mark.realtime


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
    assert main(["go", "B", "--sim", "--log-rate", "500"]) == exitcodes.BAD_INPUT
    assert "expected 1..100 Hz" in capsys.readouterr().err


def test_without_a_drone_source_a_bundle_lacking_uris_is_one_line(bundles, capsys) -> None:
    code = main(["go", str(bundles["thesis4"])])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT
    assert len(err.splitlines()) == 1 and "manifest.json" in err
    assert "drone 1 has no URI in the bundle" in err and "--uris, --crazyflies or --sim" in err


def test_without_a_drone_source_the_bundles_uris_are_flown(bundles, tmp_path, capsys) -> None:
    bundle = tmp_path / "bundle"
    shutil.copytree(bundles["thesis4"], bundle)
    with simulate(read_bundle(bundle), noise=0.0) as sim:
        manifest = json.loads((bundle / "manifest.json").read_text())
        for drone, uri in zip(manifest["drones"], sim.uris, strict=True):
            drone["uri"] = uri
        (bundle / "manifest.json").write_text(json.dumps(manifest))
        code = main(["go", str(bundle), "--dry-run", "--json", "--run-dir", str(tmp_path / "run")])
    out = json.loads(capsys.readouterr().out)
    assert code == exitcodes.OK and out["ok"]
    assert [d["uri"] for d in out["drones"]] == list(sim.uris)


def test_missing_bundle_is_one_line(tmp_path, capsys) -> None:
    (tmp_path / "file").write_text("x")
    (tmp_path / "empty").mkdir()
    for folder, what in (("nope", "not there"), ("file", "a file"), ("empty", "cannot read the bundle manifest")):
        code = main(["go", str(tmp_path / folder), "--sim"])
        err = capsys.readouterr().err.strip()
        assert code == exitcodes.BAD_INPUT
        assert len(err.splitlines()) == 1 and str(tmp_path / folder) in err and what in err


def test_wrong_number_of_uris_is_one_line(bundles, capsys) -> None:
    code = main(["go", str(bundles["thesis4"]), "--uris", "udp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT
    assert err == "mapfly go: --uris: expected 4 URIs (one per drone of the bundle, in bundle order), got 1"


def test_sim_noise_needs_sim_and_a_sane_value(bundles, capsys) -> None:
    for extra in (["--uris", "udp://127.0.0.1:1", "--sim-noise", "0.1"], ["--sim", "--sim-noise", "-1"]):
        assert main(["go", str(bundles["thesis4"]), *extra]) == exitcodes.BAD_INPUT
        assert capsys.readouterr().err.strip() == "mapfly go: --sim-noise: expected metres >= 0, together with --sim"


def test_sim_localisation_needs_sim_and_reaches_the_simulator(bundles, capsys, monkeypatch, tmp_path) -> None:
    assert main(["go", str(bundles["thesis4"]), "--uris", *["udp://127.0.0.1:1"] * 4,
                 "--sim-localisation", "mocap"]) == exitcodes.BAD_INPUT
    assert capsys.readouterr().err.strip() == "mapfly go: --sim-localisation: goes together with --sim"
    import uploader.simlink

    seen: list[str | None] = []
    real = uploader.simlink.simulate

    def spy(bundle, **kw):  # the real simulator, with what it was asked for noted
        seen.append(kw.get("localisation"))
        return real(bundle, **kw)

    monkeypatch.setattr(uploader.simlink, "simulate", spy)
    code = main(["go", str(bundles["thesis4"]), "--sim", "--sim-localisation", "mocap", "--dry-run",
                 "--run-dir", str(tmp_path / "run")])
    assert code == exitcodes.OK and seen == ["mocap"]

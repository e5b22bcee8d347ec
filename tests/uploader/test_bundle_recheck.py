"""A bundle is what was compiled: digests and the compiler's checks re-run on the bytes to upload, by `mapfly go`
(before anything connects) and `mapfly verify`. Each tampering is refused with exit 2 naming the file."""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
from pathlib import Path

import pytest

from compiler import compile_schedule
from compiler.recheck import recheck
from core.errors import InputError
from formats.boox import load_problem, read_schedule
from formats.bundle import read_bundle, seal
from mapfly import exitcodes
from mapfly.cli import main

pytestmark = pytest.mark.realtime


@pytest.fixture
def bundle(bundles, tmp_path) -> Path:
    folder = tmp_path / "bundle"
    shutil.copytree(bundles["thesis4"], folder)
    return folder


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def _write(folder: Path, manifest: dict, reseal: bool) -> None:
    """Write a changed manifest; `reseal` recomputes every digest, as a careful forger would."""
    if reseal:
        for d in manifest["drones"]:
            d["sha256"] = hashlib.sha256((folder / d["bin"]).read_bytes()).hexdigest()
        manifest = seal(manifest)
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1))


def _refused(folder: Path, match: str, file: str) -> None:
    with pytest.raises(InputError, match=match) as info:
        recheck(read_bundle(folder))
    assert info.value.file == str(folder / file)


def test_a_compiled_bundle_passes_and_verify_prints_its_figures(bundle, capsys) -> None:
    assert main(["verify", str(bundle), "--json"]) == exitcodes.OK
    out = json.loads(capsys.readouterr().out)
    margins = _manifest(bundle)["margins"]
    assert out["ok"] is True and out["drones"] == 4
    assert set(out["pads"]) == set(out["landing_spots"]) == {"1", "2", "3", "4"}
    for d in _manifest(bundle)["drones"]:  # nobody stacked: each stands below its start and lands below its goal
        assert out["pads"][d["name"]] == pytest.approx([*d["start"][:2], 0.0])
        assert out["landing_spots"][d["name"]] == pytest.approx([*d["goal"][:2], 0.0])
    assert out["min_separation"] == pytest.approx(margins["min_separation"], abs=1e-3)
    assert out["duration"] == pytest.approx(_manifest(bundle)["duration"], abs=1e-3)
    assert main(["verify", str(bundle)]) == exitcodes.OK
    assert "ok as compiled" in capsys.readouterr().out


def test_a_flipped_byte_is_refused_by_go_before_anything_connects(bundle, tmp_path, capsys) -> None:
    first = _manifest(bundle)["drones"][0]["bin"]
    data = bytearray((bundle / first).read_bytes())
    data[7] ^= 0x01
    (bundle / first).write_bytes(bytes(data))
    code = main(["go", str(bundle), "--sim", "--run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT and len(err.splitlines()) == 1
    assert str(bundle / first) in err and "bytes changed since they were compiled" in err
    assert not (tmp_path / "run").exists()
    assert main(["verify", str(bundle)]) == exitcodes.BAD_INPUT


def test_a_changed_coefficient_is_refused_even_with_the_digests_redone(bundle) -> None:
    man = _manifest(bundle)
    name = man["drones"][1]["bin"]
    data = bytearray((bundle / name).read_bytes())
    last = len(data) - 132  # the last poly4d piece: its x constant term moves by 0.3 m
    (x0,) = struct.unpack_from("<f", data, last)
    struct.pack_into("<f", data, last, x0 + 0.3)
    (bundle / name).write_bytes(bytes(data))
    _write(bundle, man, reseal=False)
    _refused(bundle, "drone 2: the trajectory bytes changed", name)
    _write(bundle, man, reseal=True)
    _refused(bundle, "drone 2 fails the compiler's checks at t = .*(jumps|ends at)", name)


def test_an_edited_duration_is_refused(bundle) -> None:
    man = _manifest(bundle)
    man["duration"] = 5.0
    _write(bundle, man, reseal=False)
    _refused(bundle, "changed since it was compiled: duration ", "manifest.json")
    _write(bundle, man, reseal=True)
    _refused(bundle, "duration 5 s, but the trajectories' pieces add up to", "manifest.json")


def test_a_deleted_obstacle_is_refused(bundle, capsys) -> None:
    man = _manifest(bundle)
    assert man["obstacles"]
    man["obstacles"] = []
    _write(bundle, man, reseal=False)
    _refused(bundle, "changed since it was compiled: obstacles ", "manifest.json")
    assert main(["verify", str(bundle)]) == exitcodes.BAD_INPUT
    assert "obstacles" in capsys.readouterr().err


def test_a_changed_uri_is_not_a_change_of_what_flies(bundle) -> None:
    man = _manifest(bundle)
    man["drones"][0]["uri"] = "radio://0/80/2M/E7E7E7E701"
    _write(bundle, man, reseal=False)
    assert recheck(read_bundle(bundle)).verification.ok


def test_a_tube_mode_bundle_is_rechecked_in_its_tube(tmp_path) -> None:
    """Without obstacle boxes the compiler keeps every piece in a tube around its scheduled segment; the re-check
    rebuilds that tube from the manifest's schedule and time warp and measures the same largest distance."""
    maps = Path(__file__).resolve().parents[2] / "maps"
    problem = load_problem(maps / "aviary_4_1b.mapR", maps / "thesis_4_1b.kruR")
    result = compile_schedule(read_schedule(maps / "thesis_4_1b.schedule", problem))
    assert result.tube is not None and result.verification.max_tube is not None
    folder = result.write(tmp_path / "tube").path
    again = recheck(read_bundle(folder)).verification
    assert again.ok and again.max_tube == pytest.approx(result.verification.max_tube, abs=1e-6)

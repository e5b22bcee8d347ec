"""Crazyswarm2's crazyflies.yaml fully: its layout read (tests/data/crazyswarm2/crazyflies.yaml, written in
Crazyswarm2's layout), robots matched by name or initial position, firmware parameters set and read back over
cflib, battery limits, and the one-line refusals of a bad file."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from compiler.pads import bundle_pads
from core.errors import InputError
from formats.bundle import read_bundle
from mapfly import exitcodes
from mapfly.cli import main
from uploader.crazyflies import load_config
from uploader.link import CrazyflieLink
from uploader.mapping import map_robots
from uploader.simlink import simulate

pytestmark = pytest.mark.realtime

LAB = Path(__file__).resolve().parents[1] / "data" / "crazyswarm2" / "crazyflies.yaml"


def _lab_file(tmp_path: Path, uris, positions, rename: dict[str, str] | None = None, edit=None) -> Path:
    """The lab file with robot k's URI and initial_position set to the k-th simulated drone's (the spare cf3
    enabled), optionally robots renamed and the text edited."""
    text = LAB.read_text().replace("    enabled: false\n    uri: radio://0/80/2M/E7E7E7E703",
                                   "    enabled: true\n    uri: radio://0/80/2M/E7E7E7E703")
    slots = iter(zip(uris, positions, strict=True))
    out = []
    for line in text.splitlines():
        if re.match(r"\s+uri: ", line):
            uri, pos = next(slots)
            out.append(re.sub(r"uri: \S+", f"uri: {uri}", line))
            pending = pos
            continue
        if re.match(r"\s+initial_position:", line) and "pending" in locals() and pending is not None:
            out.append(re.sub(r"\[.*\]", "[" + ", ".join(f"{v:.3f}" for v in pending) + "]", line))
            pending = None
            continue
        out.append(line)
    text = "\n".join(out) + "\n"
    for old, new in (rename or {}).items():
        text = text.replace(f"  {old}:\n    enabled", f"  {new}:\n    enabled")
    if edit is not None:
        text = edit(text)
    path = tmp_path / "crazyflies.yaml"
    path.write_text(text)
    return path


def test_the_crazyswarm2_layout_is_read_whole() -> None:
    config = load_config(LAB)
    assert list(config.robots) == ["cf1", "cf2", "cf3", "cf4"] and not config.robots["cf3"].enabled
    cf4 = config.robots["cf4"]
    np.testing.assert_array_equal(cf4.initial_position, [1.5, 0.0, 0.0])
    assert cf4.type is not None and cf4.type.marker == "mocap_deck" and cf4.type.voltage_critical == 3.7
    params = {p.name: p.value for p in cf4.params}  # all < type < robot
    assert params["locSrv.extPosStdDev"] == 0.002 and params["ring.effect"] == 7 and params["stabilizer.estimator"] == 2
    assert {p.name: p.line for p in config.robots["cf1"].params}["locSrv.extPosStdDev"] == 73
    assert "kalman.resetEstimation" in {p.name for p in config.robots["cf2"].params}
    ignored = "\n".join(config.ignored)
    for key in ("all.firmware_logging", "all.broadcasts", "robot_types.cf21.big_quad", "robots.cf3.role"):
        assert f"{key}: a Crazyswarm2 key mapfly does not use, ignored" in ignored
    assert all(re.match(r".*crazyflies.yaml:\d+: ", line) for line in config.ignored)


@pytest.mark.parametrize(("edit", "message"), [
    (lambda t: t.replace("type: cf21  # see", "type: cf22  # see"),
     r"crazyflies.yaml:10: robots.cf1.type: robot type 'cf22' is not in robot_types \(cf21, cf21_mocap_deck\)"),
    (lambda t: t.replace("E7E7E7E702", "E7E7E7E701"),
     r"crazyflies.yaml:13: robots.cf2.uri: radio://0/80/2M/E7E7E7E701 is robot cf1's URI too"),
    (lambda t: t.replace("extPosStdDev: 1e-3", "extPosStdDev: tiny"),
     r"crazyflies.yaml:73: all.firmware_params.locSrv.extPosStdDev: expected a number, got 'tiny'"),
    (lambda t: t.replace("initial_position: [0.5, 0.0, 0.0]", "initial_position: [0.5, 0.0]"),
     r"crazyflies.yaml:14: robots.cf2.initial_position: expected \[x, y, z\] in metres"),
    (lambda t: t.replace("voltage_critical: 3.7  # V", "voltage_critical: 37"),
     r"crazyflies.yaml:43: robot_types.cf21.battery.voltage_critical: expected 2.5..4.3 V"),
    (lambda t: t.replace("    enabled: false\n    uri: radio://0/80/2M/E7E7E7E703", "    enabled: no way\n    uri: radio://0/80/2M/E7E7E7E703"),
     r"crazyflies.yaml:20: robot cf3: expected 'enabled: true\|false'"),
])
def test_a_bad_file_is_one_line_with_file_and_line(tmp_path, edit, message) -> None:
    path = tmp_path / "crazyflies.yaml"
    path.write_text(edit(LAB.read_text()))
    with pytest.raises(InputError) as info:
        load_config(path)
    assert re.search(message, str(info.value)) and len(str(info.value).splitlines()) == 1, str(info.value)


def test_a_disabled_robot_the_bundle_needs_and_a_robot_too_far(tmp_path) -> None:
    config = load_config(LAB)
    with pytest.raises(InputError, match=r"robot cf3 \(drone 3 of the bundle\) is disabled") as info:
        map_robots(["1", "3"], config)
    assert info.value.line == 19
    pads = np.array([[0.0, 0.0, 0.0], [1.52, 0.3, 0.0]])
    with pytest.raises(InputError, match=r"no enabled robot's initial_position is within 0.25 m of its pad "
                                         r"\(1.52, 0.30\) \(nearest: cf4, 0.30 m\)"):
        map_robots(["1", "x"], config, pads)
    assert map_robots(["1", "x"], config, pads - [0, 0.2, 0])["x"].name == "cf4"  # by the nearest initial_position


def test_the_cli_refuses_a_bad_file_before_any_radio_traffic(bundles, tmp_path, capsys) -> None:
    path = tmp_path / "crazyflies.yaml"
    path.write_text(LAB.read_text().replace("type: cf21  # see", "type: nope  # see"))
    began = time.monotonic()
    code = main(["go", str(bundles["thesis4"]), "--crazyflies", str(path), "--run-dir", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == exitcodes.BAD_INPUT and len(err.splitlines()) == 1
    assert f"{path}:10: robots.cf1.type: robot type 'nope' is not in robot_types" in err
    assert time.monotonic() - began < 2.0 and not (tmp_path / "run").exists()  # no radio at E7E7E7E701 was tried


def test_params_are_set_and_read_back_and_robots_map_by_initial_position(bundles, tmp_path, capsys) -> None:
    """Robots named otherwise than the drones, listed in another order: each drone gets the robot whose
    initial_position is its pad; every robot's merged firmware parameters are on its drone afterwards."""
    bundle = read_bundle(bundles["thesis4"])
    pads = bundle_pads(bundle).pads
    with simulate(bundle, noise=0.0) as sim:
        order = [2, 0, 3, 1]  # robot k sits on the pad of drone order[k]
        path = _lab_file(tmp_path, [sim.uris[i] for i in order], [pads[i] for i in order],
                         rename={"cf1": "alpha", "cf2": "bravo", "cf3": "charlie", "cf4": "delta"})
        code = main(["go", str(bundles["thesis4"]), "--crazyflies", str(path), "--dry-run", "--json",
                     "--run-dir", str(tmp_path / "run")])
        out = json.loads(capsys.readouterr().out)
        assert code == exitcodes.OK and out["ok"], out
        assert [d["uri"] for d in out["drones"]] == list(sim.uris)
        for i, d in enumerate(bundle.drones):
            assert bytes(sim.swarm.swarm.memories[i][: len(d.data)]) == d.data
        link = CrazyflieLink(sim.uris[order[3]], 10.0, cache_dir=tmp_path / "cache")  # robot delta (was cf4)
        link.connect()
        try:
            assert float(link.read_param("locSrv.extPosStdDev")) == pytest.approx(0.002)
            assert float(link.read_param("ring.effect")) == 7 and float(link.read_param("pid_attitude.yaw_kd")) == \
                pytest.approx(0.35)
        finally:
            link.close()


def test_a_param_the_firmware_lacks_is_one_line_before_anything_is_set(bundles, tmp_path, capsys) -> None:
    bundle = read_bundle(bundles["thesis4"])
    pads = bundle_pads(bundle).pads
    with simulate(bundle, noise=0.0) as sim:
        path = _lab_file(tmp_path, sim.uris, pads,
                         edit=lambda t: t.replace("      yaw_kd: 0.35", "      yaw_kd: 0.35\n      yaw_kx: 1.0"))
        code = main(["go", str(bundles["thesis4"]), "--crazyflies", str(path), "--run-dir", str(tmp_path / "run")])
        err = capsys.readouterr().err.strip()
        assert not any(any(m) for m in sim.swarm.swarm.memories)  # nothing uploaded
    errors = [line for line in err.splitlines() if line.startswith("mapfly go: ") and "warning:" not in line]
    assert code == exitcodes.BAD_INPUT and len(errors) == 1, err
    assert f"{path}:72: firmware_params pid_attitude.yaw_kx for drone 1" in err
    assert "the drone's firmware has no such parameter" in err
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["stage"] == "preflight"


def test_initial_position_is_checked_and_the_types_battery_limit_applies(bundles, tmp_path, capsys) -> None:
    bundle = read_bundle(bundles["thesis4"])
    pads = bundle_pads(bundle).pads
    moved = pads.copy()
    moved[1] += [0.0, 0.4, 0.0]  # the file says robot 2 sits 0.4 m from where it is
    reasons = []
    with simulate(bundle, noise=0.0) as sim:
        for k, edit in enumerate((None, lambda t: t.replace("voltage_warning: 3.8\n", "voltage_warning: 4.2\n"))):
            path = _lab_file(tmp_path, sim.uris, moved if k == 0 else pads, edit=edit)
            code = main(["go", str(bundles["thesis4"]), "--crazyflies", str(path), "--dry-run", "--json",
                         "--run-dir", str(tmp_path / f"run{k}")])
            assert code == exitcodes.PREFLIGHT_FAILED
            reasons.append({d["name"]: d["reason"] for d in json.loads(capsys.readouterr().out)["drones"]})
    assert "0.40 m from its pad" in reasons[0]["2"]
    assert [n for n, why in reasons[0].items() if "passed its own checks" not in why] == ["2"]
    # cf4's type cf21_mocap_deck asks 4.2 V at take-off; the strictest type's limit applies to the swarm
    assert all("battery 4.15 V below 4.20 V" in why for why in reasons[1].values())

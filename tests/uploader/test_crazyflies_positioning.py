"""crazyflies.yaml names the positioning system where it says: every robot's loco.mode, a lighthouse: section, or
motion capture enabled in every robot's type (the lab's reference file); else it is the bundle's."""

from __future__ import annotations

from pathlib import Path

from uploader.crazyflies import load_config, positioning

LAB = Path(__file__).resolve().parents[1] / "data" / "crazyswarm2" / "crazyflies.yaml"

LOCO = """robots:
  cf1: {uri: "radio://0/80/2M/E7E7E7E701", firmware_params: {loco: {mode: %s}}}
  cf2: {uri: "radio://0/80/2M/E7E7E7E702", firmware_params: {loco: {mode: %s}}}
"""


def test_the_lab_file_says_motion_capture_loco_says_its_mode_and_silence_says_nothing(tmp_path: Path) -> None:
    config = load_config(LAB)
    flown = [r for r in config.robots.values() if r.enabled]
    assert positioning(config, flown) == "mocap"
    for modes, said in (((1, 1), "lps-twr"), ((2, 3), "lps-tdoa"), ((1, 2), None)):
        path = tmp_path / "crazyflies.yaml"
        path.write_text(LOCO % modes)
        loco = load_config(path)
        assert positioning(loco, list(loco.robots.values())) == said, modes
    path.write_text(LOCO.replace(", firmware_params: {loco: {mode: %s}}", "") + "lighthouse: {}\n")
    assert positioning(load_config(path), list(load_config(path).robots.values())) == "lighthouse"
    path.write_text(LOCO.replace(", firmware_params: {loco: {mode: %s}}", ""))
    assert positioning(load_config(path), list(load_config(path).robots.values())) is None

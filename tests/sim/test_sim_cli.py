"""`mapfly sim` as a user runs it: prints URIs, answers cflib's probe, exits 0 on SIGTERM and 2 on bad input."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from formats.scene import load_scene
from sim.server import find_free_base_port

pytestmark = [pytest.mark.timeout(60), pytest.mark.realtime]
ROOT = Path(__file__).resolve().parents[2]


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "mapfly", "sim", *args],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _probe(port: int) -> bytes:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(2.0)
        s.connect(("127.0.0.1", port))
        s.send(b"\xff")
        return s.recv(64)


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT])
def test_runs_until_signalled_and_exits_cleanly(stop: signal.Signals, tmp_path: Path) -> None:
    positions = tmp_path / "starts.csv"
    positions.write_text("# x, y, z\n0, 0, 0\n1, 0, 0\n2,0.5,0\n")
    base = find_free_base_port(3)
    proc = _start("--positions", str(positions), "--port", str(base), "--json", "--silence", "2@100")
    try:
        assert proc.stdout is not None
        uris = json.loads(proc.stdout.readline())["uris"]
        assert uris == [f"udp://127.0.0.1:{base + i}" for i in range(3)]
        assert _probe(base + 2) == b"\xff"
        proc.send_signal(stop)
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()


@pytest.mark.parametrize(
    "args",
    [["--drones", "2", "--silence", "1x3"], ["--drones", "2", "--vbat", "7@3.0"], ["--positions", "/nonexistent"],
     ["--drones", "2", "--lose-start", "3"]],
)
def test_bad_input_exits_2(args: list[str]) -> None:
    proc = _start("--port", str(find_free_base_port(2)), *args)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 2, err
    assert err.strip() and "Traceback" not in err


def test_scene_gives_the_start_positions() -> None:
    scene = ROOT / "maps" / "aviary_4_1a.yaml"
    n = len(load_scene(scene).start_positions())
    base = find_free_base_port(n)
    proc = _start("--scene", str(scene), "--port", str(base), "--json")
    try:
        assert proc.stdout is not None
        assert len(json.loads(proc.stdout.readline())["uris"]) == n
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()

"""A disk that fills during a flight (a real 1 MiB tmpfs filled up once the drones are airborne)."""

from __future__ import annotations

import errno
import json
import logging
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from test_fly import QUICK

from formats.bundle import read_bundle
from sim.server import SimSwarm, find_free_base_port
from uploader import fly
from uploader.simlink import floor_positions

pytestmark = pytest.mark.realtime


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs mounted for the test (mounting needs root: skipped without)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill_when_airborne(disk: Path, log: Path) -> threading.Thread:
    def run() -> None:
        deadline = time.monotonic() + 60
        while not log.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        with (disk / "filler").open("wb", buffering=0) as f:
            try:
                while True:
                    f.write(bytes(4096))
            except OSError as exc:
                assert exc.errno == errno.ENOSPC

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_a_full_disk_is_one_warning_per_log_the_flight_lands_and_run_json_is_finished(
        bundles, small_disk, caplog) -> None:
    bundle = read_bundle(bundles["thesis4"])
    run_dir = small_disk / "run"
    with SimSwarm(positions=floor_positions(bundle), base_port=find_free_base_port(4), noise=0.0) as swarm:
        filler = _fill_when_airborne(small_disk, run_dir / "4.csv")
        with caplog.at_level(logging.WARNING, logger="uploader"):
            result = fly(bundles["thesis4"], swarm.uris, QUICK, run_dir=run_dir)
        filler.join(5)
        snap = swarm.snapshot()
    assert not any(snap.motors_on) and np.all(snap.pos[:, 2] < 0.05)  # it flew on and landed
    assert result.ok and result.stage == "done"
    warnings = [r.getMessage() for r in caplog.records if "log incomplete" in r.getMessage()]
    assert sorted(warnings) == sorted(f"log incomplete: {run_dir / f'{d.name}.csv'}: No space left on device; "
                                      "the flight goes on without it" for d in bundle.drones)
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["stage"] == "done" and meta["outcome"] == "ok"
    for d, r in zip(meta["drones"], result.drones, strict=True):
        assert d["reason"] == r.reason == f"log incomplete: {run_dir / d['log']}: No space left on device"
        assert d["ending"].startswith("landed (z = ")

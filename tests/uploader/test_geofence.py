"""The geofence: the pure rule (uploader.geofence), and a drone pushed off its take-off column in the simulator."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crtp import get_link_driver
from test_fly import QUICK

from formats.bundle import read_bundle
from uploader import fly
from uploader.geofence import Fence, PhasePlan, breaches
from uploader.landnow import _Driver
from uploader.link import init_drivers
from uploader.simlink import simulate

HALL = Fence(np.zeros(3), np.array([10.0, 10.0, 3.0]), path_tolerance=0.5)


def test_a_drone_4_m_outside_the_hall_breaches_in_every_phase() -> None:
    pos = np.array([[14.0, 5.0, 1.0], [5.0, 5.0, 1.0]])
    for plan in (PhasePlan("take-off", pos, pos), PhasePlan("the trajectory")):
        found = breaches(pos, HALL, plan)
        assert list(found) == [0] and found[0].startswith("geofence: 4.00 m outside the arena during " + plan.name)


def test_the_phase_segment_is_watched_with_its_tolerance_and_unknown_positions_are_left_alone() -> None:
    frm = np.array([[1.0, 1.0, 0.0], [3.0, 3.0, 0.0], [5.0, 5.0, 0.0]])
    to = frm + np.array([0.0, 0.0, 1.0])
    pos = np.array([[1.3, 1.0, 0.5], [3.6, 3.0, 1.4], [np.nan, np.nan, np.nan]])
    found = breaches(pos, HALL, PhasePlan("take-off", frm, to))
    assert list(found) == [1] and "0.72 m off its planned path during take-off" in found[1]
    assert breaches(pos[:1], Fence(None, None, 0.2), PhasePlan("take-off", frm[:1], to[:1]))  # no arena known


@pytest.mark.realtime
def test_a_drone_pushed_off_its_take_off_column_aborts_the_flight_naming_it_and_the_phase(bundles, tmp_path) -> None:
    """Another program sends drone 2 a go_to 3 m sideways as it takes off: the take-off's geofence aborts the
    flight, naming drone 2 and the phase (before, the take-off compared the state with itself)."""
    bundle = read_bundle(bundles["thesis4"])
    run_dir = tmp_path / "run"
    init_drivers()
    with simulate(bundle, noise=0.0) as sim:
        def push() -> None:
            deadline = time.monotonic() + 60
            while not (run_dir / "2.csv").exists() and time.monotonic() < deadline:  # the logs open at take-off
                time.sleep(0.02)
            driver = get_link_driver(sim.uris[1], lambda *_: None, lambda *_: None)
            x, y, _ = bundle.drones[1].start
            HighLevelCommander(_Driver(driver)).go_to(float(x) + 3.0, float(y), 0.8, 0.0, 1.0, group_mask=0)
            threading.Thread(target=driver.close, daemon=True).start()

        pusher = threading.Thread(target=push, daemon=True)
        pusher.start()
        result = fly(bundles["thesis4"], sim.uris, QUICK, run_dir=run_dir)
        pusher.join(5)
    assert not result.ok and result.stage == "flight"
    second = result.drones[1]
    assert second.reason is not None and second.reason.startswith("geofence: "), second.reason
    assert "during take-off" in second.reason
    assert result.reason is not None and "drone 2: geofence" in result.reason

"""Upload and go: fly a compiled bundle on Crazyflies through cflib, started in sync, with logs and safe aborts.

Library API (the `mapfly go` command is a thin layer over it):
- `fly(bundle_dir, uris, options, run_dir=, observer=, link_factory=) -> RunResult`: the whole sequence.
- `Flight(bundle, uris, options)`: the same steps one by one (connect, preflight, upload, takeoff,
  move_to_start, start, wait, land, disconnect) for lab scripts; its `phase` says where it stands. Leaving
  `with Flight(...)` by any exception while airborne lands every drone before the links close.
- `uploader.protocol.DroneLink`: what the flight needs of one drone (cflib's `CrazyflieLink`, or a fake).
- `compiler.pads.bundle_pads(bundle, given=None)`: where each drone must stand before take-off and where it lands
  (the scene's pads, `given` ones from any other source as `GivenPads`, else below its start and goal unless
  another drone's column is there); the preflight checks the drones stand there and that take-off, move to start
  and landing keep every pair apart by the bundle's margin (`Flight(..., pads=given)` flies from given pads).
- `map_by_order(names, uris)`, `map_by_name(names, crazyflies_yaml)`, `map_by_bundle(bundle)`: which URI flies
  which drone.
- How flights end: one abort path (`Flight.abort`) for every failure and signal (`uploader.interrupts`: SIGINT,
  SIGTERM, SIGHUP; a second Ctrl-C within 2 s while landing is the emergency stop); motors cut only on the floor;
  each drone's `ending` (`uploader.endings`: landed, not confirmed down, stopped in the air); the geofence in every
  phase (`uploader.geofence`); a lock per drone URI (`uploader.locks`); a watchdog process that lands the drones (on
  the same contingency) if the flying process dies (`uploader.watchdog`, started by `fly`;
  `Flight(..., watchdog=Watchdog())` in a script).

A lab script, step by step (each step raises PreflightError before take-off, FlightError after):

    from uploader import Flight, FlightOptions, Stage, read_bundle, record
    from uploader.runlog import RunFolder

    bundle = read_bundle("out/bundle")
    run = RunFolder.create("runs/today", bundle.path)
    with Flight(bundle, ["radio://0/80/2M/E7E7E7E701", "radio://0/80/2M/E7E7E7E702"],
                FlightOptions(log_rate=100), run=run) as flight:
        flight.connect(); flight.preflight(); flight.upload()
        flight.takeoff(); flight.move_to_start(); flight.start(); flight.wait(); flight.land()
    record(run, bundle, flight.result(Stage.DONE, None))  # run.json
"""

import logging

from uploader.errors import FlightError, LinkError, PreflightError
from uploader.flight import DroneResult, Flight, FlightOptions, Observer, Outcome, Phase, RunResult, SkewSource, Stage
from uploader.link import CrazyflieLink
from uploader.mapping import load_crazyflies, map_by_bundle, map_by_name, map_by_order
from uploader.preflight import PreflightLimits
from uploader.run import fly, read_bundle, record

logging.getLogger(__name__).addHandler(logging.NullHandler())
# cflib logs a failed link with its traceback (20 lines per drone without a radio) through logging's last-resort
# handler; the flight turns each into a one-line reason: they stay out of the terminal unless a script sets up logging.
logging.getLogger("cflib").addHandler(logging.NullHandler())

__all__ = [
    "CrazyflieLink",
    "DroneResult",
    "Flight",
    "FlightError",
    "FlightOptions",
    "LinkError",
    "Observer",
    "Outcome",
    "Phase",
    "PreflightError",
    "PreflightLimits",
    "RunResult",
    "SkewSource",
    "Stage",
    "fly",
    "load_crazyflies",
    "map_by_bundle",
    "map_by_name",
    "map_by_order",
    "read_bundle",
    "record",
]

"""Upload and go: fly a compiled bundle on Crazyflies through cflib, started in sync, with logs and safe aborts.

Library API (the `mapfly go` command is a thin layer over it):
- `fly(bundle_dir, uris, options, run_dir=, observer=, start_receipts=) -> RunResult`: the whole sequence.
- `Flight(bundle, uris, options)`: the same steps one by one (connect, preflight, upload, takeoff,
  move_to_start, start, wait, land, disconnect) for lab scripts.
- `map_by_order(names, uris)`, `map_by_name(names, crazyflies_yaml)`: which URI flies which drone.
"""

import logging

from uploader.errors import FlightError, LinkError, PreflightError
from uploader.flight import DroneResult, Flight, FlightOptions, Observer, RunResult
from uploader.link import CrazyflieLink
from uploader.mapping import load_crazyflies, map_by_name, map_by_order
from uploader.preflight import Limits
from uploader.run import fly, read_bundle

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "CrazyflieLink",
    "DroneResult",
    "Flight",
    "FlightError",
    "FlightOptions",
    "Limits",
    "LinkError",
    "Observer",
    "PreflightError",
    "RunResult",
    "fly",
    "load_crazyflies",
    "map_by_name",
    "map_by_order",
    "read_bundle",
]

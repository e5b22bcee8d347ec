"""Upload one drone's trajectory: write it, read it back and compare, define it and put the drone in the start
group (the formats the firmware takes are `FORMATS`)."""

from __future__ import annotations

from cflib.crazyflie.high_level_commander import HighLevelCommander

from uploader.observer import Observer
from uploader.options import FlightOptions
from uploader.protocol import DroneLink
from uploader.swarm import Drone, Refused

#: trajectory format (formats.bundle) → the high-level commander's trajectory type
FORMATS = {"poly4d": HighLevelCommander.TRAJECTORY_TYPE_POLY4D,
           "compressed": HighLevelCommander.TRAJECTORY_TYPE_POLY4D_COMPRESSED}


def upload(d: Drone, link: DroneLink, options: FlightOptions, observer: Observer) -> None:
    """Upload the drone's trajectory, read it back and compare (`Refused` at the first byte that differs), define
    it as `options.trajectory_id` and set the drone's group mask to `options.group`."""
    data = bytes(d.plan.data)
    observer.status(d.name, f"uploading {len(data)} bytes")
    link.write_trajectory(data, lambda done: observer.upload(d.name, done, len(data)))
    observer.status(d.name, "verifying")
    back = link.read_trajectory(len(data))
    if back != data:
        first = next((i for i, (a, b) in enumerate(zip(back, data, strict=False)) if a != b),
                     min(len(back), len(data)))
        raise Refused(f"read-back differs from the upload at byte {first} of {len(data)}")
    link.hl.define_trajectory(options.trajectory_id, 0, d.plan.n_pieces, type=FORMATS[d.plan.format])
    if link.has_param("hlCommander.groupmask"):
        link.set_param("hlCommander.groupmask", options.group)  # confirmed by the drone's echo
    else:
        link.hl.set_group_mask(options.group)
    observer.status(d.name, f"uploaded and verified ({len(data)} bytes)")

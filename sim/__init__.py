"""Simulated Crazyflie 2.1 swarm: a CRTP-over-UDP server for the real cflib, and a fast-forward API.

See sim/README.md. `sim.server.SimSwarm` serves drones over UDP in real time; `sim.fastforward.fly` flies the
same planner, controller and physics without UDP, many times faster than real time.
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())

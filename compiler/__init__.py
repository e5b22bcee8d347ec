"""compiler: MAPF^R schedule → smooth degree-7 Crazyflie trajectories, verified, fitted to memory, bundled."""

import logging

from compiler.errors import InfeasibleError
from compiler.pipeline import CompileResult, DroneResult, compile_schedule
from compiler.trajectory import Trajectory

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["CompileResult", "DroneResult", "InfeasibleError", "Trajectory", "compile_schedule"]

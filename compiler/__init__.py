"""compiler: MAPF^R schedule → smooth degree-7 Crazyflie trajectories, verified, fitted to memory, bundled."""

import logging

from compiler.errors import InfeasibleError
from compiler.pipeline import CompileResult, compile_schedule

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["CompileResult", "InfeasibleError", "compile_schedule"]

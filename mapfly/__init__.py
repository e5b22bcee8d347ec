"""mapfly: plan, compile, upload and fly collision-free Crazyflie swarms — the library API and the `mapfly` command.

The stage functions (`load`, `plan`, `compile`, `fly`, `simulate`, `evaluate`) live in `mapfly.api`; they are
imported on first use so that `import mapfly` stays fast.
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["compile", "evaluate", "fly", "load", "plan", "simulate"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("mapfly.api"), name)
    raise AttributeError(f"module 'mapfly' has no attribute {name!r}")

"""mapfly: plan, compile, upload and fly collision-free Crazyflie swarms — the library API and the `mapfly` command.

The stage functions (`load`, `validate`, `plan`, `compile`, `load_bundle`, `fly`, `simulate`, `evaluate`, `plot`)
live in `mapfly.api`; they are imported on first use so that `import mapfly` stays fast, and a type checker sees
them with their real signatures.
"""

from __future__ import annotations

import importlib
import logging
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mapfly.api import compile, evaluate, fly, load, load_bundle, plan, plot, simulate, validate

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["compile", "evaluate", "fly", "load", "load_bundle", "plan", "plot", "simulate", "validate"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("mapfly.api"), name)
    raise AttributeError(f"module 'mapfly' has no attribute {name!r}")

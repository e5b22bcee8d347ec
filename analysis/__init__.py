"""Flight metrics, plots and animations of runs and bundles.

    from analysis import evaluate_run, plot_run, plot_bundle, animate, load_view, view_html
    metrics = evaluate_run("runs/2026-12-13T22-00-00")      # RunMetrics; .to_json() is `mapfly eval --json`
    plot_run("runs/…", "run.png"); plot_bundle("out/bundle", "bundle.png"); animate("runs/…", "swarm.gif")
    page = view_html(load_view("runs/…"))                     # the 3D viewer of `mapfly view`, one HTML page

The names are imported on first use, so `import analysis.metrics` does not pull in matplotlib.
"""

from __future__ import annotations

import importlib
import logging
from typing import Any

logging.getLogger(__name__).addHandler(logging.NullHandler())

_EXPORTS = {
    "evaluate_run": "analysis.runs",
    "load_run": "analysis.runs",
    "evaluate_flights": "analysis.evaluate",
    "best_and_worst": "analysis.evaluate",
    "FlownTrack": "analysis.evaluate",
    "Mission": "analysis.evaluate",
    "RunMetrics": "analysis.evaluate",
    "DroneMetrics": "analysis.evaluate",
    "plot_run": "analysis.show",
    "plot_bundle": "analysis.show",
    "animate": "analysis.show",
    "load_view": "analysis.viewer",
    "view_html": "analysis.viewer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")

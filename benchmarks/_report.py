"""What the small benchmarks print, also kept in benchmarks/results/<name>.txt (written atomically at the end)."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

from core.files import atomic_write_text

RESULTS = Path(__file__).resolve().parent / "results"


class Report:
    """Lines printed as they come and saved together, with when and where they were measured."""

    def __init__(self, name: str) -> None:
        self.path = RESULTS / f"{name}.txt"
        self.lines = [f"# {name}: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
                      f"{os.cpu_count()} cores, Python {platform.python_version()}"]

    def line(self, text: str) -> None:
        print(text, flush=True)
        self.lines.append(text)

    def save(self) -> None:
        atomic_write_text(self.path, "\n".join(self.lines) + "\n")
        print(f"wrote {self.path}")

"""The project's exception hierarchy: one base error, a few specific ones with what a user can act on."""

from __future__ import annotations


class MapflyError(Exception):
    """Base of every error mapfly raises on purpose."""


class InputError(MapflyError):
    """Bad user input: a file, a line (when known) and what was expected, in one line."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None) -> None:
        self.file = file
        self.line = line
        self.reason = message
        where = ""
        if file is not None:
            where = f"{file}:{line}: " if line is not None else f"{file}: "
        super().__init__(f"{where}{message}")


class ModelError(InputError):
    """A model object (scene, roadmap, agent, schedule) that contradicts itself or its problem."""


class UsageError(MapflyError):
    """A library call made in the wrong order or state (a script's mistake, e.g. a flight step out of turn)."""

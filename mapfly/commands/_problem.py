"""Shared command-line options naming a problem: `--scene S.yaml`, or `--map M.mapR --agents A.kruR` (boOX files)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from core.errors import InputError

if TYPE_CHECKING:
    from core.model import Problem


def add_problem_args(parser: argparse.ArgumentParser) -> None:
    """Add the mutually exclusive `--scene` | `--map` (with `--agents`) options to a command's parser."""
    group = parser.add_argument_group("problem (one of)")
    choice = group.add_mutually_exclusive_group(required=True)
    choice.add_argument("--scene", metavar="S.yaml", help="YAML scene file (arena, obstacles, roadmap, agents)")
    choice.add_argument("--map", metavar="M.mapR", help="boOX map (needs --agents); 2D lines fly at z = 1.0 m")
    group.add_argument("--agents", metavar="A.kruR", help="boOX agents (kruhobots), with --map")


def load_problem_from_args(args: argparse.Namespace) -> Problem:
    """The problem the options name; InputError for a wrong combination or a bad file."""
    from formats.boox import load_problem
    from formats.scene import load_scene

    if args.scene is not None:
        if args.agents is not None:
            raise InputError("--agents goes with --map, not --scene (a scene lists its agents)")
        return load_scene(args.scene)
    if args.agents is None:
        raise InputError("--map needs --agents A.kruR")
    return load_problem(args.map, args.agents)

"""The runtime dependencies in pyproject.toml are exactly what the packages import (benchmark-only ones are extras)."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[2]
PACKAGES = ("core", "formats", "mapf", "compiler", "uploader", "sim", "analysis", "mapfly")
#: distribution name → the module it is imported as
MODULE_OF = {"python-sat": "pysat", "pyyaml": "yaml", "pillow": "PIL"}
#: imported only through another dependency's API, named here with where: matplotlib's PillowWriter writes GIFs
INDIRECT = {"pillow": "PillowWriter"}
#: optional features: imported lazily, with a message naming the extra when missing (`mapfly[mocap]`)
OPTIONAL = {"motioncapture": "mocap"}


def _imports() -> tuple[set[str], str]:
    found: set[str] = set()
    text = ""
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            source = path.read_text()
            text += source
            for node in ast.walk(ast.parse(source)):
                if isinstance(node, ast.Import):
                    found |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found.add(node.module.split(".")[0])
    third = {m for m in found - set(PACKAGES) if m not in sys.stdlib_module_names} - {"mpl_toolkits"}  # matplotlib's
    return third, text


def test_runtime_dependencies_are_what_the_packages_import() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {re.split(r"[<>=!~\[; ]", d, maxsplit=1)[0].lower() for d in project["dependencies"]}
    imported, text = _imports()
    declared = {MODULE_OF.get(n, n) for n in names if n not in INDIRECT}
    required = imported - set(OPTIONAL)
    assert declared == required, f"declared but not imported: {declared - required}; imported, undeclared: " \
                                 f"{required - declared}"
    for module, extra in OPTIONAL.items():
        assert module in imported and any(d.startswith(module) for d in project["optional-dependencies"][extra])
        assert f"mapfly[{extra}]" in text  # the message that says how to get it
    for name, use in INDIRECT.items():
        assert name in names and use in text
    assert "cvxpy" not in names and any(d.startswith("cvxpy") for d in project["optional-dependencies"]["bench"])

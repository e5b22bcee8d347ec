"""uploader/ reads as small parts behind `Flight`: no module reaches into another's private names, neither a
module's (`from uploader.x import _name`, `x._name`) nor an object's (`flight._timeline`: state another part needs
is public on the part that owns it)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "uploader"


def private_reach_ins(tree: ast.Module, module: str) -> list[str]:
    """`from uploader.x import _name`, and `obj._name` on anything but self, cls or an imported outside module (a
    standard library's own private type, e.g. `signal._HANDLER`)."""
    outside = {a.asname or a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names
               if not a.name.startswith("uploader")}
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("uploader"):
            bad += [f"{module}:{node.lineno} from {node.module} import {a.name}" for a in node.names
                    if a.name.startswith("_")]
        elif (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
              and not (isinstance(node.value, ast.Name) and node.value.id in {"self", "cls", *outside})):
            bad.append(f"{module}:{node.lineno} {ast.unparse(node)}")
    return bad


def test_no_uploader_module_reaches_into_private_names() -> None:
    bad = [b for p in sorted(PACKAGE.glob("*.py")) for b in private_reach_ins(ast.parse(p.read_text()), p.stem)]
    assert bad == []


def test_the_check_sees_an_objects_private_state() -> None:
    tree = ast.parse("import signal\nfrom uploader.flight import _leave_time\n"
                     "def f(flight, h: signal._HANDLER):\n    flight._move_above_pads()\n    self._ok = 1\n")
    assert private_reach_ins(tree, "m") == ["m:2 from uploader.flight import _leave_time",
                                            "m:4 flight._move_above_pads"]

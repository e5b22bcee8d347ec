"""Which Crazyflie flies which bundle drone: URIs in bundle order, by name in Crazyswarm2's crazyflies.yaml, or
the URIs the scene gave (carried in the bundle)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from core.errors import InputError

if TYPE_CHECKING:
    from formats.bundle import Bundle

#: URI schemes cflib has drivers for (radio, USB, UDP for simulators, PRRT, TCP).
_URI = re.compile(r"^(radio|usb|udp|prrt|tcp)://\S+$")
_BOOL_TAG = "tag:yaml.org,2002:bool"


@dataclass(frozen=True)
class Robot:
    """One entry of crazyflies.yaml: its name, URI, whether it is enabled, and the line it starts on (1-based)."""

    name: str
    uri: str
    enabled: bool
    line: int


def check_uri(uri: str, file: str | None = None, line: int | None = None) -> str:
    """The URI unchanged, or an InputError saying which schemes cflib understands."""
    if not _URI.match(uri):
        raise InputError(f"bad URI {uri!r}: expected radio://, usb://, udp://, prrt:// or tcp://…", file, line)
    return uri


def map_by_order(names: Sequence[str], uris: Sequence[str]) -> dict[str, str]:
    """Drone name → URI, pairing the bundle's drones in order with the URIs given."""
    if len(uris) != len(names):
        raise InputError(f"expected {len(names)} URIs (one per drone of the bundle, in bundle order), got {len(uris)}")
    if len(set(uris)) != len(uris):
        raise InputError("expected distinct URIs, got a URI twice")
    return {name: check_uri(uri) for name, uri in zip(names, uris, strict=True)}


def map_by_bundle(bundle: Bundle) -> dict[str, str]:
    """Each drone on the URI its scene gave it (carried in the bundle), when no other source is named."""
    missing = [d.name for d in bundle.drones if not d.uri]
    if missing:
        raise InputError(f"drone {missing[0]} has no URI in the bundle (its scene gave none): expected --uris, "
                         "--crazyflies or --sim", str(bundle.path / "manifest.json"))
    return map_by_order([d.name for d in bundle.drones], [str(d.uri) for d in bundle.drones])


def load_crazyflies(path: str | Path) -> dict[str, Robot]:
    """The robots of a Crazyswarm2 crazyflies.yaml (`robots: {name: {uri, enabled, …}}`), by name."""
    file = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", file) from exc
    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(f"not valid YAML: {getattr(exc, 'problem', exc)}", file,
                         mark.line + 1 if mark else None) from exc
    robots_node = _mapping_value(root, "robots") if isinstance(root, yaml.MappingNode) else None
    if not isinstance(robots_node, yaml.MappingNode):
        raise InputError("expected a top-level 'robots:' mapping of robot names", file, 1)
    robots: dict[str, Robot] = {}
    for key, node in robots_node.value:
        name, line = str(key.value), key.start_mark.line + 1
        if not isinstance(node, yaml.MappingNode):
            raise InputError(f"robot {name}: expected a mapping with 'uri'", file, line)
        uri_node = _mapping_value(node, "uri")
        if not isinstance(uri_node, yaml.ScalarNode):
            raise InputError(f"robot {name}: expected a 'uri:' entry", file, line)
        enabled_node = _mapping_value(node, "enabled")
        enabled = True
        if enabled_node is not None:
            if not (isinstance(enabled_node, yaml.ScalarNode) and enabled_node.tag == _BOOL_TAG):
                raise InputError(f"robot {name}: expected 'enabled: true|false'", file,
                                 enabled_node.start_mark.line + 1)
            enabled = enabled_node.value.lower() in ("true", "yes", "on")
        uri_line = uri_node.start_mark.line + 1
        robots[name] = Robot(name, check_uri(str(uri_node.value), file, uri_line), enabled, line)
    return robots


def map_by_name(names: Sequence[str], path: str | Path) -> dict[str, str]:
    """Drone name → URI from crazyflies.yaml: the robot named like the drone, else `cf<name>` (Crazyswarm's cf1…)."""
    robots = load_crazyflies(path)
    out: dict[str, str] = {}
    for name in names:
        robot = robots.get(name) or robots.get(f"cf{name}")
        if robot is None:
            raise InputError(f"no robot named {name!r} or 'cf{name}' for drone {name} of the bundle", str(path))
        if not robot.enabled:
            raise InputError(f"robot {robot.name} (drone {name} of the bundle) is disabled", str(path), robot.line)
        out[name] = robot.uri
    uris = list(out.values())
    if len(set(uris)) != len(uris):
        raise InputError("two drones of the bundle map to robots with the same URI", str(path))
    return out


def _mapping_value(node: yaml.MappingNode, key: str) -> yaml.Node | None:
    """The value node under `key` in a YAML mapping node, or None."""
    for k, v in node.value:
        if isinstance(k, yaml.ScalarNode) and k.value == key:
            return v
    return None

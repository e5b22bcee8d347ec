"""Crazyswarm2's crazyflies.yaml, fully: robots, robot types and the firmware parameters for all of them.

Layout (Crazyswarm2's crazyflie/config/crazyflies.yaml):

    robots:       NAME: {enabled, uri, initial_position: [x, y, z], type: TYPE, firmware_params: {group: {name: v}}}
    robot_types:  TYPE: {motion_capture: {enabled, marker, dynamics}, battery: {voltage_warning, voltage_critical},
                         firmware_params: …}
    all:          {firmware_params: …}

A robot's firmware parameters are `all`'s, overridden by its type's, overridden by its own (Crazyswarm2's order).
Keys mapfly does not act on (Crazyswarm2's firmware_logging, broadcasts, big_quad, …, and unknown ones) are kept
in `Crazyflies.ignored` as one line each with file and line, which the commands print as warnings: nothing is
dropped silently. A mistake is an InputError naming the file, the line and the key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from core.errors import InputError

_BOOL = "tag:yaml.org,2002:bool"
#: Keys of Crazyswarm2's layout that mapfly reads; other keys of that layout it knows but does not use.
_ROBOT_KEYS = {"enabled", "uri", "initial_position", "type", "firmware_params"}
_TYPE_KEYS = {"motion_capture", "battery", "firmware_params"}
_ALL_KEYS = {"firmware_params"}
_TOP_KEYS = {"robots", "robot_types", "all", "fileversion"}
_UNUSED = {"firmware_logging", "broadcasts", "big_quad", "connection", "reference_frame", "role", "lighthouse"}
#: Parameters the firmware clears itself after acting on them: set, never compared on read-back.
TRIGGERS = frozenset({"kalman.resetEstimation"})


@dataclass(frozen=True)
class FirmwareParam:
    """One firmware parameter to set: `group.name`, its value, and where the file gave it."""

    name: str
    value: float
    file: str
    line: int


@dataclass(frozen=True)
class RobotType:
    """A robot type: whether motion capture tracks it (its marker and dynamics configuration) and its battery
    limits (V), None where the file gives none."""

    name: str
    line: int
    mocap: bool = True
    marker: str | None = None
    dynamics: str | None = None
    voltage_warning: float | None = None
    voltage_critical: float | None = None
    mocap_stated: bool = False  # the file says motion_capture.enabled (else `mocap` is the default)


@dataclass(frozen=True)
class Robot:
    """One robot: name, URI, enabled, the line it starts on (1-based), where it sits (m) if given, its type and
    its merged firmware parameters."""

    name: str
    uri: str
    enabled: bool
    line: int
    initial_position: np.ndarray | None = None
    type: RobotType | None = None
    params: tuple[FirmwareParam, ...] = ()


@dataclass(frozen=True)
class Crazyflies:
    """A crazyflies.yaml: robots and types by name, and one line per key mapfly does not act on."""

    file: str
    robots: dict[str, Robot]
    types: dict[str, RobotType]
    ignored: tuple[str, ...] = field(default=())
    lighthouse: bool = False  # a top-level `lighthouse:` section (Crazyswarm2's base stations)


def check_uri(uri: str, file: str | None = None, line: int | None = None) -> str:
    """The URI unchanged, or an InputError saying which schemes cflib understands."""
    if not re.match(r"^(radio|usb|udp|prrt|tcp)://\S+$", uri):
        raise InputError(f"bad URI {uri!r}: expected radio://, usb://, udp://, prrt:// or tcp://…", file, line)
    return uri


class _Reader:
    """Walks the composed YAML, keeping the file for errors and the keys it does not act on."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.ignored: list[str] = []

    def fail(self, node: yaml.Node, message: str) -> InputError:
        return InputError(message, self.file, node.start_mark.line + 1)

    def mapping(self, node: yaml.Node | None, where: str) -> list[tuple[str, yaml.Node, yaml.Node]]:
        if node is None or (isinstance(node, yaml.ScalarNode) and node.tag == "tag:yaml.org,2002:null"):
            return []
        if not isinstance(node, yaml.MappingNode):
            raise self.fail(node, f"{where}: expected a mapping")
        return [(str(k.value), k, v) for k, v in node.value]

    def keys(self, node: yaml.Node, where: str, known: set[str]) -> dict[str, yaml.Node]:
        out = {}
        for key, knode, value in self.mapping(node, where):
            if key in known:
                out[key] = value
            else:
                what = "a Crazyswarm2 key mapfly does not use" if key in _UNUSED else "unknown key"
                self.ignored.append(f"{self.file}:{knode.start_mark.line + 1}: {where}.{key}: {what}, ignored")
        return out

    def boolean(self, node: yaml.Node, where: str) -> bool:
        if not (isinstance(node, yaml.ScalarNode) and node.tag == _BOOL):
            raise self.fail(node, f"{where}: expected true or false")
        return node.value.lower() in ("true", "yes", "on")

    def number(self, node: yaml.Node, where: str) -> float:
        if isinstance(node, yaml.ScalarNode) and node.tag == _BOOL:
            return 1.0 if node.value.lower() in ("true", "yes", "on") else 0.0
        try:
            value = float(node.value) if isinstance(node, yaml.ScalarNode) else math.nan
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise self.fail(node, f"{where}: expected a number, got {getattr(node, 'value', '…')!r}")
        return value

    def text(self, node: yaml.Node, where: str) -> str:
        if not isinstance(node, yaml.ScalarNode):
            raise self.fail(node, f"{where}: expected a name")
        return str(node.value)

    def params(self, node: yaml.Node | None, where: str) -> dict[str, FirmwareParam]:
        out = {}
        for group, gnode, names in self.mapping(node, where):
            if not isinstance(names, yaml.MappingNode):
                raise self.fail(gnode, f"{where}.{group}: expected a mapping of parameter names to values")
            for name, knode, value in self.mapping(names, f"{where}.{group}"):
                full = f"{group}.{name}"
                out[full] = FirmwareParam(full, self.number(value, f"{where}.{full}"), self.file,
                                          knode.start_mark.line + 1)
        return out


def load_config(path: str | Path) -> Crazyflies:
    """Read and check a crazyflies.yaml (module docstring); InputError with file and line for a mistake."""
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
    if not isinstance(root, yaml.MappingNode) or not isinstance(_value(root, "robots"), yaml.MappingNode):
        raise InputError("expected a top-level 'robots:' mapping of robot names", file, 1)
    r = _Reader(file)
    top = r.keys(root, "", _TOP_KEYS)
    everyone = r.params(r.keys(top["all"], "all", _ALL_KEYS).get("firmware_params"), "all.firmware_params") \
        if "all" in top else {}
    types: dict[str, RobotType] = {}
    type_params: dict[str, dict[str, FirmwareParam]] = {}
    for name, knode, node in r.mapping(top.get("robot_types"), "robot_types"):
        where = f"robot_types.{name}"
        fields = r.keys(node, where, _TYPE_KEYS)
        mocap = r.keys(fields["motion_capture"], f"{where}.motion_capture", {"enabled", "marker", "dynamics"}) \
            if "motion_capture" in fields else {}
        battery = r.keys(fields["battery"], f"{where}.battery", {"voltage_warning", "voltage_critical"}) \
            if "battery" in fields else {}
        volts = {k: r.number(v, f"{where}.battery.{k}") for k, v in battery.items()}
        for k, v in volts.items():
            if not 2.5 <= v <= 4.3:
                raise r.fail(battery[k], f"{where}.battery.{k}: expected 2.5..4.3 V for a LiPo cell, got {v:g}")
        types[name] = RobotType(
            name, knode.start_mark.line + 1,
            mocap=r.boolean(mocap["enabled"], f"{where}.motion_capture.enabled") if "enabled" in mocap else True,
            marker=r.text(mocap["marker"], f"{where}.motion_capture.marker") if "marker" in mocap else None,
            dynamics=r.text(mocap["dynamics"], f"{where}.motion_capture.dynamics") if "dynamics" in mocap else None,
            voltage_warning=volts.get("voltage_warning"), voltage_critical=volts.get("voltage_critical"),
            mocap_stated="enabled" in mocap)
        type_params[name] = r.params(fields.get("firmware_params"), f"{where}.firmware_params")
    robots: dict[str, Robot] = {}
    uris: dict[str, str] = {}
    for name, knode, node in r.mapping(top["robots"], "robots"):
        where, line = f"robots.{name}", knode.start_mark.line + 1
        if not isinstance(node, yaml.MappingNode):
            raise InputError(f"robot {name}: expected a mapping with 'uri'", file, line)
        fields = r.keys(node, where, _ROBOT_KEYS)
        if not isinstance(fields.get("uri"), yaml.ScalarNode):
            raise InputError(f"robot {name}: expected a 'uri:' entry", file, line)
        uri = check_uri(str(fields["uri"].value), file, fields["uri"].start_mark.line + 1)
        if uri in uris:
            raise r.fail(fields["uri"], f"{where}.uri: {uri} is robot {uris[uri]}'s URI too")
        uris[uri] = name
        enabled = True
        if "enabled" in fields:
            if not (isinstance(fields["enabled"], yaml.ScalarNode) and fields["enabled"].tag == _BOOL):
                raise r.fail(fields["enabled"], f"robot {name}: expected 'enabled: true|false'")
            enabled = r.boolean(fields["enabled"], f"{where}.enabled")
        position = None
        if "initial_position" in fields:
            pnode = fields["initial_position"]
            if not (isinstance(pnode, yaml.SequenceNode) and len(pnode.value) == 3):
                raise r.fail(pnode, f"{where}.initial_position: expected [x, y, z] in metres")
            position = np.array([r.number(v, f"{where}.initial_position") for v in pnode.value])
        kind = None
        if "type" in fields:
            tname = r.text(fields["type"], f"{where}.type")
            if tname not in types:
                known = ", ".join(types) or "none"
                raise r.fail(fields["type"], f"{where}.type: robot type {tname!r} is not in robot_types ({known})")
            kind = types[tname]
        merged = {**everyone, **(type_params.get(kind.name, {}) if kind else {}),
                  **r.params(fields.get("firmware_params"), f"{where}.firmware_params")}
        robots[name] = Robot(name, uri, enabled, line, position, kind, tuple(merged.values()))
    lighthouse = any(k == "lighthouse" for k, _, _ in r.mapping(root, ""))
    return Crazyflies(file, robots, types, tuple(r.ignored), lighthouse)


#: The firmware's loco.mode values (lpsTwrTag / lpsTdoa2Tag / lpsTdoa3Tag): which Loco mode a robot flies.
LOCO_MODES = {1.0: "lps-twr", 2.0: "lps-tdoa", 3.0: "lps-tdoa"}


def positioning(config: Crazyflies, robots: list[Robot]) -> str | None:
    """The positioning system (core.errorbudget.Positioning) the file says `robots` fly with, or None where it does
    not say: Loco when every robot sets loco.mode (1 TWR, 2 or 3 TDoA), Lighthouse with a `lighthouse:` section,
    motion capture when every robot's type states motion_capture enabled."""
    modes = {LOCO_MODES.get(p.value) for r in robots for p in r.params if p.name == "loco.mode"}
    if robots and len(modes) == 1 and None not in modes and all(
            any(p.name == "loco.mode" for p in r.params) for r in robots):
        return modes.pop()
    if config.lighthouse:
        return "lighthouse"
    if robots and all(r.type is not None and r.type.mocap_stated and r.type.mocap for r in robots):
        return "mocap"
    return None


def _value(node: yaml.MappingNode, key: str) -> yaml.Node | None:
    """The value node under `key` in a YAML mapping node, or None."""
    for k, v in node.value:
        if isinstance(k, yaml.ScalarNode) and k.value == key:
            return v
    return None

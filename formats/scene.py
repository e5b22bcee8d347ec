"""YAML scene files: arena, obstacle boxes, a roadmap (inline, a `.mapR` file, or a lattice), limits and agents.

```yaml
name: demo                                   # optional
localisation: mocap                          # optional: mocap | lighthouse | lps-twr | lps-tdoa (default mocap)
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2]}    # or {size: [1.8, 1.8, 2]} (lo = 0); optional without a lattice
obstacles: [{lo: [..], hi: [..]}, {center: [..], size: [..]}]
roadmap:                                     # exactly one of:
  vertices: [[x, y, z], ...]                 #   inline, with edges: [[i, j], ...]
  mapR: file.mapR                            #   boOX map, path relative to this file; z: height of 2D lines
  lattice: {spacing: 0.6, connectivity: 6, inset: 0.4, heights: [1.0], obstacle_radius: 0.15}
limits: {vmax: 1.0, amax: 2.0}               # optional
defaults: {speed: 0.5, body: crazyflie | {radius: r} | {ellipsoid: [rx, ry, rz]}, obstacle_radius: 0.15,
           margin: 0.03}
agents: [{name: cf1, start: 0 | [x, y, z] | {near: [x, y, z]}, goal: ..., speed?, body?, obstacle_radius?, uri?,
          pad?: [x, y] | [x, y, z]}]         # pad: where it takes off (z = 0 unless given); needs an arena
teams: {formation: {goals: [g, ...]}}        # optional: members (agents with team: formation, no goal) take
                                             #   the goals in any assignment, each goal one member
agents_file: agents.kruR                     # instead of agents: boOX kruhobots on this roadmap
pads: [[x, y], [x, y, z], ...]               # optional, with an arena: the pads drones take off from and land on
```
Pads (`pad:` of an agent, the `pads:` list; `compiler.pads` flies from and to them) lie inside the arena's
footprint, below its top, outside every obstacle, and no two so close that two drones on them would touch (the
widest agent's body, plus the margin): two drones never share a pad.
Without defaults an agent is a Crazyflie (core.model.CRAZYFLIE_BODY) at DEFAULT_SPEED (0.5 m/s); its obstacle
radius is its own, else the defaults', else a sphere body's radius (CRAZYFLIE_OBSTACLE_RADIUS for an ellipsoid).
`localisation` names the positioning system the lab flies with (core.errorbudget.Positioning, default
DEFAULT_POSITIONING): `mapfly go --sim` and `simulate` fly it, and its error budget is what the margin must cover.
`margin` (m, default the budget of the scene's system at its limits, `core.errorbudget.default_margin`) is kept
beyond every pair's envelope and every obstacle radius by the plan and the compiled flight; with `agents_file`
(boOX kruhobots: radius = envelope) it is 0.
A team has as many goals as members (each a vertex id, a position or {near: …}); the problem is then a
`mapf.teams.TeamProblem` whose members hold the goals in listed order (the fixed-goal mission) until a planner
assigns them. A start or goal given as a position snaps to the nearest vertex, which must lie within SNAP_TOL
(1 cm); given as {near: [x, y, z]} it snaps to the nearest free vertex: with edges, clear for the agent, and
farther from every other agent's start (goal) than two of the widest bodies touching.
A lattice's obstacle radius defaults to the largest of the agents' (with `agents_file` it must be given).
With an arena, every edge must be clear for the widest agent and each start and goal for its agent, plus the
margin (a lattice leaves out what is not) (edgeless
vertices may lie in obstacles, as in the thesis).
Every error names the file and the line (from the YAML node marks) and what was expected.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import re
from collections.abc import Callable, Collection
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from yaml.constructor import SafeConstructor
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from core.bodies import separation_radii
from core.errorbudget import DEFAULT_POSITIONING, SYSTEMS, Positioning, default_margin
from core.errors import InputError, ModelError
from core.files import atomic_write_text, read_text
from core.model import (
    CRAZYFLIE_BODY,
    CRAZYFLIE_OBSTACLE_RADIUS,
    MAX_MARGIN,
    Agent,
    Body,
    Box,
    Limits,
    Pad,
    Problem,
    Roadmap,
    Scene,
)
from formats.boox import DEFAULT_Z, parse_agents, parse_map
from mapf.lattice import CLEARANCE_EPS, lattice_roadmap, segments_clear
from mapf.teams import Team, TeamProblem, teams_of

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Speed (m/s) of agents whose scene sets none: slow enough for a Crazyflie indoors.
DEFAULT_SPEED = 0.5
#: Largest distance (m) from a start/goal position to the vertex it snaps to.
SNAP_TOL = 0.01
#: Largest magnitude of any number in a scene (m, m/s, …): beyond it a value is a typing mistake, and squares of it
#: overflow float64 in the geometry.
MAX_NUMBER = 1e6
#: A plain scalar in exponent notation without a dot (1e6, -2E-3), which PyYAML leaves a string.
_EXPONENT = re.compile(r"[-+]?\d+[eE][-+]?\d+")
#: The link schemes cflib understands (uploader.mapping checks --uris and crazyflies.yaml the same way).
_URI = re.compile(r"^(radio|usb|udp|prrt|tcp)://\S+$")


@dataclass(frozen=True)
class _Ctx:
    """Where the YAML came from: file name for errors and folder for relative paths."""

    file: str
    folder: Path

    def error(self, node: Node, message: str) -> InputError:
        return InputError(message, self.file, node.start_mark.line + 1)


def _read_named(ctx: _Ctx, node: Node, what: str) -> tuple[str, Path]:
    """The text of the file a scene names at `node` (relative to the scene); unreadable: the scene's line says so."""
    path = ctx.folder / _string(ctx, node, what)
    try:
        return read_text(path), path
    except InputError as exc:
        raise ctx.error(node, f"{what}: {path}: {exc.reason}") from None


def _value(node: Node) -> Any:
    """The plain Python value of a YAML node (safe types only)."""
    return SafeConstructor().construct_object(node, deep=True)


def _mapping(ctx: _Ctx, node: Node, what: str, allowed: set[str], required: Collection[str] = ()) -> dict[str, Node]:
    """A mapping node's entries by key; unknown or missing keys are errors on their lines."""
    if not isinstance(node, MappingNode):
        raise ctx.error(node, f"{what}: expected a mapping with keys {sorted(allowed)}")
    out: dict[str, Node] = {}
    for k, v in node.value:
        key = _value(k)
        if key not in allowed:
            raise ctx.error(k, f"{what}: unknown key {key!r} (expected one of {sorted(allowed)})")
        if key in out:
            raise ctx.error(k, f"{what}: key {key!r} given twice")
        out[key] = v
    missing = sorted(set(required) - out.keys())
    if missing:
        raise ctx.error(node, f"{what}: missing key(s) {', '.join(missing)}")
    return out


def _number(ctx: _Ctx, node: Node, what: str, positive: bool = False) -> float:
    v = _value(node) if isinstance(node, ScalarNode) else None
    if isinstance(v, str) and isinstance(node, ScalarNode) and node.style is None and _EXPONENT.fullmatch(v):
        v = float(v)  # YAML 1.1 (PyYAML) reads 1e6 without a dot as a string; YAML 1.2 and users mean a number
    try:
        x = float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan
    except OverflowError:  # an integer of hundreds of digits
        x = math.nan
    if not math.isfinite(x) or abs(x) > MAX_NUMBER or (positive and x <= 0):
        raise ctx.error(node, f"{what}: expected a {'positive ' if positive else ''}number"
                        f"{'' if math.isfinite(x) and abs(x) <= MAX_NUMBER else f' of at most {MAX_NUMBER:g}'}")
    return x


def _integer(ctx: _Ctx, node: Node, what: str) -> int:
    v = _value(node) if isinstance(node, ScalarNode) else None
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ctx.error(node, f"{what}: expected an integer >= 0")
    return v


def _string(ctx: _Ctx, node: Node, what: str) -> str:
    v = _value(node) if isinstance(node, ScalarNode) else None
    if v is None or isinstance(v, list | dict) or str(v) == "":
        raise ctx.error(node, f"{what}: expected a non-empty string")
    return str(v)


def _list(ctx: _Ctx, node: Node, what: str) -> list[Node]:
    if not isinstance(node, SequenceNode):
        raise ctx.error(node, f"{what}: expected a list")
    return list(node.value)


def _vector(ctx: _Ctx, node: Node, what: str, n: int = 3, positive: bool = False) -> np.ndarray:
    items = _list(ctx, node, what)
    if len(items) != n:
        raise ctx.error(node, f"{what}: expected a list of {n} numbers, got {len(items)} items")
    return np.array([_number(ctx, x, what, positive) for x in items])


def _model(ctx: _Ctx, node: Node, build: Callable[[], Any]) -> Any:
    """Build a model object, turning its ModelError into an InputError at this node's line."""
    try:
        return build()
    except ModelError as exc:
        raise ctx.error(node, exc.reason) from None


def _box(ctx: _Ctx, node: Node, what: str) -> Box:
    m = _mapping(ctx, node, what, {"lo", "hi", "center", "size"})
    if set(m) == {"lo", "hi"}:
        lo, hi = _vector(ctx, m["lo"], f"{what} lo"), _vector(ctx, m["hi"], f"{what} hi")
    elif set(m) == {"center", "size"}:
        c, s = _vector(ctx, m["center"], f"{what} center"), _vector(ctx, m["size"], f"{what} size", positive=True)
        lo, hi = c - s / 2, c + s / 2
    elif set(m) == {"size"}:
        lo, hi = np.zeros(3), _vector(ctx, m["size"], f"{what} size", positive=True)
    else:
        raise ctx.error(node, f"{what}: expected {{lo, hi}}, {{center, size}} or {{size}}")
    return _model(ctx, node, lambda: Box(lo, hi))


def _body(ctx: _Ctx, node: Node, what: str) -> Body:
    if isinstance(node, ScalarNode) and _value(node) == "crazyflie":
        return CRAZYFLIE_BODY
    m = _mapping(ctx, node, what, {"radius", "ellipsoid"})
    if set(m) == {"radius"}:
        return Body.sphere(_number(ctx, m["radius"], f"{what} radius", positive=True))
    if set(m) == {"ellipsoid"}:
        return Body(_vector(ctx, m["ellipsoid"], f"{what} ellipsoid", positive=True))
    raise ctx.error(node, f"{what}: expected 'crazyflie', {{radius: r}} or {{ellipsoid: [rx, ry, rz]}}")


@dataclass(frozen=True)
class _AgentSpec:
    """An agent as written, before its start and goal are resolved against the roadmap."""

    node: Node
    name: str
    start: Node
    goal: Node
    speed: float
    body: Body
    obstacle_radius: float
    uri: str | None
    pad: Node | None = None
    team: str | None = None


def _margin(ctx: _Ctx, node: Node | None, default: float) -> float:
    """The scene's margin (m): `defaults.margin`, else `default` (its system's budget)."""
    if node is None:
        return default
    m = _mapping(ctx, node, "defaults", {"speed", "body", "obstacle_radius", "margin"})
    if "margin" not in m:
        return default
    margin = _number(ctx, m["margin"], "defaults margin")
    if not (np.isfinite(margin) and 0 <= margin <= MAX_MARGIN):
        raise ctx.error(m["margin"], f"defaults margin: expected metres in 0..{MAX_MARGIN:g}, got {margin}")
    return margin


def _localisation(ctx: _Ctx, node: Node | None) -> Positioning:
    """The scene's positioning system: `localisation`, else DEFAULT_POSITIONING."""
    if node is None:
        return DEFAULT_POSITIONING
    name = _string(ctx, node, "localisation")
    try:
        return Positioning(name)
    except ValueError:
        raise ctx.error(node, f"localisation: expected one of {', '.join(SYSTEMS)}, got {name!r}") from None


def _defaults(ctx: _Ctx, node: Node | None) -> tuple[float, Body, float | None]:
    """Default speed, body and obstacle radius (None = follow the body) of the scene's agents."""
    if node is None:
        return DEFAULT_SPEED, CRAZYFLIE_BODY, None
    m = _mapping(ctx, node, "defaults", {"speed", "body", "obstacle_radius", "margin"})
    speed = _number(ctx, m["speed"], "defaults speed", positive=True) if "speed" in m else DEFAULT_SPEED
    body = _body(ctx, m["body"], "defaults body") if "body" in m else CRAZYFLIE_BODY
    orad = _number(ctx, m["obstacle_radius"], "defaults obstacle_radius") if "obstacle_radius" in m else None
    return speed, body, orad


def _obstacle_radius_for(body: Body) -> float:
    """A sphere's own radius; for an ellipsoid (a Crazyflie's downwash shape) the Crazyflie's obstacle radius."""
    return float(body.radii[0]) if body.is_sphere else CRAZYFLIE_OBSTACLE_RADIUS


def _agent_specs(ctx: _Ctx, node: Node, defaults: tuple[float, Body, float | None]) -> list[_AgentSpec]:
    speed0, body0, orad0 = defaults
    keys = {"name", "start", "goal", "speed", "body", "obstacle_radius", "uri", "pad", "team"}
    out = []
    for k, item in enumerate(_list(ctx, node, "agents")):
        what = f"agent {k + 1}"
        m = _mapping(ctx, item, what, keys, {"start"})
        if ("goal" in m) == ("team" in m):
            raise ctx.error(item, f"{what}: expected exactly one of 'goal' or 'team' (a team's goals go to its "
                            "members)")
        name = _string(ctx, m["name"], f"{what} name") if "name" in m else str(k + 1)
        speed = _number(ctx, m["speed"], f"agent {name} speed", positive=True) if "speed" in m else speed0
        body = _body(ctx, m["body"], f"agent {name} body") if "body" in m else body0
        if "obstacle_radius" in m:
            orad = _number(ctx, m["obstacle_radius"], f"agent {name} obstacle_radius")
        else:
            orad = orad0 if orad0 is not None else _obstacle_radius_for(body)
        if orad < 0:
            raise ctx.error(m.get("obstacle_radius", item), f"agent {name}: expected obstacle_radius >= 0")
        uri = _string(ctx, m["uri"], f"agent {name} uri") if "uri" in m else None
        if uri is not None and not _URI.match(uri):
            raise ctx.error(m["uri"], f"agent {name} uri: expected a cflib URI (radio://, usb://, udp://, prrt:// or "
                            f"tcp://…), got {uri!r}")
        team = _string(ctx, m["team"], f"agent {name} team") if "team" in m else None
        out.append(_AgentSpec(item, name, m["start"], m.get("goal", item), speed, body, orad, uri, m.get("pad"),
                              team))
    return out


def _inside(scene: Scene | None, p: np.ndarray) -> str:
    """Where a point lies that no body may: ' is inside obstacle k (lo..hi)' or ' is outside the arena', else ''."""
    if scene is None:
        return ""
    for k, box in enumerate(scene.obstacles):
        if np.all(p >= box.lo) and np.all(p <= box.hi):
            return f" is inside obstacle {k + 1} ({box.lo.tolist()}..{box.hi.tolist()})"
    if np.any(p < scene.arena.lo) or np.any(p > scene.arena.hi):
        return " is outside the arena"
    return ""


def _lattice_hint(roadmap_node: Node, roadmap: Roadmap, scene: Scene | None, reach: float) -> Callable[[np.ndarray],
                                                                                                         str]:
    """For a lattice roadmap, what a missed position needs told: where its vertices are (and why, without `inset`),
    how near the point is to a wall or box against the `reach` (obstacle radius + margin) a vertex keeps, the fix."""
    lat = roadmap_node.value if isinstance(roadmap_node, MappingNode) else []
    node = next((v for k, v in lat if isinstance(k, ScalarNode) and k.value == "lattice"), None)
    if node is None or scene is None or roadmap.n_vertices == 0:
        return lambda p: ""
    inset = isinstance(node, MappingNode) and any(k.value == "inset" for k, _ in node.value)
    axes = [np.unique(roadmap.positions[:, k]) for k in range(3)]
    lines = ", ".join(f"{'xyz'[k]} = {ax[0]:.3g}" + (f", {ax[1]:.3g} … {ax[-1]:.3g}" if len(ax) > 1 else "")
                      for k, ax in enumerate(axes))
    why = ("from arena lo + inset" if inset else
           f"without 'inset' centred in the arena, at least {reach:g} m (obstacle radius + margin) from each wall")

    def hint(p: np.ndarray) -> str:
        gap = float(scene.clearance(p[None])[0])
        near = (f"; {p.tolist()} is {gap:.3g} m from the nearest wall or box, closer than the {reach:g} m every vertex "
                "keeps, so no vertex can be there" if gap < reach - CLEARANCE_EPS else "")
        return (f"; lattice vertices sit on grid lines {why}: {lines}{near}; set the lattice's inset "
                f"(m from arena lo, ≥ {reach:g}) to move the grid lines")
    return hint


def _vertex(ctx: _Ctx, node: Node, roadmap: Roadmap, what: str, scene: Scene | None, free: np.ndarray,
            hint: Callable[[np.ndarray], str] = lambda p: "") -> int:
    """A vertex id, a position [x, y, z] snapped to the nearest vertex within SNAP_TOL, or {near: [x, y, z]}: the
    nearest vertex where `free` (clear for the agent, not another agent's end) holds. `hint(p)` tells a missed
    position where the roadmap's vertices are (`_lattice_hint`)."""
    n = roadmap.n_vertices
    near_node = None
    if isinstance(node, MappingNode):
        near_node = _mapping(ctx, node, what, {"near"}, {"near"})["near"]
    if isinstance(node, SequenceNode) or near_node is not None:
        p = _vector(ctx, near_node or node, f"{what} position")
        if n == 0:
            raise ctx.error(node, f"{what}: the roadmap has no vertices")
        dist = np.linalg.norm(roadmap.positions - p, axis=1)
        if near_node is not None:
            if not free.any():
                raise ctx.error(node, f"{what}: no free vertex to snap {p.tolist()} to")
            return int(np.argmin(np.where(free, dist, np.inf)))
        v = int(np.argmin(dist))
        if dist[v] > SNAP_TOL:
            near = roadmap.positions[v].round(3).tolist()
            where = _inside(scene, p)
            miss = (f"{p.tolist()}{where}, and no vertex lies within {SNAP_TOL} m of it" if where
                    else f"no vertex within {SNAP_TOL} m of {p.tolist()}")
            raise ctx.error(node, f"{what}: {miss} (nearest {v} at {near}, {dist[v]:.3g} m away){hint(p)}; write the "
                            "vertex id, or {near: [x, y, z]} to snap to the nearest free vertex")
        return v
    v = _integer(ctx, node, f"{what} (a vertex id, [x, y, z] or {{near: [x, y, z]}})")
    if v >= n:
        raise ctx.error(node, f"{what}: unknown vertex {v} (expected 0..{n - 1})")
    return v


def _roadmap(ctx: _Ctx, node: Node, scene: Scene | None, radius: float | None, margin: float) -> Roadmap:
    m = _mapping(ctx, node, "roadmap", {"vertices", "edges", "mapR", "z", "lattice"})
    kind = {"vertices", "mapR", "lattice"} & m.keys()
    if len(kind) != 1:
        raise ctx.error(node, "roadmap: expected exactly one of 'vertices' (with 'edges'), 'mapR' or 'lattice'")
    if "vertices" in m:
        if "z" in m:
            raise ctx.error(m["z"], "roadmap: 'z' goes with 'mapR' only")
        pos = [_vector(ctx, v, f"roadmap vertex {i}") for i, v in enumerate(_list(ctx, m["vertices"], "vertices"))]
        edges = []
        for e in _list(ctx, m["edges"], "roadmap edges") if "edges" in m else []:
            ij = _list(ctx, e, "roadmap edge")
            if len(ij) != 2:
                raise ctx.error(e, "roadmap edge: expected [i, j]")
            i, j = (_integer(ctx, x, "roadmap edge vertex") for x in ij)
            if max(i, j) >= len(pos) or i == j:
                raise ctx.error(e, f"roadmap edge [{i}, {j}]: expected two different vertices in 0..{len(pos) - 1}")
            edges.append((i, j))
        return _model(ctx, node, lambda: Roadmap(np.array(pos).reshape(-1, 3), np.array(edges).reshape(-1, 2)))
    if "edges" in m:
        raise ctx.error(m["edges"], "roadmap: 'edges' goes with 'vertices' only")
    if "mapR" in m:
        text, path = _read_named(ctx, m["mapR"], "roadmap mapR")
        z = _number(ctx, m["z"], "roadmap z") if "z" in m else DEFAULT_Z
        return parse_map(text, str(path), z)
    if "z" in m:
        raise ctx.error(m["z"], "roadmap: 'z' goes with 'mapR' only (a lattice takes 'heights')")
    lat_node = m["lattice"]
    lat = _mapping(ctx, lat_node, "lattice", {"spacing", "connectivity", "inset", "heights", "obstacle_radius"},
                   {"spacing"})
    if scene is None:
        raise ctx.error(lat_node, "lattice: needs the scene's 'arena'")
    sp = lat["spacing"]
    spacing = _vector(ctx, sp, "lattice spacing", positive=True) if isinstance(sp, SequenceNode) else _number(
        ctx, sp, "lattice spacing", positive=True)
    conn = _integer(ctx, lat["connectivity"], "lattice connectivity") if "connectivity" in lat else 6
    if conn not in (6, 18, 26):
        raise ctx.error(lat["connectivity"], f"lattice connectivity: expected 6, 18 or 26, got {conn}")
    inset = None
    if "inset" in lat:
        ins = lat["inset"]
        inset = _vector(ctx, ins, "lattice inset") if isinstance(ins, SequenceNode) else _number(
            ctx, ins, "lattice inset")
    heights = None
    if "heights" in lat:
        heights = [_number(ctx, h, "lattice heights") for h in _list(ctx, lat["heights"], "lattice heights")]
    if "obstacle_radius" in lat:
        orad = _number(ctx, lat["obstacle_radius"], "lattice obstacle_radius")
    elif radius is None:
        raise ctx.error(lat_node, "lattice: with 'agents_file', expected an 'obstacle_radius'")
    else:
        orad = radius
    return _model(ctx, lat_node, lambda: lattice_roadmap(scene, spacing, conn, orad + margin, inset, heights))


def _unique_ends(ctx: _Ctx, agents: list[tuple[Node, Agent]]) -> None:
    """MAPF needs distinct starts and distinct goals."""
    for what in ("start", "goal"):
        seen: dict[int, str] = {}
        for node, a in agents:
            v = getattr(a, what)
            if v in seen:
                raise ctx.error(node, f"agent {a.name}: {what} vertex {v} is also the {what} of agent {seen[v]}")
            seen[v] = a.name


def _check_clear(ctx: _Ctx, scene: Scene | None, roadmap: Roadmap, agents: list[tuple[Node, Agent]],
                 roadmap_node: Node, margin: float = 0.0) -> None:
    """Every edge must be flyable by the widest agent, and every start and goal must be clear for its agent.

    Vertices without edges may sit inside obstacles (the thesis models an obstacle that way)."""
    if scene is None or not agents:
        return
    radius = max(a.obstacle_radius for _, a in agents)
    plus = f" + margin {margin:g} m" if margin else ""
    e = roadmap.edges
    ok = segments_clear(scene, roadmap.positions[e[:, 0]], roadmap.positions[e[:, 1]], radius + margin)
    if not ok.all():
        u, v = e[np.flatnonzero(~ok)[0]].tolist()
        raise ctx.error(roadmap_node, f"roadmap: {int((~ok).sum())} edge(s), e.g. {{{u},{v}}}, pass within the "
                        f"obstacle radius {radius} m{plus} of an obstacle or outside the arena")
    for node, a in agents:
        for what in ("start", "goal"):
            v = getattr(a, what)
            if scene.clearance(roadmap.positions[v]) < a.obstacle_radius + margin - CLEARANCE_EPS:
                raise ctx.error(node, f"agent {a.name}: {what} vertex {v} is within its obstacle radius "
                                f"{a.obstacle_radius} m{plus} of an obstacle or outside the arena")


def _pads(ctx: _Ctx, scene: Scene | None, listed: Node | None, specs: list[_AgentSpec], widest: np.ndarray,
          margin: float) -> tuple[Pad, ...]:
    """The scene's pads: each agent's `pad:` then the `pads:` list, checked (module docstring)."""
    nodes: list[tuple[Node, str | None]] = [(s.pad, s.name) for s in specs if s.pad is not None]
    nodes += [(n, None) for n in (_list(ctx, listed, "pads") if listed is not None else [])]
    if not nodes:
        return ()
    if scene is None:
        raise ctx.error(nodes[0][0], "pad: needs the scene's 'arena'")
    reach = separation_radii(widest, widest) + margin
    pads: list[tuple[Node, Pad]] = []
    for node, drone in nodes:
        what = f"agent {drone} pad" if drone is not None else "pads entry"
        items = _list(ctx, node, what)
        if len(items) not in (2, 3):
            raise ctx.error(node, f"{what}: expected [x, y] or [x, y, z], got {len(items)} items")
        xyz = np.array([*(_number(ctx, x, what) for x in items), 0.0][:3])
        lo, hi = scene.arena.lo, scene.arena.hi
        if np.any(xyz[:2] < lo[:2]) or np.any(xyz[:2] > hi[:2]) or xyz[2] >= hi[2]:
            raise ctx.error(node, f"{what} {xyz.tolist()}: outside the arena's footprint (or above its top)")
        for k, box in enumerate(scene.obstacles):
            if np.all(xyz >= box.lo) and np.all(xyz <= box.hi):
                raise ctx.error(node, f"{what} {xyz.tolist()}: inside obstacle {k + 1} ({box.lo.tolist()}.."
                                f"{box.hi.tolist()})")
        for other_node, other in pads:
            gap = float(np.linalg.norm((xyz - other.position) / reach))
            if gap < 1:
                whose = f"agent {other.drone}'s pad" if other.drone is not None else "the pads entry"
                raise ctx.error(node, f"{what} {xyz.tolist()}: {np.linalg.norm(xyz - other.position):.3g} m from "
                                f"{whose} on line {other_node.start_mark.line + 1}; two drones cannot share a pad "
                                f"(bodies on them would touch, margin {margin:g} m)")
        pads.append((node, Pad(xyz, drone)))
    return tuple(p for _, p in pads)


def _teams(ctx: _Ctx, node: Node | None, specs: list[_AgentSpec], built: list[tuple[Node, Agent]],
           roadmap: Roadmap, scene: Scene | None, linked: np.ndarray, clearance: np.ndarray | None,
           taken: np.ndarray, widest: np.ndarray) -> tuple[Team, ...]:
    """The scene's teams: each gets its goals (vertex ids, positions or {near: …}), as many as its members, and
    its members (in file order) the goals in listed order; `built` is updated to that assignment."""
    named = {s.team for s in specs if s.team is not None}
    if node is None:
        if named:
            first = next(s for s in specs if s.team is not None)
            raise ctx.error(first.node, f"agent {first.name}: team {first.team!r}, but the scene has no 'teams'")
        return ()
    if not isinstance(node, MappingNode):
        raise ctx.error(node, "teams: expected a mapping {name: {goals: [...]}}")
    out = []
    radius = max((s.obstacle_radius for s in specs if s.team is not None), default=0.0)
    ok = linked if clearance is None else linked & (clearance >= radius - CLEARANCE_EPS)
    for key, item in node.value:
        name = _string(ctx, key, "team name")
        members = [i for i, s in enumerate(specs) if s.team == name]
        goals_node = _mapping(ctx, item, f"team {name}", {"goals"}, {"goals"})["goals"]
        goal_nodes = _list(ctx, goals_node, f"team {name} goals")
        if not members:
            raise ctx.error(key, f"team {name}: no agent has team: {name}")
        if len(goal_nodes) != len(members):
            raise ctx.error(goals_node, f"team {name}: expected as many goals as members ({len(members)}), got "
                            f"{len(goal_nodes)}")
        goals = []
        for k, g in enumerate(goal_nodes):
            v = _vertex(ctx, g, roadmap, f"team {name} goal {k + 1}", scene, ok & ~taken)
            if v in goals:
                raise ctx.error(g, f"team {name} goal {k + 1}: vertex {v} is already one of the team's goals")
            goals.append(v)
            taken |= np.linalg.norm((roadmap.positions - roadmap.positions[v]) / (2 * widest), axis=1) < 1
        for i, v in zip(members, goals, strict=True):
            built[i] = (built[i][0], dataclasses.replace(built[i][1], goal=v))
        out.append(_model(ctx, item, partial(Team, name, tuple(members), tuple(goals))))
    unknown = sorted(named - {t.name for t in out})
    if unknown:
        first = next(s for s in specs if s.team == unknown[0])
        raise ctx.error(first.node, f"agent {first.name}: unknown team {unknown[0]!r}")
    return tuple(out)


def _warn_fast(ctx: _Ctx, agents: list[tuple[Node, Agent]], limits: Limits | None) -> None:
    """Warn (once, at the first such agent's line) when agents are faster than the vmax their flight will keep."""
    vmax = (limits or Limits()).vmax
    fast = [(node, a) for node, a in agents if a.speed > vmax]
    if fast:
        node, a = fast[0]
        logger.warning("%s:%d: agent %s speed %g m/s%s is above vmax %g m/s%s: the compiled flight keeps |v| <= "
                       "vmax, slower than the schedule", ctx.file, node.start_mark.line + 1, a.name, a.speed,
                       f" (and {len(fast) - 1} more)" if len(fast) > 1 else "", vmax,
                       "" if limits else " (the default; set limits: {vmax: …})")


def parse_scene(text: str, file: str = "<string>", folder: str | os.PathLike[str] = ".") -> Problem:
    """A problem from YAML scene text (see the module docstring); relative paths are taken from `folder`."""
    ctx = _Ctx(file, Path(folder))
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(f"not valid YAML: {getattr(exc, 'problem', None) or exc}", file,
                         mark.line + 1 if mark is not None else None) from None
    if root is None:
        raise InputError("empty scene file: expected a mapping with 'roadmap' and 'agents'", file, 1)
    keys = {"name", "localisation", "arena", "obstacles", "roadmap", "limits", "defaults", "agents", "agents_file",
            "pads", "teams"}
    m = _mapping(ctx, root, "scene", keys, {"roadmap"})
    name = _string(ctx, m["name"], "name") if "name" in m else Path(file).stem
    obstacles = tuple(_box(ctx, b, f"obstacle {k + 1}") for k, b in enumerate(_list(ctx, m["obstacles"], "obstacles"))
                      ) if "obstacles" in m else ()
    scene = None
    if "arena" in m:
        arena = _box(ctx, m["arena"], "arena")
        scene = Scene(arena, obstacles, name)
    elif obstacles:
        raise ctx.error(m["obstacles"], "obstacles: need the scene's 'arena'")
    limits = None
    if "limits" in m:
        lm = _mapping(ctx, m["limits"], "limits", {"vmax", "amax"})
        kw = {k: _number(ctx, v, f"limits {k}", positive=True) for k, v in lm.items()}
        limits = _model(ctx, m["limits"], lambda: Limits(**kw))
    if ("agents" in m) == ("agents_file" in m):
        raise ctx.error(root, "scene: expected exactly one of 'agents' or 'agents_file'")
    specs = _agent_specs(ctx, m["agents"], _defaults(ctx, m.get("defaults"))) if "agents" in m else []
    if "agents_file" in m and "defaults" in m:
        raise ctx.error(m["defaults"], "defaults: do not apply to 'agents_file' (a .kruR sets every agent)")
    radius = max((s.obstacle_radius for s in specs), default=0.0) if "agents" in m else None
    localisation = _localisation(ctx, m.get("localisation"))
    within = limits or Limits()
    budgeted = default_margin(localisation, within.vmax, within.amax)
    margin = _margin(ctx, m.get("defaults"), budgeted) if "agents" in m else 0.0
    roadmap = _roadmap(ctx, m["roadmap"], scene, radius, margin)
    if "agents_file" in m:
        text, path = _read_named(ctx, m["agents_file"], "agents_file")
        agents = parse_agents(text, roadmap, str(path))
        _check_clear(ctx, scene, roadmap, [(m["agents_file"], a) for a in agents], m["roadmap"])
        widest = np.max([a.body.radii for a in agents], axis=0) if agents else np.ones(3)
        pads = _pads(ctx, scene, m.get("pads"), [], widest, 0.0)
        return Problem(roadmap, agents, scene and dataclasses.replace(scene, pads=pads), limits,
                       localisation=localisation)
    built: list[tuple[Node, Agent]] = []
    taken = {"start": np.zeros(roadmap.n_vertices, bool), "goal": np.zeros(roadmap.n_vertices, bool)}
    linked = np.bincount(roadmap.edges.ravel(), minlength=roadmap.n_vertices) > 0
    clearance = scene.clearance(roadmap.positions) if scene is not None else None
    widest = np.max([sp.body.radii for sp in specs], axis=0) if specs else np.ones(3)
    hint = _lattice_hint(m["roadmap"], roadmap, scene, radius + margin if radius is not None else 0.0)
    for s in specs:
        ok = linked if clearance is None else linked & (clearance >= s.obstacle_radius - CLEARANCE_EPS)
        start = _vertex(ctx, s.start, roadmap, f"agent {s.name} start", scene, ok & ~taken["start"], hint)
        ends = [("start", start)]
        goal = 0  # a team member's goal is set below
        if s.team is None:
            goal = _vertex(ctx, s.goal, roadmap, f"agent {s.name} goal", scene, ok & ~taken["goal"], hint)
            ends.append(("goal", goal))
        for end, v in ends:  # vertices where another end would touch this one
            taken[end] |= np.linalg.norm((roadmap.positions - roadmap.positions[v]) / (2 * widest), axis=1) < 1
        agent = _model(ctx, s.node, partial(Agent, s.name, start, goal, s.speed, s.body, s.obstacle_radius, s.uri))
        built.append((s.node, agent))
    teams = _teams(ctx, m.get("teams"), specs, built, roadmap, scene, linked, clearance, taken["goal"], widest)
    names: dict[str, Node] = {}
    for node, a in built:
        if a.name in names:
            raise ctx.error(node, f"agent name {a.name!r} used twice")
        names[a.name] = node
    _unique_ends(ctx, built)
    _check_clear(ctx, scene, roadmap, built, m["roadmap"], margin)
    pads = _pads(ctx, scene, m.get("pads"), specs, widest, margin)
    _warn_fast(ctx, built, limits)
    agents = tuple(a for _, a in built)
    sc = scene and dataclasses.replace(scene, pads=pads)
    if teams:
        return _model(ctx, m["teams"], lambda: TeamProblem(roadmap, agents, sc, limits, margin, localisation,
                                                           teams))
    return Problem(roadmap, agents, sc, limits, margin, localisation)


def load_scene(path: str | os.PathLike[str]) -> Problem:
    """The problem of a YAML scene file, with `problem.scene` (when it has an arena) and `problem.limits` set."""
    p = Path(path)
    return parse_scene(read_text(p), str(p), p.parent)


def _num(x: float) -> float | int:
    """A YAML number that reads back exactly: whole numbers as ints, others as Python floats (shortest repr)."""
    v = float(x)
    return int(v) if v.is_integer() else v


def scene_dict(problem: Problem) -> dict[str, Any]:
    """Everything the problem holds as plain data in the scene layout (inline roadmap, explicit agents)."""
    out: dict[str, Any] = {}
    sc = problem.scene
    if sc is not None and sc.name:
        out["name"] = sc.name
    if problem.localisation is not DEFAULT_POSITIONING:
        out["localisation"] = str(problem.localisation)
    if sc is not None:
        out["arena"] = {"lo": [_num(c) for c in sc.arena.lo], "hi": [_num(c) for c in sc.arena.hi]}
        if sc.obstacles:
            out["obstacles"] = [{"lo": [_num(c) for c in b.lo], "hi": [_num(c) for c in b.hi]} for b in sc.obstacles]
        if any(p.drone is None for p in sc.pads):
            out["pads"] = [[_num(c) for c in p.position] for p in sc.pads if p.drone is None]
    rm = problem.roadmap
    out["roadmap"] = {"vertices": [[_num(c) for c in p] for p in rm.positions.tolist()], "edges": rm.edges.tolist()}
    if problem.limits is not None:
        out["limits"] = {"vmax": _num(problem.limits.vmax), "amax": _num(problem.limits.amax)}
    agents = []
    team_of = {m: t.name for t in teams_of(problem) for m in t.members}
    if team_of:
        out["teams"] = {t.name: {"goals": list(t.goals)} for t in teams_of(problem)}
    for i, a in enumerate(problem.agents):
        body = {"radius": _num(a.body.radii[0])} if a.body.is_sphere else {
            "ellipsoid": [_num(r) for r in a.body.radii]}
        item: dict[str, Any] = {"name": a.name, "start": a.start, "goal": a.goal, "speed": _num(a.speed),
                                "body": body, "obstacle_radius": _num(a.obstacle_radius)}
        if i in team_of:
            del item["goal"]
            item["team"] = team_of[i]
        if a.uri is not None:
            item["uri"] = a.uri
        own = [p for p in (sc.pads if sc is not None else ()) if p.drone == a.name]
        if own:
            item["pad"] = [_num(c) for c in own[0].position]
        agents.append(item)
    out["agents"] = agents
    return out


class _FlowListDumper(yaml.SafeDumper):
    """Writes lists of scalars inline ([x, y, z]) and everything else in block style."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = all(not isinstance(x, list | dict) for x in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_FlowListDumper.add_representer(list, _represent_list)


def format_scene(problem: Problem) -> str:
    """YAML scene text that load_scene reads back to the same problem."""
    return yaml.dump(scene_dict(problem), Dumper=_FlowListDumper, sort_keys=False, width=120)


def dump_scene(problem: Problem, path: str | os.PathLike[str]) -> None:
    """Write the problem as a YAML scene file, atomically."""
    atomic_write_text(path, format_scene(problem))

"""Read and write boOX's MAPF^R files: maps (`.mapR`), agents (`.kruR`) and schedules, exactly in its layout.

boOX is 2D: a location line is `id: x, y`. This project's 3D extension is `id: x, y, z`; 2D lines are read at the
height `default_z` (DEFAULT_Z = 1.0 m unless told). A kruhobot (`.kruR` agent) with radius `r` becomes an agent with a
sphere body of radius r and obstacle radius r, named by its id ("1", "2", …). Parsers accept any whitespace (the
thesis indents with two spaces, boOX with four) and raise InputError naming the file, the line and what was expected.
"""

from __future__ import annotations

import logging
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from core.errors import InputError, ModelError
from core.files import atomic_write_text, read_text
from core.model import MAX_SPEED, MIN_SPEED, TIME_TOL, Action, Agent, Body, Problem, Roadmap, Schedule
from mapf.teams import assign, teams_of

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

#: Largest coordinate magnitude (m) of a location: beyond it a value is a typing mistake (and its squares overflow).
MAX_COORDINATE = 1e6
#: Largest kruhobot radius (m) read: beyond it a value is a typing mistake (and its squares overflow).
MAX_RADIUS = 1e3
#: Flight height (m) given to the vertices of a 2D `.mapR` (boOX's own format has no z).
DEFAULT_Z = 1.0

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_INT = r"\d+"


def fmt_num(x: float) -> str:
    """A number as boOX prints it (3 decimals) when that reads back exactly, else the shortest exact repr."""
    x = float(x) + 0.0  # -0.0 -> 0.0
    short = f"{x:.3f}"
    return short if float(short) == x else repr(x)


@dataclass
class _Lines:
    """A cursor over the non-blank lines of a text, keeping 1-based line numbers for error messages."""

    file: str
    items: list[tuple[int, str]]
    pos: int = 0
    last_line: int = 0

    @classmethod
    def of(cls, text: str, file: str) -> _Lines:
        lines = text.splitlines()
        items = [(i + 1, s.strip()) for i, s in enumerate(lines) if s.strip()]
        return cls(file, items, 0, len(lines))

    def error(self, message: str, line: int | None = None) -> InputError:
        return InputError(message, self.file, line)

    def next(self, expected: str) -> tuple[int, str]:
        """The next non-blank line, or an error saying the file ends where `expected` was due."""
        if self.pos >= len(self.items):
            raise self.error(f"file ends early: expected {expected}", max(self.last_line, 1))
        item = self.items[self.pos]
        self.pos += 1
        return item

    def match(self, pattern: str, expected: str) -> tuple[int, re.Match[str]]:
        """The next line fully matching `pattern`, or an error quoting the line and what was expected."""
        line, s = self.next(expected)
        m = re.fullmatch(pattern, s)
        if m is None:
            raise self.error(f"expected {expected}, got {s!r}", line)
        return line, m

    def peek(self) -> str | None:
        return self.items[self.pos][1] if self.pos < len(self.items) else None

    def end(self) -> None:
        """Error unless only blank lines are left."""
        if self.pos < len(self.items):
            line, s = self.items[self.pos]
            raise self.error(f"expected the end of the file, got {s!r}", line)


def _count(cur: _Lines, key: str) -> tuple[int, int]:
    line, m = cur.match(rf"{key}\s*:\s*({_INT})", f"'{key}: <count>'")
    return line, int(m.group(1))


# --- maps ---------------------------------------------------------------------------------------------------------


def parse_map(text: str, file: str = "<string>", default_z: float = DEFAULT_Z) -> Roadmap:
    """A roadmap from `.mapR` text; 2D locations `id: x, y` get height `default_z` (DEFAULT_Z = 1.0 m)."""
    cur = _Lines.of(text, file)
    _, n = _count(cur, "Locations")
    pos = np.empty((min(n, len(cur.items)), 3))  # a count beyond the file's lines fails at its end, not in memory
    for i in range(n):
        line, m = cur.match(
            rf"({_INT})\s*:\s*({_NUM})\s*,\s*({_NUM})(?:\s*,\s*({_NUM}))?", f"location '{i}: x, y' or '{i}: x, y, z'"
        )
        if int(m.group(1)) != i:
            raise cur.error(f"expected location id {i} (ids in order from 0), got {m.group(1)}", line)
        z = m.group(4)
        pos[i] = (float(m.group(2)), float(m.group(3)), float(z) if z is not None else default_z)
        if not np.all(np.abs(pos[i]) <= MAX_COORDINATE):
            raise cur.error(f"location {i}: expected coordinates within ±{MAX_COORDINATE:g} m", line)
    line, nv = _count(cur, "Vertices")
    if nv != n:
        raise cur.error(f"expected 'Vertices: {n}' (as many as locations), got {nv}", line)
    _, ne = _count(cur, "Edges")
    edges = np.empty((min(ne, len(cur.items)), 2), dtype=np.int64)
    for k in range(ne):
        line, m = cur.match(rf"\{{\s*({_INT})\s*,\s*({_INT})\s*\}}", "edge '{u,v}'")
        u, v = int(m.group(1)), int(m.group(2))
        for w in (u, v):
            if w >= n:
                raise cur.error(f"edge {{{u},{v}}}: unknown vertex {w} (expected 0..{n - 1})", line)
        if u == v:
            raise cur.error(f"edge {{{u},{v}}}: expected two different vertices", line)
        if np.array_equal(pos[u], pos[v]):
            raise cur.error(f"edge {{{u},{v}}}: both vertices are at the same position", line)
        edges[k] = (u, v)
    cur.end()
    return Roadmap(pos, edges)


def read_map(path: str | os.PathLike[str], default_z: float = DEFAULT_Z) -> Roadmap:
    """A roadmap from a `.mapR` file; 2D locations get height `default_z` (DEFAULT_Z = 1.0 m)."""
    return parse_map(read_text(path), str(path), default_z)


def format_map(roadmap: Roadmap, two_d: bool = False) -> str:
    """`.mapR` text; with `two_d` the z coordinate is left out (boOX's own format), which needs every z equal."""
    pos = roadmap.positions
    if two_d and len(pos) and not np.all(pos[:, 2] == pos[0, 2]):
        raise ModelError("map: cannot write 2D, the vertices are at different heights")
    out = [f"Locations: {len(pos)}"]
    cols = 2 if two_d else 3
    out += [f"{i}: " + ", ".join(fmt_num(c) for c in p[:cols]) for i, p in enumerate(pos.tolist())]
    out += [f"Vertices: {len(pos)}", f"Edges: {len(roadmap.edges)}"]
    out += [f"{{{u},{v}}}" for u, v in roadmap.edges.tolist()]
    return "\n".join(out) + "\n"


def write_map(roadmap: Roadmap, path: str | os.PathLike[str], two_d: bool = False) -> None:
    """Write `.mapR` atomically (see format_map)."""
    atomic_write_text(path, format_map(roadmap, two_d))


# --- agents -------------------------------------------------------------------------------------------------------

_KRUHOBOT = (
    rf"({_INT})\s*:\s*\[\s*r\s*=\s*({_NUM})\s*,\s*lv\s*=\s*({_NUM})\s*,\s*la\s*=\s*({_NUM})\s*,"
    rf"\s*av\s*=\s*({_NUM})\s*,\s*aa\s*=\s*({_NUM})\s*,\s*wf\s*=\s*({_NUM})\s*\]"
)


def _assignments(cur: _Lines, section: str, ids: dict[int, int], n_vertices: int) -> dict[int, int]:
    """One `Start`/`Goal` section: kruhobot id -> vertex, each kruhobot exactly once."""
    cur.match(section, f"'{section}'")
    line0, k = _count(cur, "Assignments")
    if k != len(ids):
        raise cur.error(f"expected 'Assignments: {len(ids)}' (one per kruhobot), got {k}", line0)
    out: dict[int, int] = {}
    for _ in range(k):
        line, m = cur.match(rf"({_INT})\s*->\s*({_INT})", "assignment '<kruhobot> -> <vertex>'")
        a, v = int(m.group(1)), int(m.group(2))
        if a not in ids:
            raise cur.error(f"unknown kruhobot {a} (expected one of {sorted(ids)})", line)
        if a in out:
            raise cur.error(f"kruhobot {a} assigned twice in {section}", line)
        if v >= n_vertices:
            raise cur.error(f"unknown vertex {v} (expected 0..{n_vertices - 1})", line)
        if v in out.values():
            raise cur.error(f"vertex {v} is the {section.lower()} of two kruhobots", line)
        out[a] = v
    return out


def parse_agents(text: str, roadmap: Roadmap, file: str = "<string>") -> tuple[Agent, ...]:
    """Agents from `.kruR` text, in file order: name = kruhobot id, sphere body and obstacle radius r, speed lv.

    `la`, `av`, `aa` and `wf` are read and dropped (boOX does not use them either)."""
    cur = _Lines.of(text, file)
    _, k = _count(cur, "Kruhobots")
    ids: dict[int, int] = {}
    params: list[tuple[float, float]] = []
    for _ in range(k):
        line, m = cur.match(_KRUHOBOT, "kruhobot '<id>: [r = …, lv = …, la = …, av = …, aa = …, wf = …]'")
        a, r, lv = int(m.group(1)), float(m.group(2)), float(m.group(3))
        if a in ids:
            raise cur.error(f"kruhobot {a} defined twice", line)
        if not r > 0:
            raise cur.error(f"kruhobot {a}: expected radius r > 0, got {r}", line)
        if not MIN_SPEED <= lv <= MAX_SPEED:
            raise cur.error(f"kruhobot {a}: expected linear speed lv in {MIN_SPEED:g}..{MAX_SPEED:g}, got {lv}", line)
        if not r <= MAX_RADIUS:
            raise cur.error(f"kruhobot {a}: expected radius r <= {MAX_RADIUS:g}, got {r}", line)
        ids[a] = len(params)
        params.append((r, lv))
    starts = _assignments(cur, "Start", ids, roadmap.n_vertices)
    goals = _assignments(cur, "Goal", ids, roadmap.n_vertices)
    cur.end()
    return tuple(
        Agent(str(a), starts[a], goals[a], lv, Body.sphere(r), r) for a, (r, lv) in zip(ids, params, strict=True)
    )


def read_agents(path: str | os.PathLike[str], roadmap: Roadmap) -> tuple[Agent, ...]:
    """Agents from a `.kruR` file (see parse_agents)."""
    return parse_agents(read_text(path), roadmap, str(path))


def _kruhobot_ids(problem: Problem, warn: bool = True) -> list[str]:
    """The agents' names when they are distinct positive integers (boOX ids), else 1..n in problem order."""
    names = [a.name for a in problem.agents]
    if all(re.fullmatch(r"[1-9]\d*", s) for s in names):
        return names
    if warn:
        logger.info("agent names %s are not kruhobot ids: numbering them 1..%d", names, len(names))
    return [str(i + 1) for i in range(len(names))]


def format_agents(problem: Problem) -> str:
    """`.kruR` text. Lossless for sphere bodies whose obstacle radius equals the radius (everything boOX can say);
    otherwise r is the largest of the body radii and the obstacle radius (a sphere containing both, conservative)."""
    ids = _kruhobot_ids(problem)
    out = [f"Kruhobots: {problem.n_agents}"]
    for kid, a in zip(ids, problem.agents, strict=True):
        r = max(float(a.body.radii.max()), a.obstacle_radius)
        if not (a.body.is_sphere and a.obstacle_radius == r):
            logger.warning("agent %s: body %s not a sphere of its obstacle radius: writing r = %s", a.name,
                           a.body.radii.tolist(), r)
        out.append(f"    {kid}: [r = {fmt_num(r)}, lv = {fmt_num(a.speed)}, la = -1.000, av = -1.000, aa = -1.000,"
                   " wf = 0.200]")
    for section, attr in (("Start", "start"), ("Goal", "goal")):
        out += [section, f"    Assignments: {problem.n_agents}"]
        out += [f"        {kid}->{getattr(a, attr)}" for kid, a in zip(ids, problem.agents, strict=True)]
    return "\n".join(out) + "\n"


def write_agents(problem: Problem, path: str | os.PathLike[str]) -> None:
    """Write `.kruR` atomically (see format_agents)."""
    atomic_write_text(path, format_agents(problem))


def load_problem(map_path: str | os.PathLike[str], agents_path: str | os.PathLike[str],
                 default_z: float = DEFAULT_Z) -> Problem:
    """The problem of a `.mapR` + `.kruR` pair (no scene: the free space is what the roadmap says)."""
    roadmap = read_map(map_path, default_z)
    return Problem(roadmap, read_agents(agents_path, roadmap))


# --- schedules ----------------------------------------------------------------------------------------------------

_ACTION = rf"({_INT})\s*-->\s*({_INT})\s*\[\s*({_NUM})\s*,\s*({_NUM})\s*\]"


def _blocks(cur: _Lines) -> Iterator[tuple[int, str, list[tuple[int, int, int, float, float]]]]:
    """Each `schedule [id]: { … }` block: its line, the id and its actions (line, u, v, t0, t1)."""
    cur.match(r"Kruhobot\s+schedules\s*\[", "'Kruhobot schedules ['")
    while True:
        nxt = cur.peek()
        if nxt == "]":
            cur.next("']'")
            return
        line, m = cur.match(rf"schedule\s*\[\s*({_INT})\s*\]\s*:\s*\{{", "'schedule [<id>]: {' or the closing ']'")
        actions = []
        while True:
            nxt = cur.peek()
            if nxt == "}":
                cur.next("'}'")
                break
            aline, am = cur.match(_ACTION, "action '<u> --> <v> [<t0>, <t1>]' or '}'")
            actions.append((aline, int(am.group(1)), int(am.group(2)), float(am.group(3)), float(am.group(4))))
        yield line, m.group(1), actions


def _check_actions(cur: _Lines, agent: Agent, roadmap: Roadmap,
                   actions: list[tuple[int, int, int, float, float]], block_line: int,
                   goals: tuple[int, ...] | None = None) -> None:
    """The model's rules for one agent's plan, checked line by line so that each error names its line; `goals`
    are the vertices it may end at (its team's goals; default its own goal)."""
    n = roadmap.n_vertices
    name = f"kruhobot {agent.name}"
    prev: tuple[int, int, int, float, float] | None = None
    for line, u, v, t0, t1 in actions:
        for w in (u, v):
            if w >= n:
                raise cur.error(f"{name}: unknown vertex {w} (expected 0..{n - 1})", line)
        if t1 < t0:
            raise cur.error(f"{name}: action ends at {t1} before it starts at {t0}", line)
        if prev is None:
            if abs(t0) > 1e-9:
                raise cur.error(f"{name}: first action starts at {t0}, expected 0.000", line)
            if u != agent.start:
                raise cur.error(f"{name}: first action leaves vertex {u}{_at(roadmap, u)}, expected its start "
                                f"{agent.start}{_at(roadmap, agent.start)}{_OTHER_SCENE}", line)
        else:
            if abs(t0 - prev[4]) > 1e-9:
                kind = "overlaps" if t0 < prev[4] else "leaves a gap after"
                raise cur.error(f"{name}: action at {t0} {kind} the previous one ending at {prev[4]}", line)
            if u != prev[2]:
                raise cur.error(f"{name}: action leaves vertex {u}, but the previous one ended at {prev[2]}", line)
        if u != v:
            if not roadmap.has_edge(u, v):
                raise cur.error(f"{name}: {{{u},{v}}} is not an edge of the map", line)
            need = roadmap.distance(u, v) / agent.speed
            if t1 - t0 < need - TIME_TOL:
                raise cur.error(
                    f"{name}: move takes {t1 - t0:.3f} s, expected >= {need:.3f} s at speed {agent.speed}", line
                )
        prev = (line, u, v, t0, t1)
    end = prev[2] if prev is not None else agent.start
    if end not in (goals or (agent.goal,)):
        want = (f"its goal {agent.goal}{_at(roadmap, agent.goal)}" if not goals
                else f"one of its team's goals {sorted(goals)}")
        raise cur.error(f"{name}: plan ends at vertex {end}{_at(roadmap, end)}, expected {want}{_OTHER_SCENE}",
                        prev[0] if prev is not None else block_line)


#: What a schedule whose ends are not its agents' means, and the fix.
_OTHER_SCENE = (": this schedule does not match the scene it is read with (planned for another scene, roadmap or "
                "agents?); plan it for this scene with `mapfly plan`, or pass the scene it was planned for")


def _at(roadmap: Roadmap, v: int) -> str:
    """' (at [x, y, z])': where vertex v lies, to tell a schedule for another scene by its positions."""
    return f" (at {roadmap.positions[v].round(3).tolist()})"


_BOUNDS = rf"Makespan\s+bounds\s*\[\s*({_NUM})\s*,\s*({_NUM})\s*\]"


@dataclass(frozen=True)
class MakespanBounds:
    """What the planner proved about a schedule's makespan (s): the optimum lies in [lower, upper]; upper is the
    schedule's own makespan, lower == upper when it is optimal."""

    lower: float
    upper: float

    @property
    def gap(self) -> float:
        """(upper − lower) / lower: how much longer than optimal the schedule can be."""
        return (self.upper - self.lower) / self.lower if self.lower > 0 else 0.0


def _read_bounds(cur: _Lines) -> MakespanBounds | None:
    """The optional `Makespan bounds [lower, upper]` line after the schedules (this project's; boOX writes none)."""
    nxt = cur.peek()
    if nxt is None or not nxt.startswith("Makespan"):
        return None
    line, m = cur.match(_BOUNDS, "'Makespan bounds [<lower>, <upper>]'")
    lower, upper = float(m.group(1)), float(m.group(2))
    if not 0 <= lower <= upper:
        raise cur.error(f"makespan bounds: expected 0 <= lower <= upper, got [{lower}, {upper}]", line)
    return MakespanBounds(lower, upper)


def parse_bounds(text: str, file: str = "<string>") -> MakespanBounds | None:
    """The makespan bounds a schedule text carries (None for boOX's own files, which have none)."""
    cur = _Lines.of(text, file)
    for i, (_, s) in enumerate(cur.items):
        if s.startswith("Makespan"):
            cur.pos = i
            return _read_bounds(cur)
    return None


def parse_schedule(text: str, problem: Problem, file: str = "<string>") -> Schedule:
    """A schedule from boOX's output text, one block per agent, matched by kruhobot id: the agent's name, or its
    1-based position when the names are not all kruhobot ids (as format_schedule writes them). An optional
    `Makespan bounds [lower, upper]` line may follow (see parse_bounds)."""
    cur = _Lines.of(text, file)
    by_name = {kid: i for i, kid in enumerate(_kruhobot_ids(problem, warn=False))}
    plans: list[list[Action] | None] = [None] * problem.n_agents
    team_goals = {m: t.goals for t in teams_of(problem) for m in t.members}
    for line, kid, actions in _blocks(cur):
        if kid not in by_name:
            raise cur.error(f"schedule for unknown kruhobot {kid} (expected one of {', '.join(by_name)})", line)
        i = by_name[kid]
        if plans[i] is not None:
            raise cur.error(f"second schedule for kruhobot {kid}", line)
        _check_actions(cur, problem.agents[i], problem.roadmap, actions, line, team_goals.get(i))
        plans[i] = [Action(u, v, t0, t1) for _, u, v, t0, t1 in actions]
    _read_bounds(cur)
    cur.end()
    missing = [kid for kid, i in by_name.items() if plans[i] is None]
    if missing:
        raise cur.error(f"no schedule for kruhobot(s) {', '.join(missing)}", max(cur.last_line, 1))
    try:
        if team_goals:  # the schedule says which member took which goal
            problem = assign(problem, {i: p[-1].v if p else problem.agents[i].start for i, p in enumerate(plans)
                                       if i in team_goals})
        return Schedule(problem, tuple(tuple(p or ()) for p in plans))
    except ModelError as exc:  # every rule is checked line by line above; this names the file at least
        raise cur.error(exc.reason) from None


def read_schedule(path: str | os.PathLike[str], problem: Problem) -> Schedule:
    """A schedule from a boOX schedule file (see parse_schedule)."""
    return parse_schedule(read_text(path), problem, str(path))


def format_schedule(schedule: Schedule, lower_bound: float | None = None) -> str:
    """boOX's schedule text: 4-space indents, times with 3 decimals, blocks in problem order named by kruhobot id;
    with a proven lower bound on the optimal makespan, a last line `Makespan bounds [lower, upper]` (lower rounded
    down, upper up, to 1 ms, so that both stay true of the printed schedule)."""
    ids = _kruhobot_ids(schedule.problem)
    out = ["Kruhobot schedules ["]
    for kid, plan in zip(ids, schedule.plans, strict=True):
        out.append(f"    schedule [{kid}]: {{")
        out += [f"        {a.u} --> {a.v} [{a.t0:.3f}, {a.t1:.3f}]" for a in plan]
        out.append("    }")
    out.append("]")
    if lower_bound is not None:
        upper = math.ceil(round(schedule.makespan * 1000, 6)) / 1000
        lower = min(math.floor(round(lower_bound * 1000, 6)) / 1000, upper)
        out.append(f"Makespan bounds [{lower:.3f}, {upper:.3f}]")
    return "\n".join(out) + "\n"


def write_schedule(schedule: Schedule, path: str | os.PathLike[str], lower_bound: float | None = None) -> None:
    """Write boOX's schedule text atomically (see format_schedule)."""
    atomic_write_text(path, format_schedule(schedule, lower_bound))

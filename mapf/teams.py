"""Teams of interchangeable drones: a team has as many goals as members, and any member may take any goal.

A `TeamProblem` is a Problem whose agents' own goals are one assignment (the team's goals in member order: "the
same mission with fixed goals"); planners may hand the goals out differently. `bottleneck_assignment` gives each
goal to exactly one member so that the longest shortest-path duration is least (the prioritized planner's choice);
`assign` rebinds the agents' goals to an assignment, checking that it is one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from core.errors import ModelError
from core.model import Problem


@dataclass(frozen=True)
class Team:
    """Agents (indices into the problem's agents) and their goal vertices, as many as members."""

    name: str
    members: tuple[int, ...]
    goals: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.members) != len(self.goals) or not self.members:
            raise ModelError(f"team {self.name}: expected as many goals as members (at least one), got "
                             f"{len(self.goals)} goals for {len(self.members)} members")
        if len(set(self.goals)) != len(self.goals):
            raise ModelError(f"team {self.name}: a goal vertex is listed twice")


@dataclass(frozen=True, eq=False)
class TeamProblem(Problem):
    """A problem whose teams may share out their goals; members' own goals are the listed assignment."""

    teams: tuple[Team, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        seen: set[int] = set()
        for team in self.teams:
            for m, g in zip(team.members, team.goals, strict=True):
                if m in seen or not 0 <= m < len(self.agents):
                    raise ModelError(f"team {team.name}: agent index {m} unknown or in two teams")
                seen.add(m)
                if not 0 <= g < self.roadmap.n_vertices:
                    raise ModelError(f"team {team.name}: goal vertex {g} not in the roadmap")


def teams_of(problem: Problem) -> tuple[Team, ...]:
    """The problem's teams (none for a plain Problem)."""
    return problem.teams if isinstance(problem, TeamProblem) else ()


def goal_sets(problem: Problem) -> list[np.ndarray]:
    """Per agent, the goal vertices it may end at: its team's goals, else its own goal."""
    out = [np.array([a.goal]) for a in problem.agents]
    for team in teams_of(problem):
        for m in team.members:
            out[m] = np.array(team.goals)
    return out


def assign(problem: Problem, goals: dict[int, int]) -> Problem:
    """The problem with agent i's goal set to goals[i] (others unchanged); each team's members must take each of
    its goals exactly once (ModelError otherwise)."""
    for team in teams_of(problem):
        got = sorted(goals.get(m, problem.agents[m].goal) for m in team.members)
        if got != sorted(team.goals):
            raise ModelError(f"team {team.name}: expected each goal taken by exactly one member, got vertices {got} "
                             f"for goals {sorted(team.goals)}")
    agents = tuple(dataclasses.replace(a, goal=goals[i]) if i in goals else a for i, a in enumerate(problem.agents))
    return dataclasses.replace(problem, agents=agents)


def bottleneck_assignment(durations: np.ndarray) -> np.ndarray:
    """For a (members, goals) matrix of shortest durations (s), the goal of each member: a permutation whose
    largest duration is least, and among those the sum of durations least."""
    n = durations.shape[0]
    levels = np.unique(durations[np.isfinite(durations)])
    if not len(levels):
        raise ModelError("team: no member can reach any goal")
    best = None
    lo, hi = 0, len(levels) - 1
    while lo <= hi:  # the least threshold that still admits a perfect matching
        mid = (lo + hi) // 2
        ok = durations <= levels[mid]
        rows, cols = linear_sum_assignment(~ok)
        if ok[rows, cols].all() and len(rows) == n:
            best, hi = levels[mid], mid - 1
        else:
            lo = mid + 1
    if best is None:
        raise ModelError("team: no assignment reaches every goal")
    cost = np.where(durations <= best, durations, 1e12)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(n, dtype=np.int64)
    out[rows] = cols
    return out


def by_bottleneck(problem: Problem) -> Problem:
    """The problem with each team's goals handed out by `bottleneck_assignment` on shortest-path durations."""
    from mapf.mdd import RoadmapGraph

    teams = teams_of(problem)
    if not teams:
        return problem
    graph = RoadmapGraph.of(problem.roadmap)
    goals: dict[int, int] = {}
    for team in teams:
        starts = np.array([problem.agents[m].start for m in team.members])
        speeds = np.array([problem.agents[m].speed for m in team.members])
        durations = graph.distances(starts)[:, list(team.goals)] / speeds[:, None]
        for m, k in zip(team.members, bottleneck_assignment(durations).tolist(), strict=True):
            goals[m] = team.goals[k]
    return assign(problem, goals)


"""Do two versions of the compiler give the same bytes? Digests of every bundle file, default and `--fastest`.

The set: every shipped scene of maps/ (planned as benchmarks/compile_scaling.py plans them), the thesis' boOX
schedule (maps/thesis_4_1b.schedule on aviary_4_1b.mapR + thesis_4_1b.kruR) and compile_scaling's lattice missions
(2…200 drones, seed 0). Planning is not what is compared: each schedule is planned once and kept as boOX text in
benchmarks/results/same_bytes/ (committed), and every run compiles those files. Each case is compiled by default
and with `fastest`, written as a bundle, and the sha256 of every file of the bundle (the .bin and .csv of every
drone, manifest.json) is listed, or the error a case raised. A refactoring of compiler/ must leave the list
unchanged: `--check FILE` compares against a stored list and exits 1 on any difference.

Run: .venv/bin/python benchmarks/same_bytes.py [--out FILE] [--check FILE] [--only NAME ...] [--skip-fastest]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from compiler import InfeasibleError, compile_schedule
from core.model import Problem, Schedule
from formats.boox import format_schedule, load_problem, parse_schedule, read_schedule
from formats.scene import load_scene
from mapf.planning import plan

ROOT = Path(__file__).resolve().parents[1]
SCHEDULES = ROOT / "benchmarks" / "results" / "same_bytes"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "same_bytes.txt"
SIZES = (2, 8, 20, 50, 100, 200)


def _scaling() -> object:
    """benchmarks/compile_scaling.py as a module (its scene list and missions)."""
    spec = importlib.util.spec_from_file_location("compile_scaling", ROOT / "benchmarks" / "compile_scaling.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def cases() -> dict[str, tuple[Callable[[], Problem], str]]:
    """Name → (the problem, how to plan it: a planner algorithm, or a path to a shipped schedule)."""
    cs = _scaling()
    out: dict[str, tuple[Callable[[], Problem], str]] = {}
    for name in cs.SCENES:  # type: ignore[attr-defined]
        algo = "prioritized" if name in cs.PRIORITIZED else "smtcbsr"  # type: ignore[attr-defined]
        out[name] = ((lambda n=name: load_scene(ROOT / "maps" / f"{n}.yaml")), algo)
    maps = ROOT / "maps"
    out["thesis_4_1b"] = ((lambda: load_problem(maps / "aviary_4_1b.mapR", maps / "thesis_4_1b.kruR")),
                          str(maps / "thesis_4_1b.schedule"))
    for n in SIZES:
        out[f"lattice_{n}"] = ((lambda n=n: cs.mission(n, 0)), "prioritized")  # type: ignore[attr-defined]
    return out


def schedule_of(name: str, problem: Problem, how: str) -> Schedule | None:
    """The case's schedule: read from its kept boOX file, else planned once and kept (None if planning fails)."""
    if how.endswith(".schedule"):
        return read_schedule(how, problem)
    path = SCHEDULES / f"{name}.schedule"
    if path.exists():
        return parse_schedule(path.read_text(), problem, str(path))
    res = plan(problem, algorithm=how, timeout=120)
    if res.schedule is None:
        print(f"{name}: planner {res.status}", file=sys.stderr)
        return None
    SCHEDULES.mkdir(parents=True, exist_ok=True)
    path.write_text(format_schedule(res.schedule))
    return res.schedule


def digests(schedule: Schedule, fastest: bool) -> tuple[list[str], float, float]:
    """`file sha256` lines of the compiled bundle (or one `error ...` line), the compile's seconds and the flight's."""
    t0 = time.perf_counter()
    try:
        res = compile_schedule(schedule, fastest=fastest)
    except InfeasibleError as exc:
        return [f"error {exc}"], time.perf_counter() - t0, float("nan")
    seconds = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "bundle"
        res.write(folder)
        lines = [f"{p.name} {hashlib.sha256(p.read_bytes()).hexdigest()}" for p in sorted(folder.iterdir())]
    return lines, seconds, res.duration


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None, help=f"write the list here (default {DEFAULT_OUT.name} "
                    "in benchmarks/results/ without --check, else not written)")
    ap.add_argument("--check", type=Path, default=None, help="compare with this stored list; exit 1 if different")
    ap.add_argument("--only", nargs="+", default=None, help="these cases only (names as listed)")
    ap.add_argument("--skip-fastest", action="store_true", help="the default compile only")
    args = ap.parse_args()
    lines: list[str] = []
    for name, (problem, how) in cases().items():
        if args.only and name not in args.only:
            continue
        sch = schedule_of(name, problem(), how)
        if sch is None:
            lines.append(f"{name} default planner-failed")
            continue
        for label in ("default",) if args.skip_fastest else ("default", "fastest"):
            found, seconds, flight = digests(sch, label == "fastest")
            lines += [f"{name} {label} {x}" for x in found]
            print(f"{name} {label}: {len(found)} files, compile {seconds:.1f} s, flight {flight:.3f} s",
                  file=sys.stderr, flush=True)
    text = "\n".join(lines) + "\n"
    out = args.out or (None if args.check else DEFAULT_OUT)
    if out is not None:
        out.write_text(text)
    if args.check is not None:
        want = [x for x in args.check.read_text().splitlines() if x]
        if args.only or args.skip_fastest:
            keep = {" ".join(x.split()[:2]) for x in lines}
            want = [x for x in want if " ".join(x.split()[:2]) in keep]
        diff = sorted(set(want) ^ set(lines))
        for x in diff:
            print(("only stored: " if x in want else "only now:    ") + x, file=sys.stderr)
        print(f"{'SAME' if not diff else 'DIFFERENT'}: {len(lines)} lines", file=sys.stderr)
        sys.exit(1 if diff else 0)


if __name__ == "__main__":
    main()

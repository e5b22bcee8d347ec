"""Exit codes of every `mapfly` command, and the `--help` epilog that documents them."""

from __future__ import annotations

OK = 0  #: success; for checks: the input passed
INVALID = 1  #: the work ran but its verdict is negative (e.g. a schedule with collisions)
BAD_INPUT = 2  #: a user's mistake: missing or malformed file, bad option (one line on stderr)
TIMEOUT = 3  #: `plan`: no schedule within the time limit
UNSOLVABLE = 4  #: `plan`: proven to have no solution
INFEASIBLE = 5  #: `compile`: no verified trajectory (the drone and step are named)
PREFLIGHT_FAILED = 6  #: `go`: refused before take-off (unreachable drone, preflight check, upload); nothing flew
FLIGHT_FAILED = 7  #: `go`: a drone failed in flight; the others were landed
INTERRUPTED = 130  #: stopped by Ctrl-C or SIGTERM (drones in the air were told to land)

EPILOG = """exit codes:
  0    success (for checks: passed)
  1    checked and failed (e.g. the schedule has collisions)
  2    bad input: missing or malformed file, bad option
  3    plan: timeout          4  plan: proven unsolvable
  5    compile: infeasible or unverifiable (drone and step named)
  6    go: refused before take-off       7  go: a drone failed in flight
  130  interrupted"""

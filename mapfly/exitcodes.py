"""Exit codes of every `mapfly` command, and the `--help` epilogs that document them."""

from __future__ import annotations

OK = 0  #: success; for checks: the input passed
INVALID = 1  #: the work ran but its verdict is negative (e.g. a schedule with collisions)
BAD_INPUT = 2  #: a user's mistake: missing or malformed file, bad option (one line on stderr)
TIMEOUT = 3  #: `plan`: no schedule within the time limit
UNSOLVABLE = 4  #: `plan`: proven to have no solution
INFEASIBLE = 5  #: `compile`: no verified trajectory (the drone and step are named)
PREFLIGHT_FAILED = 6  #: `go`: refused before take-off (unreachable drone, preflight check, upload); nothing flew
FLIGHT_FAILED = 7  #: `go`: a drone failed in flight; the others were landed
NOT_DOWN = 8  #: `go`: a drone that took off is not confirmed down (it may still fly): look before entering
UNSAFE = 9  #: `go`: flown and landed, but the verdict is UNSAFE (as `mapfly eval` judges it: truth when simulated)
INTERRUPTED = 130  #: stopped by Ctrl-C or SIGTERM (drones in the air were told to land)
PIPE_CLOSED = 141  #: the reader of stdout went away (`mapfly eval --json | head`); 128 + SIGPIPE, as Unix filters

#: What each code means in `--help`, unless a command says it more precisely.
MEANING = {
    OK: "success (for checks: passed)",
    INVALID: "checked and failed (e.g. the schedule has collisions)",
    BAD_INPUT: "bad input: missing or malformed file, bad option",
    TIMEOUT: "plan: timeout",
    UNSOLVABLE: "plan: proven unsolvable",
    INFEASIBLE: "compile: infeasible or unverifiable (drone and step named)",
    PREFLIGHT_FAILED: "go: refused before take-off",
    FLIGHT_FAILED: "go: a drone failed in flight",
    NOT_DOWN: "go: a drone is not confirmed down (it may still be flying)",
    UNSAFE: "go: flown and landed, but UNSAFE (the verdict `mapfly eval` gives: on the truth when simulated)",
    INTERRUPTED: "interrupted",
    PIPE_CLOSED: "stdout was closed by its reader (e.g. | head)",
}


def epilog(*codes: int, **meaning: str) -> str:
    """The `exit codes:` block of a command's --help for the codes it can return; `meaning` overrides by `c<code>`."""
    lines = [f"  {code:<4} {meaning.get(f'c{code}', MEANING[code])}" for code in codes]
    return "exit codes:\n" + "\n".join(lines)


EPILOG = epilog(*MEANING)

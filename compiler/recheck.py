"""Re-check a read bundle before it flies: is it what was compiled, and does it still pass the compiler's checks?

The manifest's content digests and each .bin's sha256 must match; then `compiler.verify.verify` runs again on the
trajectories decoded from the very bytes that will be uploaded (separation, clearance or tube, limits, start and
end at the manifest's start and goal, the margin it was compiled with, joint continuity), and every trajectory
must last the manifest's duration. Anything that does
not hold raises InputError naming the file and what changed. The abort contingency, when the bundle has one, is
verified again too (`compiler.contingency.check`), and so are the take-off's contingency and the landing on the
bundle's planned pads (`compiler.phases`); their results are data (`Recheck.contingency`, `Recheck.phases`):
`mapfly verify` prints them and `mapfly go` refuses a bundle whose contingency is missing or not safe unless told
otherwise.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from compiler import contingency, phases
from compiler.contingency import ContingencyCheck
from compiler.pads import bundle_pads
from compiler.verify import Fleet, Tube, Verification, verify
from core.errors import InputError
from core.trajectory import Mode
from formats.bundle import MANIFEST, Bundle, content_digests

#: Largest difference (s) between the manifest's duration and the longest trajectory (compressed pieces are
#: whole milliseconds).
DURATION_TOL = 1.5e-3


@dataclass(frozen=True)
class Recheck:
    """A bundle that passed: its verification figures and the longest trajectory's duration (s)."""

    verification: Verification
    duration: float
    contingency: ContingencyCheck | None = None  # None: the bundle has no abort contingency (an older mapfly)
    names: tuple[str, ...] = ()
    phases: tuple[ContingencyCheck, ...] = ()  # take-off and landing on the planned pads (none: no safe pads)

    def to_json(self) -> dict[str, object]:
        v = self.verification
        return {"ok": True, "duration": _num(self.duration), "min_separation": _num(v.min_separation),
                "min_clearance": _num(v.min_clearance), "max_tube": _num(v.max_tube),
                "max_speed": _num(v.max_speed), "max_accel": _num(v.max_accel),
                "contingency": None if self.contingency is None else self.contingency.to_json(self.names),
                "phases": [c.to_json(self.names) for c in self.phases]}

    @property
    def contingency_problem(self) -> str | None:
        """Why the bundle cannot abort safely (no contingency, or one that fails its check), or None."""
        if self.contingency is None:
            return "the bundle has no abort contingency (compiled by an older mapfly): compile it again"
        bad = next((c for c in (self.contingency, *self.phases) if not c.ok), None)
        return None if bad is None else bad.describe(self.names)


def _num(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), 6)


def recheck(bundle: Bundle) -> Recheck:
    """Digests, duration and the compiler's verification of a bundle; InputError (file, what) if any fails."""
    man, root = bundle.raw, bundle.path
    where = str(root / MANIFEST)
    recorded = man.get("content_sha256")
    if not isinstance(recorded, dict) or "all" not in recorded:
        raise InputError("no content digests (written by an older mapfly?): compile the bundle again", where)
    now = content_digests(man)
    if now["all"] != recorded["all"]:
        changed = sorted(k for k in now if k != "all" and now[k] != recorded.get(k))
        changed += sorted(k for k in recorded if k not in now)
        raise InputError(f"changed since it was compiled: {', '.join(changed) or 'its digests'} "
                         "(the content no longer matches content_sha256)", where)
    for entry, d in zip(man["drones"], bundle.drones, strict=True):
        if hashlib.sha256(d.data).hexdigest() != entry.get("sha256"):
            raise InputError(f"drone {d.name}: the trajectory bytes changed since they were compiled (sha256 no "
                             "longer matches the manifest's)", str(root / entry["bin"]))
    longest = max(float(d.trajectory.duration) for d in bundle.drones)
    if abs(longest - bundle.duration) > DURATION_TOL:
        raise InputError(f"duration {bundle.duration:g} s, but the trajectories' pieces add up to {longest:.3f} s",
                         where)
    v = verify([d.trajectory for d in bundle.drones], Fleet.of(bundle.drones, bundle.manifest.margins.margin),
               bundle.manifest.limits, bundle.scene, _tube(bundle), smooth=bundle.mode is Mode.SMOOTH)
    if not v.ok:
        f = v.failures[0]
        more = f" (and {len(v.failures) - 1} more)" if len(v.failures) > 1 else ""
        entry = man["drones"][f.drone]
        raise InputError(f"drone {bundle.drones[f.drone].name} fails the compiler's checks at t = {f.time:.3f} s: "
                         f"{f.what}{more}", str(root / entry["bin"]))
    abort = bundle.manifest.contingency
    names = tuple(d.name for d in bundle.drones)
    fleet = contingency.for_bundle(bundle.drones, bundle.manifest.limits, bundle.scene,
                                   bundle.manifest.margins.margin)
    checked = None if abort is None else contingency.check(fleet, abort)
    pads = bundle_pads(bundle)
    ends = () if pads.problem is not None else phases.checked(fleet, pads.pads, pads.landings, names, True)
    return Recheck(v, longest, checked, names, ends)


def _tube(bundle: Bundle) -> Tube | None:
    """The tube the compiler kept the pieces in (tube mode only), rebuilt from the drones' scheduled actions and
    the time warp: per step of the schedule's grid, the segment of the action each drone is in (its last
    position once done), as `compiler.grid.step_grid` defines it."""
    radius = bundle.manifest.tube
    if radius is None:
        return None
    times, flight = bundle.time_warp[:, 0], bundle.time_warp[:, 1]
    mid = (times[:-1] + times[1:]) / 2
    seg0 = np.empty((len(bundle.drones), len(mid), 3))
    seg1 = np.empty_like(seg0)
    for i, d in enumerate(bundle.drones):
        rows = d.schedule
        if len(rows) == 0:
            seg0[i] = seg1[i] = d.start
            continue
        k = np.searchsorted(rows[:, 1], mid, side="left")
        inside = (k < len(rows))[:, None]
        kk = np.minimum(k, len(rows) - 1)
        seg0[i] = np.where(inside, rows[kk, 2:5], rows[-1, 5:8])
        seg1[i] = np.where(inside, rows[kk, 5:8], rows[-1, 5:8])
    return Tube(radius, flight, seg0, seg1)

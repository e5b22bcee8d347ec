"""`mapfly view`: one self-contained HTML page to turn, zoom and scrub through a run or a bundle in 3D."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from core.errors import InputError
from mapfly import exitcodes
from mapfly.commands._defaults import EVAL_UNCERTAINTY


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="write a 3D flight viewer (one HTML file, no network needed): turn, zoom, play, go to the closest "
        "approach",
        description="Write one self-contained HTML page (its renderer and data inlined; it opens offline in any\n"
        "browser) showing the arena, the obstacle boxes, the pads and landing spots, each drone's compiled\n"
        "trajectory and, for a run folder, its logged estimate and (simulated runs) its true flight, with the\n"
        "drones drawn as their body ellipsoids. A time slider and play/pause move them; drag turns the scene,\n"
        "the wheel zooms. The closest approach of two drones and the worst clearance to a box or wall are\n"
        "marked and one click away: for a run, those `mapfly eval` judges (the truth when simulated, else the\n"
        "estimate); for a bundle, those of its trajectories.",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.INTERRUPTED, c0="the page was written"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("folder", metavar="RUN_OR_BUNDLE", help="a run folder (run.json) or a bundle (manifest.json)")
    parser.add_argument("-o", "--output", metavar="FILE.html", help="page to write (default: FOLDER.html beside it)")
    parser.add_argument("--uncertainty", type=float, default=EVAL_UNCERTAINTY, metavar="M",
                        help="for a run without truth: how far (m) a logged estimate may be from the truth when "
                        "judging it, as `mapfly eval` (default %(default)s)")
    parser.add_argument("--json", action="store_true",
                        help='print {"html", "kind", "drones", "bytes", "time", "closest_pair", "worst_clearance"} '
                        "on stdout")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.uncertainty >= 0:
        raise InputError(f"--uncertainty: expected metres >= 0, got {args.uncertainty}")
    from rich.console import Console

    from analysis.viewer import load_view, view_html
    from core.files import atomic_write_text, check_output_file

    folder = Path(args.folder)
    if not ((folder / "run.json").is_file() or (folder / "manifest.json").is_file()):
        raise InputError("expected a run folder (run.json) or a bundle folder (manifest.json)", str(folder))
    here = folder.resolve()
    out = Path(args.output) if args.output else here.parent / f"{here.name}.html"
    if out.suffix.lower() not in (".html", ".htm"):
        raise InputError("expected an .html file name for -o", str(out))
    check_output_file(out)
    with Console(stderr=True).status(f"reading and judging {folder}"):
        data = load_view(folder, args.uncertainty)
        page = view_html(data)
        atomic_write_text(out, page)
    size = len(page.encode("utf-8"))
    if args.json:
        marks = {k: None if m is None else {"text": m["text"], "time": round(m["time"], 3), "source": m["source"]}
                 for k, m in data["marks"].items()}
        json.dump({"html": str(out), "kind": data["kind"], "drones": len(data["drones"]), "bytes": size,
                   "time": data["time"], **marks}, sys.stdout)
        sys.stdout.write("\n")
    else:
        Console(soft_wrap=True).print(f"wrote {out} ({size / 1e6:.1f} MB, {len(data['drones'])} drones); open it in "
                                      "a browser")
    return exitcodes.OK

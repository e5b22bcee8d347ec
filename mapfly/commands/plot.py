"""`mapfly plot`: a picture (and optionally a GIF) of a run folder or a bundle among its obstacle boxes."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from core.errors import InputError
from mapfly import exitcodes


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plot",
        help="draw a run or a bundle: 3D and top views, planned and flown paths, error over time; GIF",
        description="Draw a run folder (planned and flown paths per drone, tracking error over time) or a bundle\n"
        "(compiled trajectories over the scheduled paths, planned speed over time) in a 3D view and a top view\n"
        "with the arena and the obstacle boxes. --animate also writes a GIF of the swarm.",
        epilog=exitcodes.epilog(exitcodes.OK, exitcodes.BAD_INPUT, exitcodes.INTERRUPTED,
                                c0="the picture (and the GIF) was written"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("folder", metavar="RUN_OR_BUNDLE", help="a run folder (run.json) or a bundle (manifest.json)")
    parser.add_argument("-o", "--output", metavar="FILE.png", help="picture to write (default: FOLDER.png beside it)")
    parser.add_argument("--animate", metavar="FILE.gif", help="also write an animation of the swarm")
    parser.add_argument("--reference", choices=("schedule", "trajectory"), default=None,
                        help="for a run: what the error is measured against (default: by bundle mode)")
    parser.add_argument("--json", action="store_true", help="print the written paths as JSON on stdout")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from analysis.show import animate, is_run, plot_bundle, plot_run
    from core.files import check_output_file

    folder = Path(args.folder)
    run_folder = is_run(folder)
    if not run_folder and not (folder / "manifest.json").is_file():
        raise InputError("expected a run folder (run.json) or a bundle folder (manifest.json)", str(folder))
    here = folder.resolve()
    out = Path(args.output) if args.output else here.parent / f"{here.name}.png"
    if out.suffix.lower() != ".png":
        raise InputError("expected a .png file name for -o", str(out))
    if args.animate and Path(args.animate).suffix.lower() != ".gif":
        raise InputError("expected a .gif file name for --animate", args.animate)
    for path in (out, args.animate):
        if path:
            check_output_file(path)
    err = Console(stderr=True)
    try:
        with err.status(f"drawing {folder}"):
            png = plot_run(folder, out, args.reference) if run_folder else plot_bundle(folder, out)
        gif = None
        if args.animate:
            with err.status(f"animating {folder} → {args.animate}"):
                gif = animate(folder, args.animate)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", exc.filename or str(out)) from None
    if args.json:
        json.dump({"png": str(png), "gif": None if gif is None else str(gif)}, sys.stdout)
        sys.stdout.write("\n")
    else:
        Console().print(f"wrote {png}" + (f" and {gif}" if gif else ""))
    return exitcodes.OK

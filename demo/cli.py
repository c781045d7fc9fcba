"""``lightloop demo`` and ``lightloop report``."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..bundle import UserError
from ..bundle.outputs import claim_folder


class DemoError(UserError, ValueError):
    """A user-facing demo error (bad option, missing output folder)."""


def _demo(args: argparse.Namespace) -> int:
    from . import experiments as X
    from .run import QUALITIES, run_demo, summary_table

    if args.quality not in QUALITIES:
        raise DemoError(f"--quality: expected one of {', '.join(QUALITIES)}, got {args.quality!r}")
    try:
        X.parse_only(args.only)
    except ValueError as e:
        raise DemoError(str(e)) from None
    if args.workers is not None and args.workers < 1:
        raise DemoError(f"--workers: expected a positive number, got {args.workers}")
    from .state import STATE_FILE

    # --out: absent, empty or an earlier demo's folder, not in a bundle, writable
    with claim_folder(args.out, command="demo", marker=STATE_FILE, force=args.force):
        res = run_demo(out=args.out, quality=args.quality, only=args.only, workers=args.workers)
    print()
    print(summary_table(res))
    bad = [s for s, d in res.sections.items() if d.get("status") == "failed"]
    return 1 if bad else 0


def _report(args: argparse.Namespace) -> int:
    """``report RUN_DIR...``: the page of simulate runs; ``report [--out OUT]``: the demo's."""
    runs = list(args.runs or [])
    if len(runs) == 1 and (Path(runs[0]) / "runs").is_dir() and not (Path(runs[0]) / "trace.npz").exists():
        args.out, runs = runs[0], []  # "lightloop report out": the demo's output folder
    if runs:
        from .runreport import build_run_report

        path = build_run_report(runs, args.out, bundle=args.bundle, force=args.force)
        print(f"report: {path}")
        return 0
    from .report import build_report

    out = Path(args.out or "out")
    if not (out / "runs").is_dir():
        raise DemoError(f"{out}/runs: no saved runs here; run 'lightloop demo --out {out}' first, "
                        "or give the folders 'lightloop simulate --out' wrote: lightloop report RUN_DIR...")
    from .state import STATE_FILE

    # OUT/report: a demo's own (OUT holds its state), absent, empty or an earlier report; not
    # in a bundle; writable
    ours = args.force or (out / STATE_FILE).exists()
    with claim_folder(out / "report", command="report", marker="index.html", force=ours):
        path = build_report(out)
    print(f"report: {path}")
    return 0


def add_report_option(simulate: argparse.ArgumentParser) -> None:
    """``simulate --report``: the run's page in OUT/report/ once simulate has written OUT.

    The page is built up here (it shows pictures of the bundle, above the scenario floor),
    so this wraps the ``simulate`` command that scenario/cli.py registered."""
    inner = simulate.get_default("func")
    simulate.add_argument("--report", action="store_true",
                          help="also write OUT/report/index.html (as 'lightloop report OUT')")

    def run(args: argparse.Namespace) -> int:
        rc = inner(args)
        if rc == 0 and args.report:
            from .runreport import build_run_report

            path = build_run_report([args.out])
            if not getattr(args, "quiet", False):
                print(f"  report: {path}")
        return rc

    simulate.set_defaults(func=run)


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="reproduce the paper's experiments end to end and write an HTML report",
        description="Bake the built-in rooms (cached), run the paper's experiment series, a weight "
                    "sweep, a day-long video and the test bench (the example controllers through "
                    "lightloop serve), and write OUT/report/index.html (it fills in as "
                    "experiments finish).")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--quality", default="draft", help="bake quality: draft|preview|final "
                   "(default draft: the whole demo ~45 min cold on 2 cores, mostly baking; higher = less noise)")
    p.add_argument("--only", default=None,
                   help="comma list of parts: exp1,exp2,exp3,exp4,annual,sweep,shade,video,bench (default: all)")
    p.add_argument("--workers", type=int, default=None, help="bake worker processes")
    p.add_argument("--force", action="store_true",
                   help="write into an --out folder that holds files lightloop did not write")
    p.set_defaults(func=_demo)

    r = subparsers.add_parser(
        "report", help="the HTML report of simulate runs (RUN_DIR...) or of the demo (--out OUT)",
        description="With RUN_DIR folders (the --out of 'lightloop simulate'): write a page of "
                    "their traces, energy, spreads, setpoint error, the daylight verdict, the "
                    "ceiling plan over the day, room pictures, false colour and isolux plans, "
                    "runs side by side (default RUN_DIR/report/index.html). Without: rebuild the "
                    "demo report from OUT/runs (no simulation).")
    r.add_argument("runs", nargs="*", metavar="RUN_DIR", help="simulate output folders to report on")
    r.add_argument("--out", default=None,
                   help="report folder (default: the first RUN_DIR/report; for the demo: out)")
    r.add_argument("--bundle", default=None, metavar="DIR",
                   help="the room bundle, when the one the run names has moved")
    r.add_argument("--force", action="store_true",
                   help="replace an index.html in --out that this command did not write")
    r.set_defaults(func=_report)
    simulate = subparsers.choices.get("simulate")  # registered by scenario/cli.py, before us
    if simulate is not None:
        add_report_option(simulate)
    annual = subparsers.choices.get("annual")
    if annual is not None:
        add_pictures_option(annual)


def add_pictures_option(annual: argparse.ArgumentParser) -> None:
    """``annual --pictures``: the room at chosen hours of the year (``demo/annual_hours.py``)
    in OUT/hours/, from the bundle's per-patch bases; pictures live above the scenario floor,
    so this hooks into the ``annual`` command that scenario/cli.py registered."""
    inner = annual.get_default("func")
    annual.add_argument("--pictures", action="store_true",
                        help="also picture the room at chosen hours (OUT/hours/: view and floor "
                             "plan; needs a bundle baked with [daylight] patch_bases)")

    def run(args: argparse.Namespace) -> int:
        if args.pictures:
            args.check_annual_bundle, args.after_annual = _hour_pictures(bool(getattr(args, "quiet", False)))
        return inner(args)

    annual.set_defaults(func=run)


def _hour_pictures(quiet: bool):
    """(check, after) for ``annual --pictures``: refuse a room without per-patch bases before
    the year runs; then write the pictures."""
    from .annual_hours import hour_pictures, patch_bases_note

    held = {}

    def check(bundle) -> None:
        why = patch_bases_note(bundle)
        if why:
            raise DemoError(f"--pictures: {why}")
        held["bundle"] = bundle

    def after(res, out) -> None:
        recs = hour_pictures(res, held["bundle"], Path(out) / "hours")
        if not quiet:
            print(f"  pictures of {len(recs)} hours in {Path(out) / 'hours'}: "
                  + ", ".join(f"{r['key']} {r['time'][:13]}" for r in recs))
    return check, after

"""``lightloop simulate SCENARIO.toml --out DIR``: run one controller experiment.

Writes ``DIR/trace.npz``, ``DIR/summary.json`` and ``DIR/trace.csv`` (see
docs/controller.md). Flags override the scenario's weights and iterations.
"""

from __future__ import annotations

import argparse
import sys

from .scenario import ScenarioError, load_scenario, run_scenario, write_outputs

USER_ERRORS = (ScenarioError,)


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="run the feedback lighting controller on a scenario file",
        description="Run the paper's projected-gradient lighting controller on the room "
                    "bundle a scenario names; write trace.npz, summary.json and trace.csv.")
    p.add_argument("scenario", help="scenario TOML file (see docs/controller.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--alpha-Uc", dest="alpha_Uc", type=float, metavar="X",
                   help="weight on colour uniformity (overrides the scenario for the whole run)")
    p.add_argument("--alpha-Ub", dest="alpha_Ub", type=float, metavar="X",
                   help="weight on brightness uniformity (whole run)")
    p.add_argument("--alpha-E", dest="alpha_E", type=float, metavar="X",
                   help="weight on energy (whole run)")
    p.add_argument("--iterations", type=int, metavar="K", help="controller iterations per step")
    p.add_argument("--bundle", metavar="DIR", help="use this room bundle instead of the scenario's")
    p.add_argument("--plant", metavar="DIR", help="measure with this bundle (model mismatch)")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_simulate)


def _simulate(args: argparse.Namespace) -> int:
    scn = load_scenario(args.scenario)
    overrides = {"alpha_Uc": args.alpha_Uc, "alpha_Ub": args.alpha_Ub, "alpha_E": args.alpha_E,
                 "iterations": args.iterations, "bundle": args.bundle, "plant": args.plant}
    trace, summary = run_scenario(scn, {k: v for k, v in overrides.items() if v is not None})
    out = write_outputs(trace, summary, args.out)
    if not args.quiet:
        en, cv = summary["energy"], summary["convergence"]
        w = summary["weights"]
        lines = [
            f"{scn.name}: {summary['room']}, {summary['n_fixtures']} fixtures, "
            f"{summary['n_sensors']} sensors, {summary['n_steps']} steps x "
            f"{summary['iterations']} iterations",
            f"  weights aUc={w['alpha_Uc']:g} aUb={w['alpha_Ub']:g} aE={w['alpha_E']:g}"
            + (f" (+{len(w['schedule']) - 1} scheduled changes)" if w["schedule"] else ""),
            (f"  mean power {en['mean_power_w']:.1f} W over "
             f"{'the window ' + '-'.join(en['window']) if en['window'] else 'the whole run'}"
             f" = {_pct(en['pct_of_full_on'])} of fully on"
             + (f", {_pct(en['pct_of_baseline'])} of the baseline" if en["pct_of_baseline"] is not None else "")
             + f"; {en['energy_kwh']:.3f} kWh") if en["n_steps_in_window"] else
            (f"  no step falls in the energy window {'-'.join(en['window'] or [])} (the run's "
             f"{en['n_steps']} steps span {_span(trace.times)}), so there are no energy figures; "
             "set [energy] window = \"all\" or run the hours you want measured"),
            f"  final projected-gradient norm {cv['kkt_final']:.3g} (max {cv['kkt_max']:.3g})",
            f"  wrote {out}/trace.npz, summary.json, trace.csv",
        ]
        print("\n".join(lines), file=sys.stdout)
    return 0


def _span(times) -> str:
    t = list(times or [])
    return f"{t[0]} to {t[-1]}" if t else "no clock times"


def _pct(x) -> str:
    return "n/a" if x is None else f"{x:.1f} %"

"""``lightloop simulate`` and ``lightloop twin``: the commands that run the law against a plant.

* ``simulate SCENARIO.toml --out DIR`` runs one controller experiment and writes
  ``DIR/trace.npz``, ``DIR/summary.json`` and ``DIR/trace.csv`` (docs/controller.md); flags
  override the scenario's weights and iterations.
* ``twin BUNDLE --effects ... --out measured.csv`` writes a synthetic measurement log: the
  room seen through hidden sensor effects (``sensor_models.twin``), open-loop sweeps then
  the paper's testbed controller run (:class:`.testbed.Exp4`) -- docs/sensor_models.md.
"""

from __future__ import annotations

import argparse
import math
import sys

from ..bundle import load_bundle
from ..sensor_models.cli import effect_names, load_params
from ..sensor_models.base import EffectError
from ..sensor_models.registry import library, twin_only
from ..sensor_models.twin import LogPlan, make_twin
from .spec import load_scenario, run_scenario, write_outputs
from .testbed import Exp4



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

    p = subparsers.add_parser(
        "twin", help="synthetic testbed: a measurement log through hidden sensor effects",
        description="Write a measurement log (identification sweeps, random excitation and the "
                    "paper's testbed controller run) of BUNDLE's room as seen through the chosen "
                    "effects plus noise, and the hidden truth in <out>.truth.json.")
    p.add_argument("bundle", help="bundle directory")
    p.add_argument("--effects", default="",
                   help="comma-separated effects, e.g. crosstalk,angular_response (library: "
                        + ", ".join(library()) + "; twin-only: " + ", ".join(twin_only())
                        + "; docs/sensor_models.md)")
    p.add_argument("--seed", type=int, default=0, help="seed for hidden parameters, schedule, noise")
    p.add_argument("--out", required=True, help="output CSV (e.g. measured.csv)")
    p.add_argument("--noise", type=float, default=0.003,
                   help="sensor noise std in normalised reading units (default 0.003)")
    p.add_argument("--noise-rel", type=float, default=0.0, metavar="F",
                   help="noise that grows with the reading: std += F x the noise-free reading "
                        "(default 0)")
    p.add_argument("--params", default=None,
                   help="effect parameters as JSON {name: params} or @file.json; effects without "
                        "given parameters get random ones from the seed")
    p.add_argument("--units", choices=("normalized", "lux"), default="normalized")
    p.add_argument("--dt", type=float, default=0.5, help="seconds between open-loop samples")
    p.add_argument("--hold", type=int, default=3, help="samples per held command")
    p.add_argument("--random-steps", type=int, default=80, help="random multi-level commands")
    p.add_argument("--no-controller", action="store_true", help="omit the testbed controller run")
    p.set_defaults(func=_twin)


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


def _twin(args) -> int:
    b = load_bundle(args.bundle)
    names = effect_names(args.effects, allow_twin_only=True)
    if not math.isfinite(args.noise) or args.noise < 0:
        raise EffectError(f"--noise must be a number >= 0, got {args.noise}")
    if not math.isfinite(args.noise_rel) or args.noise_rel < 0:
        raise EffectError(f"--noise-rel must be a number >= 0, got {args.noise_rel}")
    if not math.isfinite(args.dt) or args.dt <= 0 or args.hold < 1 or args.random_steps < 0:
        raise EffectError("--dt must be > 0, --hold >= 1, --random-steps >= 0")
    plan = LogPlan(dt=args.dt, hold=args.hold, n_random=args.random_steps,
                   closed_loop=None if args.no_controller else Exp4())
    tw = make_twin(b, names, args.seed, noise_std=args.noise, noise_rel=args.noise_rel,
                   params=load_params(args.params), plan=plan)
    log, side = tw.write_log(args.out, units=args.units)
    print(f"wrote {log} ({len(tw.history['t'])} rows) and {side}")
    print("hidden effects: " + (", ".join(e["name"] for e in tw.truth["effects"]) or "none")
          + f"; noise std {args.noise}" + (f" + {args.noise_rel} x reading" if args.noise_rel else ""))
    return 0

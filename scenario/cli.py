"""``lightloop simulate`` and ``lightloop twin``: the commands that run the law against a plant.

* ``simulate SCENARIO.toml --out DIR`` runs one controller experiment and writes
  ``DIR/trace.npz``, ``DIR/summary.json`` and ``DIR/trace.csv`` (docs/controller.md); flags
  override the scenario's weights and iterations.
* ``annual SCENARIO.toml --out DIR`` runs the scenario over a year of weather
  (``scenario/annual.py``, docs/climate.md).
* ``twin BUNDLE --effects ... --out measured.csv`` writes a synthetic measurement log: the
  room seen through hidden sensor effects (``sensor_models.twin``), open-loop sweeps then
  the paper's testbed controller run (:class:`.testbed.Exp4`) -- docs/sensor_models.md.

Both claim their output paths before any work (``bundle.outputs``: never a file lightloop did
not write, unless ``--force``; never inside a bundle; a folder that cannot be written is one
line at the start) and show progress on a terminal (``bundle.progress``; none with
``--quiet`` or when stderr is not a terminal).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings

from ..bundle import claim_file, claim_files, claim_folder, load_bundle
from ..bundle.progress import terminal
from ..sensor_models.cli import effect_names, load_params
from ..sensor_models.base import EffectError
from ..sensor_models.registry import library, twin_only
from ..sensor_models.twin import LogPlan, make_twin, truth_path
from .daylight import verdict_of_run
from .spec import load_scenario, open_bundle, run_scenario, write_outputs
from .testbed import Exp4


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="run the feedback lighting controller on a scenario file",
        description="Run the paper's projected-gradient lighting controller on the room "
                    "bundle a scenario names; write trace.npz, summary.json and trace.csv.")
    p.add_argument("scenario", help="scenario TOML file (docs/controller.md); the paper's "
                   "experiments are demo/scenarios/<key>.toml, e.g. demo/scenarios/exp1e-0.001.toml")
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
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing on success (and no progress)")
    p.add_argument("--force", action="store_true",
                   help="replace output files lightloop did not write (or that were changed)")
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
    p.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out (or its .truth.json) that lightloop did not write")
    p.set_defaults(func=_twin)

    p = subparsers.add_parser(
        "annual", help="run the controller and two reference strategies over a year of weather",
        description="A year in the room: the bundle's daylight coefficients under every hour of a "
                    "weather file (EPW or TMY3; default pvlib's Greensboro TMY3), the scenario's "
                    "law, fixed output and a daylight-harvesting dimmer over the occupied hours; "
                    "writes summary.json, monthly.csv, hourly.npz and PNG plots (docs/climate.md).")
    p.add_argument("scenario", help="scenario TOML file; its [annual] table sets the year")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--weather", metavar="PATH", help="EPW or TMY3 file (overrides annual.weather)")
    p.add_argument("--bundle", metavar="DIR", help="a version-2 bundle (or window-toy[:NXxNY]) "
                   "instead of the scenario's")
    p.add_argument("--no-sweep", action="store_true", help="skip the weight sweep over the year")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.add_argument("--force", action="store_true",
                   help="write into an --out folder that holds files lightloop did not write")
    p.set_defaults(func=_annual)


#: the most open-loop rows ``twin`` writes (a 60-fixture room's sweeps are ~2000 rows)
MAX_LOG_ROWS = 10_000_000
#: what ``simulate`` writes into its --out folder (scenario.spec.write_outputs)
SIMULATE_OUTPUTS = ("trace.npz", "summary.json", "trace.csv")


def _simulate(args: argparse.Namespace) -> int:
    overrides = {"alpha_Uc": args.alpha_Uc, "alpha_Ub": args.alpha_Ub, "alpha_E": args.alpha_E,
                 "iterations": args.iterations, "bundle": args.bundle, "plant": args.plant}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FutureWarning)
        scn = load_scenario(args.scenario)
        claim = claim_files(args.out, SIMULATE_OUTPUTS, command="simulate", force=args.force)
        with terminal(quiet=args.quiet) as show:
            trace, summary = run_scenario(
                scn, {k: v for k, v in overrides.items() if v is not None},
                progress=lambda s, d, n: show(f"simulate {scn.name}: {s}", d, n))
    for w in caught:  # an old key's spelling: one line each; anything else as Python shows it
        if issubclass(w.category, FutureWarning):
            print(f"lightloop simulate: note: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    # is the saving the daylight's? (scenario/daylight.py; a toy room has no path to reload)
    verdict = verdict_of_run(trace, summary, None if summary.get("bundle") else
                             open_bundle(scn, "bundle", args.bundle or scn.bundle))
    if verdict is not None:
        summary["daylight_alone"] = verdict.to_json()
    with claim:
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
            *([f"  {verdict.sentence}"] if verdict is not None and verdict.sentence else []),
            f"  final projected-gradient norm {cv['kkt_final']:.3g} (max {cv['kkt_max']:.3g})",
            f"  wrote {out}/trace.npz, summary.json, trace.csv",
        ]
        print("\n".join(lines), file=sys.stdout)
    return 0


def _annual(args: argparse.Namespace) -> int:
    from .annual import run_annual_scenario, write_annual

    say = (lambda m: None) if args.quiet else (lambda m: print(m, flush=True))
    # the folder is refused before the year runs: in a bundle, unwritable, or holding files
    # lightloop did not write (bundle/outputs.py)
    claim = claim_folder(args.out, command="annual", marker="hourly.npz", force=args.force)
    res = run_annual_scenario(args.scenario, weather=args.weather, bundle=args.bundle,
                              sweep=False if args.no_sweep else None, progress=say,
                              check=getattr(args, "check_annual_bundle", None))
    with claim:
        out = write_annual(res, args.out, plots=not args.no_plots)
        after = getattr(args, "after_annual", None)   # set by options other floors add
        if after is not None:
            after(res, out)
    if not args.quiet:
        s = res.summary
        lines = [f"{res.room}: {s['schedule']['occupied_hours']} occupied hours of "
                 f"{s['weather']['source']} ({s['weather']['site']['name'] or 'site'})"]
        for k, v in s["strategies"].items():
            per_m2 = f", {v['energy_kwh_m2']:.2f} kWh/m^2" if v["energy_kwh_m2"] is not None else ""
            lines.append(f"  {k:<10s} {v['energy_kwh']:8.1f} kWh/yr{per_m2}; hours below setpoint "
                         f"per sensor: mean {v['hours_below_setpoint_mean']:.0f}, max "
                         f"{v['hours_below_setpoint_max']}")
        for k, v in s["savings"].items():
            lines.append(f"  saving {k.replace('_', ' ')}: {100 * v:.1f} %")
        if s["workplane"]:
            w = s["workplane"]
            lines.append(f"  workplane ({w['points']} points): sDA300/50% {100 * w['sDA_300_50']:.0f} %, "
                         f"ASE1000/250h {100 * w['ASE_1000_250h']:.0f} %")
        lines.append(f"  wrote {out}/summary.json, monthly.csv, hourly.npz"
                     + ("" if args.no_plots else " and plots"))
        print("\n".join(lines))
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
    rows = plan.n_open_loop(b.n_fixtures)
    if rows > MAX_LOG_ROWS:
        raise EffectError(f"--hold {args.hold} and --random-steps {args.random_steps} make "
                          f"{rows:.3g} open-loop rows for {b.n_fixtures} fixtures, more than the "
                          f"plausible {MAX_LOG_ROWS:.0e}; lower them")
    claim = claim_file(args.out, command="twin", force=args.force,
                       also=[truth_path(args.out).name], what="the log", example="measured.csv")
    tw = make_twin(b, names, args.seed, noise_std=args.noise, noise_rel=args.noise_rel,
                   params=load_params(args.params), plan=plan)
    with terminal(quiet=args.quiet) as show, claim:
        log, side = tw.write_log(args.out, units=args.units,
                                 progress=lambda s, d, n: show(f"twin: {s}", d, n))
    print(f"wrote {log} ({len(tw.history['t'])} rows) and {side}")
    print("hidden effects: " + (", ".join(e["name"] for e in tw.truth["effects"]) or "none")
          + f"; noise std {args.noise}" + (f" + {args.noise_rel} x reading" if args.noise_rel else ""))
    return 0

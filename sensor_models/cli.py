"""`lightloop twin` and `lightloop calibrate` (argument parsing only; logic elsewhere)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from .angular import AngularError
from .calibrate import CalibrationError
from .effects import EffectError
from .logs import LogError

USER_ERRORS = (LogError, EffectError, CalibrationError, AngularError)


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "twin", help="synthetic testbed: a measurement log through hidden sensor effects",
        description="Write a measurement log (identification sweeps, random excitation and the "
                    "paper's testbed controller run) of BUNDLE's room as seen through the chosen "
                    "effects plus noise, and the hidden truth in <out>.truth.json.")
    p.add_argument("bundle", help="bundle directory")
    p.add_argument("--effects", default="",
                   help="comma-separated effects, e.g. crosstalk,angular_response (library: gain, "
                        "offset, crosstalk, angular_response, dimming_curve, thermal_droop, "
                        "saturation, latency, ambient; twin-only: light_leak, sensor_power)")
    p.add_argument("--seed", type=int, default=0, help="seed for hidden parameters, schedule, noise")
    p.add_argument("--out", required=True, help="output CSV (e.g. measured.csv)")
    p.add_argument("--noise", type=float, default=0.003,
                   help="sensor noise std in normalised reading units (default 0.003)")
    p.add_argument("--params", default=None,
                   help="effect parameters as JSON {name: params} or @file.json; effects without "
                        "given parameters get random ones from the seed")
    p.add_argument("--units", choices=("normalized", "lux"), default="normalized")
    p.add_argument("--dt", type=float, default=0.5, help="seconds between open-loop samples")
    p.add_argument("--hold", type=int, default=3, help="samples per held command")
    p.add_argument("--random-steps", type=int, default=80, help="random multi-level commands")
    p.add_argument("--no-controller", action="store_true", help="omit the testbed controller run")
    p.set_defaults(func=_twin)

    c = subparsers.add_parser(
        "calibrate", help="explain a measurement log with the effect library; calibrated bundle",
        description="Predict LOG with BUNDLE, diagnose the residual, select effects greedily "
                    "(held-out confirmation, BIC parsimony), report honestly what remains, and "
                    "write report.json, report.md (plots), diagnostics.json and DIR/bundle/.")
    c.add_argument("--bundle", required=True, help="bundle directory")
    c.add_argument("--log", required=True, help="measurement log CSV")
    c.add_argument("--out", required=True, help="output directory")
    c.add_argument("--units", choices=("normalized", "lux"), default="normalized",
                   help="units of the log's y columns")
    c.add_argument("--drop-incomplete", action="store_true",
                   help="drop rows with missing readings (reported) instead of failing")
    c.add_argument("--effects", default=None,
                   help="restrict the candidate effects (comma-separated; default: the library)")
    c.add_argument("--blocks", type=int, default=9, help="time blocks for the train/held-out split")
    c.add_argument("--no-plots", action="store_true")
    c.set_defaults(func=_calibrate)


def _effect_names(text: str, **kw) -> list[str]:
    """``--effects`` parsed, its errors naming the option."""
    from .effects import parse_names

    try:
        return parse_names(text, **kw)
    except EffectError as e:
        raise EffectError(f"--effects {text!r}: {e}") from None


def _load_params(text: str | None) -> dict | None:
    if not text:
        return None
    src = "--params"
    if text.startswith("@"):
        path = Path(text[1:])
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such parameter file (--params @FILE)")
        src, text = str(path), path.read_text(encoding="utf-8")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise EffectError(f"{src}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    if not isinstance(d, dict):
        raise EffectError(f"{src}: expected an object {{effect_name: {{param: value}}}}")
    return d


def _twin(args) -> int:
    from ..controller.bundle import load_bundle
    from .twin import LogPlan, make_twin

    b = load_bundle(args.bundle)
    names = _effect_names(args.effects, allow_twin_only=True)
    if not math.isfinite(args.noise) or args.noise < 0:
        raise EffectError(f"--noise must be a number >= 0, got {args.noise}")
    if not math.isfinite(args.dt) or args.dt <= 0 or args.hold < 1 or args.random_steps < 0:
        raise EffectError("--dt must be > 0, --hold >= 1, --random-steps >= 0")
    plan = LogPlan(dt=args.dt, hold=args.hold, n_random=args.random_steps,
                   controller=not args.no_controller)
    tw = make_twin(b, names, args.seed, noise_std=args.noise, params=_load_params(args.params),
                   plan=plan)
    log, side = tw.write_log(args.out, units=args.units)
    print(f"wrote {log} ({len(tw.history['t'])} rows) and {side}")
    print("hidden effects: " + (", ".join(e["name"] for e in tw.truth["effects"]) or "none")
          + f"; noise std {args.noise}")
    return 0


def _calibrate(args) -> int:
    from .calibrate import calibrate
    from .effects import LIBRARY

    if args.blocks < 2:
        raise EffectError(f"--blocks {args.blocks}: give at least 2 time blocks (one is held out)")
    cands = _effect_names(args.effects) if args.effects is not None else list(LIBRARY)
    if args.effects is not None and not cands:
        raise EffectError(f"--effects {args.effects!r} names no effect; list some (known: "
                          f"{', '.join(LIBRARY)}) or leave --effects out for the whole library")
    res = calibrate(args.bundle, args.log, args.out, units=args.units,
                    missing="drop" if args.drop_incomplete else "error", candidates=cands,
                    n_blocks=args.blocks, plots=not args.no_plots)
    r = res.report
    print("effects: " + (", ".join(e["name"] for e in r["effects"]) or "none"))
    print(f"held-out RMSE {r['rmse_before']:.5g} -> {r['rmse_after']:.5g}; "
          f"CV(RMSE) {100 * r['cv_rmse_before']:.2f}% -> {100 * r['cv_rmse_after']:.2f}%; "
          f"NMBE {100 * r['nmbe_before']:.2f}% -> {100 * r['nmbe_after']:.2f}%")
    print(f"unexplained: {str(r['unexplained']).lower()}: {r['unexplained_detail']}")
    print(f"wrote {res.out_dir}/report.json, report.md, diagnostics.json, bundle/")
    return 0

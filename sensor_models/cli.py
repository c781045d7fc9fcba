"""`lightloop calibrate` (argument parsing only; logic elsewhere), and the option parsers
that ``lightloop twin`` (``scenario/cli.py``) shares with it."""

from __future__ import annotations

import json
from pathlib import Path

from .effects import EffectError



def add_commands(subparsers) -> None:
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


def effect_names(text: str, **kw) -> list[str]:
    """``--effects`` parsed, its errors naming the option."""
    from .effects import parse_names

    try:
        return parse_names(text, **kw)
    except EffectError as e:
        raise EffectError(f"--effects {text!r}: {e}") from None


def load_params(text: str | None) -> dict | None:
    if not text:
        return None
    src = "--params"
    if text.startswith("@"):
        path = Path(text[1:])
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such parameter file (--params @FILE)")
        try:
            src, text = str(path), path.read_text(encoding="utf-8")
        except UnicodeDecodeError as e:
            raise EffectError(f"{path}: not UTF-8 text (byte {e.start}); --params @FILE names a "
                              "JSON file {effect_name: {param: value}}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise EffectError(f"{src}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    if not isinstance(d, dict):
        raise EffectError(f"{src}: expected an object {{effect_name: {{param: value}}}}")
    return d


def _calibrate(args) -> int:
    from .calibration import calibrate
    from .effects import LIBRARY

    if args.blocks < 2:
        raise EffectError(f"--blocks {args.blocks}: give at least 2 time blocks (one is held out)")
    cands = effect_names(args.effects) if args.effects is not None else list(LIBRARY)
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

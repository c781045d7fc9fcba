"""`lightloop calibrate` (argument parsing and terminal output only; logic elsewhere), and
the option parsers that ``lightloop twin`` (``scenario/cli.py``) shares with it."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .base import EffectError


def add_commands(subparsers) -> None:
    c = subparsers.add_parser(
        "calibrate", help="explain a measurement log with the effect library; calibrated bundle",
        description="Predict LOG with BUNDLE, search the effect library (held-out confirmation, "
                    "BIC parsimony), judge every effect, report honestly and with locations what "
                    "remains, and write report.json, report.md (plots), diagnostics.json and "
                    "DIR/bundle/ as one set.")
    c.add_argument("--bundle", required=True, help="bundle directory")
    c.add_argument("--log", required=True, help="measurement log CSV")
    c.add_argument("--out", required=True, help="output directory")
    c.add_argument("--units", choices=("normalized", "lux"), default="normalized",
                   help="units of the log's y columns")
    c.add_argument("--drop-incomplete", action="store_true",
                   help="drop rows with missing readings (reported) instead of failing")
    c.add_argument("--effects", default=None,
                   help="restrict the candidate effects (comma-separated; default: the library, "
                        "plug-ins included)")
    c.add_argument("--blocks", type=int, default=9, help="time blocks for the train/held-out split")
    c.add_argument("--no-plots", action="store_true")
    c.add_argument("--force", action="store_true",
                   help="replace output files in --out that lightloop did not write (or that "
                        "changed since); files of yours with other names are never touched")
    c.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing on success (no progress either)")
    c.set_defaults(func=_calibrate)


def effect_names(text: str, **kw) -> list[str]:
    """``--effects`` parsed, its errors naming the option."""
    from .registry import parse_names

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


class TerminalProgress:
    """``progress(stage, effect, elapsed)`` printing one self-overwriting line on a
    terminal (at most five updates a second, and at every change of stage)."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self._last = (None, 0.0)
        self._width = 0

    def __call__(self, stage: str, effect: str | None, elapsed: float) -> None:
        now = time.monotonic()
        if stage == self._last[0] and now - self._last[1] < 0.2:
            return
        self._last = (stage, now)
        text = f"calibrate [{elapsed:6.1f} s] {stage}" + (f": {effect}" if effect else "")
        self.stream.write("\r" + text.ljust(self._width))
        self._width = len(text)
        self.stream.flush()

    def done(self) -> None:
        if self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()


def verdict_line(report: dict) -> str:
    """The one line the terminal gets for the verdict (report.md has the whole story)."""
    nf = report["noise_floor"]
    if report["unexplained"]:
        words = "; ".join(f["words"] for f in report["unexplained_findings"][:2])
        more = len(report["unexplained_findings"]) - 2
        return (f"unexplained: true -- {words}" + (f"; and {more} more" if more > 0 else "")
                + " (report.md says where)")
    if nf["sigma"] and "below the practical size" in report["unexplained_detail"]:
        return (f"unexplained: false -- what is left ({nf['rmse_over_noise_floor']:.2f} x the noise "
                f"floor) is below the practical size {report['min_practical_size']:.3g}")
    if nf["sigma"]:
        return (f"unexplained: false -- the residual is at the sensor noise floor (held-out RMS "
                f"{report['rmse_after']:.4g}, {nf['rmse_over_noise_floor']:.2f} x the floor "
                f"estimated from {nf['method'].replace('_', ' ')})")
    return ("unexplained: false -- no structure found, but the noise floor could not be estimated, "
            "so it is not known whether what is left is sensor noise")


def _calibrate(args) -> int:
    from .calibration import Calibrator
    from .registry import library

    if args.blocks < 2:
        raise EffectError(f"--blocks {args.blocks}: give at least 2 time blocks (one is held out)")
    cands = effect_names(args.effects) if args.effects is not None else None
    if args.effects is not None and not cands:
        raise EffectError(f"--effects {args.effects!r} names no effect; list some (known: "
                          f"{', '.join(library())}) or leave --effects out for the whole library")
    bar = TerminalProgress() if not args.quiet and sys.stderr.isatty() else None
    cal = Calibrator(effects=cands, blocks=args.blocks, units=args.units,
                     missing="drop" if args.drop_incomplete else "error", plots=not args.no_plots,
                     progress=bar)
    try:
        cal.fit(args.bundle, args.log)
        out = cal.write(args.out, force=args.force)
    finally:
        if bar is not None:
            bar.done()
    if args.quiet:
        return 0
    r = cal.report_
    print("effects: " + (", ".join(e["name"] for e in r["effects"]) or "none written"))
    for e in r["effects_not_written"]:
        print(f"  not written: {e['name']} ({e['verdict']}): {e['reason']}")
    if r["wiring"]["pairs"]:
        print("wiring: " + ", ".join(r["wiring"]["pairs"]) + " (fixed in the calibrated bundle's wiring map)")
    cv = (lambda x: "n/a" if x is None else f"{100 * x:.2f}%")
    print(f"held-out RMSE {r['rmse_before']:.5g} -> {r['rmse_after']:.5g}; "
          f"CV(RMSE) {cv(r['cv_rmse_before'])} -> {cv(r['cv_rmse_after'])}; "
          f"NMBE {cv(r['nmbe_before'])} -> {cv(r['nmbe_after'])}")
    print(verdict_line(r))
    if r["bundle_written"]:
        print(f"wrote {out}/report.json, report.md, diagnostics.json, bundle/")
    else:
        print(f"no calibrated bundle written: {r['bundle_not_written_reason']}")
        print(f"wrote {out}/report.json, report.md, diagnostics.json")
    return 0

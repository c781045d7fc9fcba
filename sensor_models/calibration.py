"""`lightloop calibrate`: explain a measurement log with the effect library, honestly.

Steps (docs/calibration.md):

1. predict the log with the bundle as is (ideal sensors); split train / held-out in
   contiguous time blocks (:func:`.fitting.split_blocks`);
2. diagnose the residual (:mod:`.diagnosis`);
3. greedy effect selection on the training blocks with held-out confirmation and a BIC
   parsimony criterion (:func:`.fitting.select_effects`); generic probes compete so that
   structure outside the library is not fitted away by a wrong effect;
4. decide whether structured residual remains (probes chosen, residual above the noise
   floor, or generic structure models that predict the held-out residual) and describe it;
5. write ``report.json`` (keys exactly as the issue asks), ``report.md`` with residual plots
   before and after, ``diagnostics.json`` (everything else) and ``bundle/``: the input bundle
   with the fitted effects recorded in its manifest (``fixture_effects``,
   ``sensor_effects``, ``calibration``) and the linear ones baked into ``C``/``D``, which
   :func:`plant_from_bundle` turns into a Plant that reproduces the measured behaviour.

Metrics (held-out readings only; n readings, p fitted parameters, ybar = mean measured):
``rmse = sqrt(sum e^2 / n)``; ASHRAE Guideline 14 ``cv_rmse = sqrt(sum e^2 / (n - p)) / ybar``
and ``nmbe = sum e / ((n - p) ybar)`` with ``e = measured - predicted``, as fractions (x100
for percent).
"""

from __future__ import annotations

import copy
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle import Bundle, UserError, atomic_write_files, claim_files, load_bundle, save_bundle
from . import angular as _ang
from . import diagnosis as D
from . import effects as E
from .fitting import PROBES, FitData, Fitter, Selection, block_count, select_effects, split_blocks
from .logs import MeasurementLog, read_log
from .model import SensorModel, SensorPlant
from .plant import plant_from_bundle

REPORT_KEYS = ("effects", "rmse_before", "rmse_after", "cv_rmse_before", "cv_rmse_after",
               "nmbe_before", "nmbe_after", "unexplained", "unexplained_detail")
LINEAR_BAKEABLE = ("angular_response", "crosstalk", "gain")


class CalibrationError(UserError, ValueError):
    """The log cannot be calibrated against this bundle (message says why and what to do)."""


@dataclass
class CalibrationResult:
    effects: list[dict]                  # [{"name", "params"}] in the order added
    report: dict[str, Any]               # the report.json content
    diagnostics: dict[str, Any]          # before/after views, selection log, tests
    selection: Selection
    model: SensorModel                   # fitted library effects on the input bundle's C
    calibrated_bundle: Bundle
    out_dir: Path | None = None
    extra_columns: list[str] = field(default_factory=list)

    @property
    def unexplained(self) -> bool:
        return bool(self.report["unexplained"])

    def plant(self, **kw) -> SensorPlant:
        """A Plant reproducing the measured behaviour (from the calibrated bundle)."""
        return plant_from_bundle(self.calibrated_bundle, **kw)


# ---------------------------------------------------------------------------------------
# metrics (ASHRAE Guideline 14)
# ---------------------------------------------------------------------------------------
def metrics(meas: np.ndarray, pred: np.ndarray, p: int) -> dict[str, float]:
    """rmse, cv_rmse, nmbe over all entries (see module docstring for the formulas)."""
    e = (np.asarray(meas, float) - np.asarray(pred, float)).ravel()
    n = e.size
    ybar = float(np.mean(meas))
    dof = max(n - int(p), 1)
    sse = float(e @ e)
    cv = math.sqrt(sse / dof) / ybar if ybar != 0 else math.inf
    nmbe = float(e.sum()) / (dof * ybar) if ybar != 0 else math.inf
    return {"rmse": math.sqrt(sse / n), "cv_rmse": cv, "nmbe": nmbe}


# ---------------------------------------------------------------------------------------
# the calibration
# ---------------------------------------------------------------------------------------
def calibrate(bundle: Bundle | str | os.PathLike, log: MeasurementLog | str | os.PathLike,
              out_dir: str | os.PathLike | None = None, *, units: str = "normalized",
              missing: str = "error", candidates: list[str] | tuple[str, ...] = E.LIBRARY,
              n_blocks: int = 9, holdout_every: int = 3, bic_threshold: float = 10.0,
              z_threshold: float = 3.0, max_effects: int = 6, excess_threshold: float = 1.25,
              structure_threshold: float = 0.05, plots: bool = True) -> CalibrationResult:
    """Fit the effect library to ``log`` (see module docstring); write DIR when given.

    Neither the bundle nor the log is modified.
    """
    b = bundle if isinstance(bundle, Bundle) else load_bundle(bundle)
    if out_dir is not None:
        _check_out(Path(out_dir), b)
    lg = log if isinstance(log, MeasurementLog) else read_log(log, b, units=units, missing=missing)
    if lg.U.shape[1] != 3 * b.n_fixtures or lg.Y.shape[1] != 3 * b.n_sensors:
        raise CalibrationError("the log's columns do not match the bundle's fixtures/sensors; "
                               "read it with read_log(path, bundle)")
    candidates = list(candidates)
    for c in candidates:
        E.get(c)
    notes = []
    if b.C_by_angle is None and "angular_response" in candidates:
        candidates.remove("angular_response")
        notes.append("angular_response not tried: the bundle has no angle-resolved transport "
                     "(C_by_angle)")
    ctx = E.Context.from_bundle(b, float(lg.t[0]), float(lg.t[-1]))
    used = block_count(lg.n_rows, n_blocks)
    if used != n_blocks:
        notes.append(f"{n_blocks} time blocks asked for, {used} used: blocks need at least 4 of the "
                     f"log's {lg.n_rows} rows, and there are at least 2")
    train, test = split_blocks(lg.n_rows, n_blocks, holdout_every)
    data = FitData(lg.t, lg.U, lg.Y, lg.observed, train, test)
    fitter = Fitter(ctx, data)

    sel = select_effects(fitter, candidates, bic_threshold=bic_threshold, z_threshold=z_threshold,
                         max_effects=max_effects)
    lib = {n: p for n, p in sel.specs.items() if n not in PROBES}
    effects = [{"name": n, "params": p} for n, p in lib.items()]
    p_after = fitter.n_params(lib)

    pred0 = fitter.predict({})[:, fitter.cols]
    pred1 = fitter.predict(lib)[:, fitter.cols]
    Yt = fitter.Yobs[test]
    m0, m1 = metrics(Yt, pred0[test], 0), metrics(Yt, pred1[test], p_after)

    diag0 = D.diagnose(fitter, {})
    diag1 = D.diagnose(fitter, lib)
    tests = D.structure_tests(fitter, lib)
    # probes are chosen on the training rows; to describe one, locate it on all rows
    located = [{"name": pr["name"],
                "params": PROBES[pr["name"]].screen(fitter, lib, rows=np.ones(lg.n_rows, bool))[pr["name"]]}
               if pr["name"] == "step_change" else pr for pr in sel.probes]
    unexplained, detail, decision = _decide(located, diag1, tests, m1["rmse"], ctx,
                                            excess_threshold, structure_threshold)
    report = {"effects": effects, "rmse_before": m0["rmse"], "rmse_after": m1["rmse"],
              "cv_rmse_before": m0["cv_rmse"], "cv_rmse_after": m1["cv_rmse"],
              "nmbe_before": m0["nmbe"], "nmbe_after": m1["nmbe"],
              "unexplained": bool(unexplained), "unexplained_detail": detail}
    assert tuple(report) == REPORT_KEYS
    cal = calibrated_bundle(b, effects, log_path=lg.path, report=report)
    diagnostics = {
        "bundle": str(b.path) if b.path else None, "log": str(lg.path) if lg.path else None,
        "rows": lg.n_rows, "units": lg.units, "dropped_rows": lg.dropped_rows,
        "observed_sensors": sorted({ctx.sensor_ids[c // 3] for c in fitter.cols}),
        "extra_columns": {k: _summ(v) for k, v in lg.extra.items()},
        "split": {"n_blocks": used, "holdout_every": holdout_every,
                  "train_rows": int(train.sum()), "test_rows": int(test.sum()),
                  "test_spans_s": [[float(lg.t[a]), float(lg.t[b_ - 1])]
                                   for a, b_ in D.segments(test)]},
        "candidates": candidates, "notes": notes, "n_params_after": p_after,
        "selection": sel.log, "probes": sel.probes, "probes_located": located,
        "decision": decision,
        "structure_tests": tests, "before": diag0, "after": diag1,
        "thresholds": {"bic": bic_threshold, "z": z_threshold, "excess": excess_threshold,
                       "structure": structure_threshold}}
    diagnostics = json.loads(json.dumps(diagnostics, default=_json_default))
    model = SensorModel(ctx, effects, checked=True)
    res = CalibrationResult(effects=effects, report=report, diagnostics=diagnostics, selection=sel,
                            model=model, calibrated_bundle=cal, extra_columns=list(lg.extra))
    if out_dir is not None:
        res.out_dir = write_outputs(res, out_dir, lg, b, plots=plots)
    return res


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def _summ(values: list[str]) -> dict[str, Any]:
    uniq = sorted(set(values))
    return {"distinct": len(uniq), "examples": uniq[:8]}


def _fmt_sensors(amp: np.ndarray, ids: list[str], top: int = 4) -> str:
    mag = np.abs(amp).sum(axis=1)
    order = np.argsort(-mag)[:top]
    return ", ".join(f"{ids[i]} ({'+' if amp[i].sum() >= 0 else '-'}{mag[i] / 3:.3g})" for i in order)


def _decide(probes: list[dict], diag1: dict, tests: dict, rmse_after: float, ctx: E.Context,
            excess_threshold: float, structure_threshold: float) -> tuple[bool, str, dict]:
    """Is structured residual left that the library does not explain? Describe it.

    ``probes``: the probes the selection kept, located on all rows."""
    reasons = []
    nf = diag1.get("noise_floor")
    ratio = rmse_after / nf if nf else None
    for pr in probes:
        if pr["name"] == "step_change":
            amp = np.asarray(pr["params"]["amplitude"], float)
            reasons.append(
                f"a step change at t = {pr['params']['t_c']:.4g} s that no library effect "
                f"explains: readings shift from then on, most in {_fmt_sensors(amp, ctx.sensor_ids)} "
                "(mean over r, g, b) -- like a light source switching on or off during the log "
                "(a light leak, a door, an unlogged lamp)")
        if pr["name"] == "level_nonlinearity":
            xk = np.asarray(pr["params"]["knots"], float)
            vk = np.asarray(pr["params"]["values"], float)
            worst = int(np.argmax(np.abs(vk).max(axis=1)))
            i = int(np.argmax(np.abs(vk[worst])))
            reasons.append(
                "a nonlinearity of the readings with their own level that no library effect "
                f"explains (largest in channel {'rgb'[worst]}: {vk[worst, i]:+.3g} at a predicted "
                f"reading of {xk[worst, i]:.3g}; curve per channel in diagnostics.json "
                "'probes') -- like a nonlinear sensor or ADC response")
    structured = {k: v for k, v in tests.items()
                  if v["explained"] >= structure_threshold and v["z"] > 4.0}
    if not probes:
        if "step" in structured:
            reasons.append(f"a step-like change near t = {tests['step']['t_c']:.4g} s "
                           f"(explains {100 * tests['step']['explained']:.0f}% of the held-out residual)")
        if "time_trend" in structured:
            reasons.append(f"a slow drift over time (a smooth trend explains "
                           f"{100 * tests['time_trend']['explained']:.0f}% of the held-out residual)")
        if "inputs" in structured:
            reasons.append(f"a dependence on the commands that the library does not capture (a linear "
                           f"model in current and previous commands explains "
                           f"{100 * tests['inputs']['explained']:.0f}%: a transport or colour error of "
                           "another form)")
        if "level" in structured:
            reasons.append(f"a nonlinearity in the reading level (a cubic in the predicted reading "
                           f"explains {100 * tests['level']['explained']:.0f}%)")
        if ratio is not None and ratio > excess_threshold and not reasons:
            reasons.append("residual above the noise floor without a simple generic shape")
    excess = ratio is not None and ratio > excess_threshold
    unexplained = bool(probes) or bool(structured) or excess
    w = diag1["whiteness"]
    stat = (f"held-out residual RMS {rmse_after:.4g}"
            + (f" = {ratio:.2f} x the noise floor {nf:.3g} (from repeated commands)" if nf else "")
            + f"; lag-1 autocorrelation {w['lag1_mean']:.2f}, Ljung-Box p (median over channels) "
              f"{w['ljung_box_p_median']:.2g}")
    if unexplained:
        detail = "Structured residual not explained by the effect library: " + "; ".join(reasons) + \
                 f". ({stat}.)"
    else:
        detail = f"None: the residual is consistent with sensor noise ({stat}; no generic " \
                 "structure model predicts the held-out residual)."
    decision = {"noise_floor": nf, "rmse_over_noise_floor": ratio,
                "probes_selected": [p["name"] for p in probes],
                "structured_tests": sorted(structured), "excess": bool(excess)}
    return unexplained, detail, decision


# ---------------------------------------------------------------------------------------
# calibrated bundle and the plant that replays it
# ---------------------------------------------------------------------------------------
def _reading_stage(Z: np.ndarray, effects: list[dict], ctx: E.Context) -> np.ndarray:
    """Apply crosstalk then gain (the linear reading-path effects) to rows of Z (., 3M)."""
    by = {e["name"]: e["params"] for e in effects}
    for name in ("crosstalk", "gain"):
        if name in by:
            Z = E.EFFECTS[name].forward(Z, by[name], None, ctx)
    return Z


def _rebase_paths(extra: dict, src: Path | None, dest: Path) -> dict:
    """Point the manifest's file references (blend, views) back at the source bundle."""
    if src is None:
        return extra

    def fix(v):
        if isinstance(v, str) and v and not os.path.isabs(v) and (src / v).exists():
            return os.path.relpath(src / v, dest)
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v

    out = dict(extra)
    for key in ("blend", "views"):
        if key in out:
            out[key] = fix(out[key])
    return out


def calibrated_bundle(bundle: Bundle, effects: list[dict], *, log_path=None,
                      report: dict | None = None) -> Bundle:
    """A copy of ``bundle`` carrying ``effects`` (input untouched).

    ``C`` becomes the calibrated reading ``G (I (x) X) C_s`` when the result stays
    non-negative (angular_response, crosstalk, gain baked in; listed under
    ``calibration.baked_into_C``); ``D`` likewise (through ``D_by_angle`` when present).
    All effects are recorded in ``fixture_effects`` / ``sensor_effects`` (order added).
    """
    ctx = E.Context.from_bundle(bundle)
    b = copy.deepcopy(bundle)
    names = [e["name"] for e in effects]
    model = SensorModel(ctx, effects, checked=True)
    C_s = model.transport()
    C_eff = _reading_stage(C_s.T.copy(), effects, ctx).T
    baked: list[str] = []
    note = ""
    linear = [n for n in names if n in LINEAR_BAKEABLE]
    D_new = b.D
    if linear:
        if "angular_response" in names:
            s_b = E.EFFECTS["angular_response"].weights(model.params["angular_response"], ctx)
            D_s = _ang.daylight(bundle, s_b)
            if D_s is None:
                D_s = b.D
                if b.n_times:
                    note = ("daylight D kept as baked (the bundle has no D_by_angle for the "
                            "angular response); ")
        else:
            D_s = b.D
        D_eff = _reading_stage(D_s.copy(), effects, ctx) if D_s.size else D_s
        if np.all(C_eff >= 0) and np.all(D_eff >= 0):
            b.C, D_new, baked = C_eff, D_eff, linear
        else:
            note += ("linear effects not baked into C (the calibrated transport would have "
                     "negative entries); plant_from_bundle applies them; ")
    b.D = D_new
    b.extra = dict(b.extra)
    b.extra["fixture_effects"] = [e for e in effects if E.EFFECTS[e["name"]].side == "fixture"]
    b.extra["sensor_effects"] = [e for e in effects if E.EFFECTS[e["name"]].side == "sensor"]
    b.extra["calibration"] = {
        "source_bundle": str(bundle.path) if bundle.path else None,
        "log": str(log_path) if log_path else None,
        "effects_order": names, "baked_into_C": baked,
        "note": note + "C/D are in the source bundle's normalised units (not renormalised, so "
                "readings compare with the log). Use lightloop.sensor_models.plant_from_bundle "
                "for a Plant with every effect.",
        "report": {k: v for k, v in (report or {}).items() if k != "effects"}}
    for s in b.sensors:
        s.model = "calibrated" if effects else s.model
    b.path = None
    return b


# ---------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------
#: the files calibrate writes into --out beside its bundle/ (claimed by _check_out)
CALIBRATE_FILES = ("residuals_before.png", "residuals_after.png", "report.json",
                   "diagnostics.json", "report.md")


def _check_out(out: Path, src: Bundle):
    """Refuse an ``--out`` whose writes would touch the input bundle: the bundle itself, a
    folder inside it, or the folder whose ``bundle/`` the input is (a re-calibration of an
    earlier result into that result's folder would replace its own input); then claim the
    output files and OUT/bundle (bundle.outputs: none of them a user's file or folder)."""
    if src.path is not None:
        o, s = Path(out).resolve(), Path(src.path).resolve()
        ob = o / "bundle"
        if o == s or s in o.parents or ob == s or ob in s.parents:
            raise CalibrationError(f"--out {out} would write into the input bundle {src.path} "
                                   "(it writes OUT/bundle and reports there); choose a directory "
                                   "outside it (inputs are never modified)")
    return claim_files(out, CALIBRATE_FILES, command="calibrate", force_flag=None, bundles=["bundle"])


def write_outputs(res: CalibrationResult, out_dir, lg: MeasurementLog, src: Bundle, *,
                  plots: bool = True) -> Path:
    """Write ``bundle/``, the reports and the residual plots into ``out_dir``.

    Every file is made in memory first and every target checked; then the calibrated bundle
    is swapped in and the other files are written as one set (``atomic_write_files``), so a
    failure leaves the previous run's outputs whole rather than half replaced."""
    out = Path(out_dir)
    claim = _check_out(out, src)
    out.mkdir(parents=True, exist_ok=True)
    bdir = out / "bundle"
    files: dict[str, bytes | str] = {}
    figs = {}
    if plots:
        spans = res.diagnostics["split"]["test_spans_s"]
        files["residuals_before.png"] = D.plot_png(
            res.diagnostics["before"], title="Residual before calibration (ideal sensor model)",
            test_spans=spans)
        files["residuals_after.png"] = D.plot_png(
            res.diagnostics["after"], title="Residual after calibration", test_spans=spans)
        figs = {"before": "residuals_before.png", "after": "residuals_after.png"}
    files["report.json"] = json.dumps(res.report, indent=1) + "\n"
    files["diagnostics.json"] = json.dumps(res.diagnostics, indent=1) + "\n"
    files["report.md"] = report_markdown(res, figs, src)
    for name in files:
        if (out / name).is_dir():
            raise CalibrationError(f"--out {out}: {out / name} is a directory where the output "
                                   "file goes; move or remove it (nothing was written)")
    cal = copy.deepcopy(res.calibrated_bundle)
    cal.extra = _rebase_paths(cal.extra, Path(src.path) if src.path else None, bdir)
    lm = Path(src.path) / "lightmaps" if src.path else None
    save_bundle(cal, bdir, lightmaps_from=lm if lm is not None and lm.is_dir() else None)
    res.calibrated_bundle.path = bdir
    atomic_write_files(out, files)
    claim.record()
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def report_markdown(res: CalibrationResult, figs: dict[str, str], src: Bundle) -> str:
    r, d = res.report, res.diagnostics
    lpu = float(src.lux_per_unit)
    L = [f"# Calibration report: {src.room}", ""]
    L += [f"- bundle: `{d['bundle']}`", f"- log: `{d['log']}` ({d['rows']} rows, units "
          f"{d['units']}; readings below in the bundle's normalised units, x {lpu:.4g} for lux)",
          f"- observed sensors: {', '.join(d['observed_sensors'])}",
          f"- split: {d['split']['train_rows']} training rows, {d['split']['test_rows']} "
          f"held-out rows in time blocks {d['split']['test_spans_s']} s"]
    if d["extra_columns"]:
        L.append("- other columns kept, not used: " + ", ".join(
            f"`{k}` ({v['distinct']} distinct values, e.g. {', '.join(map(str, v['examples'][:4]))})"
            for k, v in d["extra_columns"].items()))
    if d["dropped_rows"]:
        L.append(f"- rows dropped for missing readings (file lines): {d['dropped_rows']}")
    for n in d["notes"]:
        L.append(f"- note: {n}")
    L += ["", "## Result", ""]
    if r["effects"]:
        L.append("Effects found, in the order added:")
        L.append("")
        for i, e in enumerate(r["effects"], 1):
            L.append(f"{i}. `{e['name']}`: {_short_params(e)}")
    else:
        L.append("No effect from the library is supported by the data.")
    L += ["", "| held-out metric | before | after |", "|---|---|---|",
          f"| RMSE (normalised) | {r['rmse_before']:.5g} | {r['rmse_after']:.5g} |",
          f"| RMSE (lux) | {r['rmse_before'] * lpu:.4g} | {r['rmse_after'] * lpu:.4g} |",
          f"| CV(RMSE) | {_pct(r['cv_rmse_before'])} | {_pct(r['cv_rmse_after'])} |",
          f"| NMBE | {_pct(r['nmbe_before'])} | {_pct(r['nmbe_after'])} |", ""]
    nf = d["decision"]["noise_floor"]
    if nf:
        L.append(f"Noise floor estimated from repeated commands: {nf:.4g} "
                 f"(after/noise = {d['decision']['rmse_over_noise_floor']:.2f}).")
        L.append("")
    L += ["## Unexplained structure", "", f"**unexplained = {str(r['unexplained']).lower()}**",
          "", r["unexplained_detail"], ""]
    L += ["Generic structure tests on the final residual (fraction of held-out squared error a "
          "library-free model fitted on the training blocks explains; z > 4 and >= "
          f"{100 * d['thresholds']['structure']:.0f}% count as structure):", "",
          "| test | explained | z |", "|---|---|---|"]
    for k, v in d["structure_tests"].items():
        L.append(f"| {k} | {100 * v['explained']:.1f}% | {v['z']:.2f} |")
    L += ["", "## Effect selection", "",
          f"Greedy: every round each candidate is fitted on the training blocks, the best "
          f"3 are refitted jointly with what is already chosen, and one is kept only if the "
          f"training BIC falls by more than {d['thresholds']['bic']:g} and the held-out error "
          f"falls with z > {d['thresholds']['z']:g}; the lowest training BIC wins, and earlier "
          "terms it made redundant are dropped. `step_change` and `level_nonlinearity` are "
          "probes for structure outside the library; they are never reported as effects.", ""]
    for ent in d["selection"]:
        L.append(f"- round {ent['round']} (held-out RMSE {ent['rmse_test']:.4g}): chosen "
                 f"**{ent['chosen'] or 'none'}**; refitted: " + "; ".join(
                     f"{p['name']} (RMSE {p['rmse_test']:.4g}, dBIC {p['delta_bic_train']:.1f}, "
                     f"z {p['heldout_z']:.1f})" for p in ent.get("polished", [])))
    for tag, label in (("before", "before calibration"), ("after", "after calibration")):
        dg = d[tag]
        L += ["", f"## Residual diagnosis {label}", ""]
        if tag in figs:
            L += [f"![residuals {label}]({figs[tag]})", ""]
        L.append(f"Held-out RMSE {dg['rmse_test']:.5g}; lag-1 autocorrelation "
                 f"{dg['whiteness']['lag1_mean']:.3f}; Ljung-Box p median "
                 f"{dg['whiteness']['ljung_box_p_median']:.3g}; residual correlation r/g/b "
                 f"{np.round(dg['cross_channel']['residual_correlation'], 2).tolist()}.")
        worst = sorted(((v.get(k, {}).get('rmse', 0), s, k) for s, v in dg["per_sensor"].items()
                        for k in "rgb"), reverse=True)[:3]
        L.append("Worst sensor channels (held-out RMSE): " +
                 ", ".join(f"{s}.{k} {x:.4g}" for x, s, k in worst) + ".")
    L += ["", "## Calibrated bundle", "",
          "`bundle/` is the input bundle with the fitted effects in its manifest "
          "(`fixture_effects`, `sensor_effects`, `calibration`); "
          f"baked into C: {res.calibrated_bundle.extra['calibration']['baked_into_C'] or 'nothing'}. "
          "Use it as the plant: `lightloop.sensor_models.plant_from_bundle(load_bundle(DIR/bundle))`.",
          ""]
    return "\n".join(L)


def _short_params(e: dict) -> str:
    p = e["params"]
    if e["name"] in ("gain", "offset"):
        a = np.asarray(p[e["name"]])
        return f"{e['name']} per sensor/channel, range {a.min():.4g} .. {a.max():.4g}"
    if e["name"] == "ambient":
        c = np.asarray(p["coefficients"])
        return f"mean level {c[:, :, 0].mean():.4g}, drift (linear) {np.abs(c[:, :, 1]).mean():.3g}"
    if e["name"] == "crosstalk":
        return "X = " + str(np.round(np.asarray(p["matrix"]), 4).tolist())
    return ", ".join(f"{k} = {np.round(v, 4).tolist() if isinstance(v, list) else (round(v, 4) if isinstance(v, float) else v)}"
                     for k, v in p.items())

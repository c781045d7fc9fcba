"""`lightloop calibrate`: explain a measurement log with the effect library, honestly.

:class:`Calibrator` is an estimator in the scikit-learn manner: its constructor only stores
the options (checked declaratively when ``fit`` runs), ``fit(bundle, log)`` sets the
results as attributes with a trailing underscore (``effects_``, ``report_``, ``bundle_``,
...), ``predict(U, t)`` gives the readings of the model it writes and ``write(out_dir)``
writes the outputs (:mod:`.outputs`). Steps (docs/calibration.md):

1. predict the log with the bundle as is (ideal sensors); split train / held-out in
   contiguous time blocks (:func:`.fitting.split_blocks`);
2. search the library (:func:`.fitting.select_effects`), with probes for structure
   outside it;
3. **refit and verify**: refit the chosen library effects without the probes, judge each
   (:mod:`.trust`: held-out contribution, uncertainty, practical size, bounds, consistency),
   keep the confirmed ones and refit them; the calibrated bundle is written only if that
   model predicts the held-out rows no worse than the input bundle -- and the report
   describes exactly the model written;
4. the noise floor (:mod:`.noise`) and the verdict: is structured residual left, and
   where (:mod:`.findings`)?
5. the calibrated bundle: the input bundle with the written effects in its manifest
   (``fixture_effects``, ``sensor_effects``, ``calibration``, with a wiring map) and the
   linear ones baked into ``C``/``D``.

Metrics (held-out readings only; n readings, p fitted parameters, ybar = mean measured):
``rmse = sqrt(sum e^2 / n)``; ASHRAE Guideline 14 ``cv_rmse = sqrt(sum e^2 / (n - p)) / ybar``
and ``nmbe = sum e / ((n - p) ybar)`` with ``e = measured - predicted``, as fractions (x100
for percent).
"""

from __future__ import annotations

import copy
import json
import math
import numbers
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bundle import Bundle, UserError, load_bundle
from . import angular as _ang
from . import diagnosis as D
from . import findings as F
from . import noise as NZ
from . import registry
from . import trust
from .base import Context, EffectError
from .faults import wiring_map
from .fitting import PROBES, FitData, Fitter, block_count, select_effects, split_blocks
from .logs import MeasurementLog, check_values, read_log
from .model import SensorModel, SensorPlant
from .plant import plant_from_bundle

#: the report.json keys of the first release, in order (other tools read them); new keys follow
REPORT_KEYS = ("effects", "rmse_before", "rmse_after", "cv_rmse_before", "cv_rmse_after",
               "nmbe_before", "nmbe_after", "unexplained", "unexplained_detail")


class CalibrationError(UserError, ValueError):
    """The log cannot be calibrated against this bundle (message says why and what to do)."""


# ---------------------------------------------------------------------------------------
# metrics (ASHRAE Guideline 14)
# ---------------------------------------------------------------------------------------
def metrics(meas: np.ndarray, pred: np.ndarray, p: int) -> dict[str, float | None]:
    """rmse, cv_rmse, nmbe over all entries (see module docstring for the formulas); the
    ratios are None (JSON null) when the mean reading is zero."""
    e = (np.asarray(meas, float) - np.asarray(pred, float)).ravel()
    n = e.size
    ybar = float(np.mean(meas))
    dof = max(n - int(p), 1)
    sse = float(e @ e)
    cv = math.sqrt(sse / dof) / ybar if ybar != 0 else None
    nmbe = float(e.sum()) / (dof * ybar) if ybar != 0 else None
    return {"rmse": math.sqrt(sse / n), "cv_rmse": cv, "nmbe": nmbe}


# ---------------------------------------------------------------------------------------
# declarative parameter checks (in the manner of scikit-learn's _param_validation)
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Interval:
    kind: type
    lo: float | None
    hi: float | None
    closed: str = "both"   # which ends are included: both | left | right | neither

    def ok(self, v) -> bool:
        kind = numbers.Real if self.kind is float else numbers.Integral
        if isinstance(v, bool) or not isinstance(v, kind):
            return False
        if not math.isfinite(float(v)):
            return False
        lo_ok = self.lo is None or (v >= self.lo if self.closed in ("both", "left") else v > self.lo)
        hi_ok = self.hi is None or (v <= self.hi if self.closed in ("both", "right") else v < self.hi)
        return lo_ok and hi_ok

    def __str__(self) -> str:
        lb = "[" if self.closed in ("both", "left") else "("
        rb = "]" if self.closed in ("both", "right") else ")"
        return (f"{'an integer' if self.kind is int else 'a number'} in {lb}{self.lo if self.lo is not None else '-inf'}, "
                f"{self.hi if self.hi is not None else 'inf'}{rb}")


@dataclass(frozen=True)
class Options:
    values: tuple

    def ok(self, v) -> bool:
        return v in self.values

    def __str__(self) -> str:
        return "one of " + ", ".join(map(repr, self.values))


class _Names:
    """None (the whole library), a comma-separated string or a list of effect names."""

    def ok(self, v) -> bool:
        return v is None or isinstance(v, str) or (
            isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v))

    def __str__(self) -> str:
        return "None, 'name,name' or a list of effect names"


class _Callable:
    def ok(self, v) -> bool:
        return v is None or callable(v)

    def __str__(self) -> str:
        return "None or a function progress(stage, effect, elapsed_s)"


class _Bool:
    def ok(self, v) -> bool:
        return isinstance(v, bool)

    def __str__(self) -> str:
        return "True or False"


# ---------------------------------------------------------------------------------------
# the estimator
# ---------------------------------------------------------------------------------------
class Calibrator:
    """Fit the effect library to a measurement log (module docstring; docs/calibration.md).

    Parameters (checked when ``fit`` runs):

    effects: candidate effects (None: the whole registered library; a comma-separated
        string or a list of names). ``blocks``: time blocks of the train / held-out split;
        ``holdout_every``: block b is held out when b % holdout_every == 1.
    bic_threshold, z_threshold: admission of an effect (training BIC drop, held-out z).
    max_effects: most library effects in a model.
    excess_threshold: standardised held-out RMS above which the residual counts as above
        the noise floor. structure_threshold: share of the held-out residual a generic
        structure model must explain to count (with z > 4).
    units, missing: how a log file is read ("normalized" | "lux"; "error" | "drop").
    plots: residual figures in ``write``. progress: ``progress(stage, effect, elapsed_s)``.

    Attributes after ``fit``: ``effects_`` (the written effects, [{"name", "params"}]),
    ``report_`` (report.json), ``diagnostics_`` (diagnostics.json), ``bundle_`` (the
    calibrated Bundle, or None when nothing is written), ``model_`` (a SensorModel of the
    written effects on the input bundle's C), ``verdicts_`` (every effect judged),
    ``findings_`` (unexplained_findings), ``noise_floor_`` (a :class:`.noise.NoiseFloor`),
    ``selection_`` (the search's log), ``unexplained_`` (bool), ``input_bundle_``, ``log_``.
    """

    _parameter_constraints = {
        "effects": _Names(), "blocks": Interval(int, 2, None), "holdout_every": Interval(int, 2, None),
        "bic_threshold": Interval(float, 0, None), "z_threshold": Interval(float, 0, None),
        "max_effects": Interval(int, 1, None), "excess_threshold": Interval(float, 1, None),
        "structure_threshold": Interval(float, 0, 1, "neither"),
        "units": Options(("normalized", "lux")), "missing": Options(("error", "drop")),
        "plots": _Bool(), "progress": _Callable(),
    }

    def __init__(self, effects: str | list[str] | None = None, *, blocks: int = 9,
                 holdout_every: int = 3, bic_threshold: float = 10.0, z_threshold: float = 3.0,
                 max_effects: int = 6, excess_threshold: float = 1.25,
                 structure_threshold: float = 0.05, units: str = "normalized",
                 missing: str = "error", plots: bool = True,
                 progress: Callable[[str, str | None, float], None] | None = None):
        self.effects = effects
        self.blocks = blocks
        self.holdout_every = holdout_every
        self.bic_threshold = bic_threshold
        self.z_threshold = z_threshold
        self.max_effects = max_effects
        self.excess_threshold = excess_threshold
        self.structure_threshold = structure_threshold
        self.units = units
        self.missing = missing
        self.plots = plots
        self.progress = progress

    # -- scikit-learn conventions --
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self._parameter_constraints}

    def set_params(self, **params) -> "Calibrator":
        for k, v in params.items():
            if k not in self._parameter_constraints:
                raise CalibrationError(f"Calibrator has no parameter {k!r} (parameters: "
                                       f"{', '.join(self._parameter_constraints)})")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        defaults = Calibrator().get_params()
        changed = {k: v for k, v in self.get_params().items() if v != defaults[k]}
        return "Calibrator(" + ", ".join(f"{k}={v!r}" for k, v in changed.items()) + ")"

    def _validate_params(self) -> None:
        for k, rule in self._parameter_constraints.items():
            v = getattr(self, k)
            if not rule.ok(v):
                raise CalibrationError(f"Calibrator: parameter {k!r} = {v!r}: expected {rule}")

    def _candidates(self) -> list[str]:
        if self.effects is None:
            return list(registry.library())
        names = registry.parse_names(self.effects)
        if not names:
            raise EffectError(f"effects={self.effects!r} names no effect; list some (known: "
                              f"{', '.join(registry.library())}) or pass None for the whole library")
        return names

    def _say(self, stage: str, effect: str | None = None) -> None:
        if self.progress is not None:
            self.progress(stage, effect, time.perf_counter() - self._t0)

    # -- fit --
    def fit(self, bundle: Bundle | str | os.PathLike, log: MeasurementLog | str | os.PathLike) -> "Calibrator":
        """Calibrate ``bundle`` against ``log`` (neither is modified); returns self."""
        self._t0 = time.perf_counter()
        self._validate_params()
        candidates = self._candidates()
        b = bundle if isinstance(bundle, Bundle) else load_bundle(bundle)
        self._say("reading log")
        lg = log if isinstance(log, MeasurementLog) else read_log(log, b, units=self.units,
                                                                   missing=self.missing)
        if lg.U.shape[1] != 3 * b.n_fixtures or lg.Y.shape[1] != 3 * b.n_sensors:
            raise CalibrationError("the log's columns do not match the bundle's fixtures/sensors; "
                                   "read it with read_log(path, bundle)")
        check_values(lg)
        notes = []
        if b.C_by_angle is None and "angular_response" in candidates:
            candidates.remove("angular_response")
            notes.append("angular_response not tried: the bundle has no angle-resolved transport "
                         "(C_by_angle)")
        dt = float(np.median(np.diff(lg.t))) if lg.n_rows > 1 else 1.0
        ctx = Context.from_bundle(b, float(lg.t[0]), float(lg.t[-1]), dt)
        used = block_count(lg.n_rows, self.blocks)
        if used != self.blocks:
            notes.append(f"{self.blocks} time blocks asked for, {used} used: blocks need at least "
                         f"4 of the log's {lg.n_rows} rows, and there are at least 2")
        train, test = split_blocks(lg.n_rows, self.blocks, self.holdout_every)
        fitter = Fitter(ctx, FitData(lg.t, lg.U, lg.Y, lg.observed, train, test))
        Yobs = fitter.Yobs

        # quantisation: found from the readings, not fitted
        searched = [c for c in candidates if not registry.effect(c).noise_like]
        lat = NZ.lattice(Yobs)

        # 2. the search
        sel = select_effects(fitter, searched, bic_threshold=self.bic_threshold,
                             z_threshold=self.z_threshold, max_effects=self.max_effects,
                             progress=self.progress and (lambda st, ef, el: self._say(st, ef)))
        # 3. refit without the probes, judge each effect, keep the confirmed, verify
        lib = {n: p for n, p in sel.specs.items() if n not in PROBES}
        judged_by: dict[str, dict] = {}
        fitter.mask = self._probe_mask(fitter, sel)
        written, info = self._refit(fitter, lib)
        floor = self._floor(fitter, written, lg)
        min_size = trust.min_practical_size(floor.sigma, Yobs)
        for _ in range(4):  # parts of multi-part effects too small to matter
            written2, dropped = trust.prune_parts(fitter, written, min_size)
            if not dropped:
                break
            notes += [f"part dropped: {d}" for d in dropped]
            written, info = self._refit(fitter, written2)
        for rnd in range(3):
            if not written:
                break
            fitter.mask = None  # judged on every reading
            judged = trust.assess(fitter, written, info=info, z_threshold=self.z_threshold,
                                  min_size=min_size, probes={p["name"]: p["params"] for p in sel.probes},
                                  noise_sigma=floor.sigma, progress=lambda st, ef: self._say(st, ef))
            judged_by.update({j["name"]: j for j in judged})
            keep = [j["name"] for j in judged if j["verdict"] == "confirmed"]
            if len(keep) == len(judged):
                break
            fitter.mask = self._probe_mask(fitter, sel)
            written, info = self._refit(fitter, {n: written[n] for n in keep})
        fitter.mask = None
        verdicts = list(judged_by.values())
        # verify against the input bundle on the held-out rows
        R0 = fitter.residual({}, "test")
        R1 = fitter.residual(written, "test")
        rmse0 = float(np.sqrt(np.mean(R0 ** 2)))
        rmse1 = float(np.sqrt(np.mean(R1 ** 2)))
        bundle_reason = None
        fitted_not_written = None
        if written and rmse1 > rmse0:
            fitted_not_written = {"effects": [{"name": n, "params": p} for n, p in written.items()],
                                  "rmse_after": rmse1}
            bundle_reason = (f"the fitted model ({', '.join(written)}) predicts the held-out rows "
                             f"worse (RMSE {rmse1:.4g}) than the input bundle ({rmse0:.4g})")
            for v in verdicts:
                if v["name"] in written:
                    v["verdict"] = "rejected"
                    v["reason"] = (v.get("reason") + "; " if v.get("reason") else "") + \
                        "the model with it predicts the held-out rows worse than the input bundle"
            written = {}
        # the ADC step, when it matters next to the noise
        floor = self._floor(fitter, written, lg)
        quant = None
        if lat and "quantization" in candidates:
            q, o = lat
            noise_sd = floor.sigma or 0.0
            if q / math.sqrt(12.0) >= 0.1 * noise_sd or not floor.known:
                quant = {"step": q, "origin": o}
                verdicts.append({"name": "quantization", "verdict": "confirmed",
                                 "heldout_contribution": None, "size": {"step": q},
                                 "uncertainty": {}, "at_bound": [], "consistency": None,
                                 "reason": "", "evidence": "every reading is on the lattice"})
        # 4. verdict on what the written model leaves: the probes the search kept (refitted
        # on top of it, a step located on all rows), then generic tests on what is left
        self._say("diagnosing")
        P_all = fitter.predict(written)[:, fitter.cols]
        R_all = Yobs - P_all
        ratio = NZ.standardised_rms(R_all[test], P_all[test], floor)
        located = []
        if sel.probes:  # the probes the search kept, refitted on top of the written model
            with_probes = {**written, **{pr["name"]: pr["params"] for pr in sel.probes}}
            with_probes = fitter.fit(with_probes, [pr["name"] for pr in sel.probes])
            for _ in range(4):  # a probe's parts too small to matter (a second window)
                with_probes, dropped = trust.prune_parts(fitter, with_probes, min_size)
                if not dropped:
                    break
            sse_w = float((R_all[test] ** 2).sum())
            for pr in sel.probes:
                alone = {**written, pr["name"]: with_probes[pr["name"]]}
                share = 1.0 - float((fitter.residual(alone, "test") ** 2).sum()) / max(sse_w, 1e-300)
                params = with_probes[pr["name"]]
                if pr["name"] == "step_change":
                    params = PROBES["step_change"].screen(fitter, written, rows="all")["step_change"]
                located.append({"name": pr["name"], "params": params, "share": share})
        tests, sequence = D.explain_sequence(fitter, written, threshold=self.structure_threshold,
                                             z_min=F.Z_STRUCTURE, min_size=min_size)
        excess = None
        rmse_w = float(np.sqrt(np.mean(R_all[test] ** 2)))
        if ratio is not None and ratio > self.excess_threshold and rmse_w >= min_size:
            per = (R_all[test] ** 2).mean(0) / np.maximum(floor.sd(P_all[test]) ** 2, 1e-300).mean(0)
            excess = {"ratio": ratio, "per_channel": (per - 1.0).tolist()}
        found = F.locate(fitter, located, sequence, ctx, excess=excess,
                         untried=frozenset(registry.library()) - set(candidates))
        unexplained = bool(found)
        detail = self._detail(found, written, floor, ratio, rmse1 if written else rmse0, bundle_reason,
                              min_size)

        effects = [{"name": n, "params": p} for n, p in written.items()]
        if quant is not None:
            effects.append({"name": "quantization", "params": quant})
        p_after = fitter.n_params(written)
        m0 = metrics(Yobs[test], fitter.predict({}, "test")[:, fitter.cols], 0)
        m1 = metrics(Yobs[test], P_all[test], p_after)
        by = {v["name"]: v for v in verdicts}
        entries = []
        for e in effects:
            v = by.get(e["name"], {})
            entries.append({**e, "verdict": "confirmed",
                            "describe": registry.effect(e["name"]).describe(e["params"], ctx),
                            "heldout_contribution": v.get("heldout_contribution"),
                            "uncertainty": _summ_unc(v.get("uncertainty") or {}),
                            "size": v.get("size"), "at_bound": v.get("at_bound", [])})
        not_written = [{"name": v["name"], "verdict": v["verdict"], "reason": v["reason"],
                        "params": (sel.specs.get(v["name"]) or lib.get(v["name"])),
                        "heldout_contribution": v.get("heldout_contribution"),
                        "size": v.get("size"), "at_bound": v.get("at_bound", [])}
                       for v in verdicts if v["name"] not in {e["name"] for e in effects}]
        run_id = uuid.uuid4().hex[:12]
        wiring = wiring_map(effects)
        report = {"effects": entries, "rmse_before": m0["rmse"], "rmse_after": m1["rmse"],
                  "cv_rmse_before": m0["cv_rmse"], "cv_rmse_after": m1["cv_rmse"],
                  "nmbe_before": m0["nmbe"], "nmbe_after": m1["nmbe"],
                  "unexplained": unexplained, "unexplained_detail": detail,
                  "unexplained_findings": found,
                  "effects_not_written": not_written,
                  "noise_floor": {**floor.to_json(), "rmse_over_noise_floor": ratio},
                  "min_practical_size": min_size,
                  "bundle_written": not bundle_reason,
                  "bundle_not_written_reason": bundle_reason,
                  "wiring": {**wiring, "pairs": _pairs(effects)},
                  "run_id": run_id}
        assert tuple(report)[:len(REPORT_KEYS)] == REPORT_KEYS
        report = _finite_json(report)
        cal = None if bundle_reason else calibrated_bundle(b, effects, log_path=lg.path, report=report)
        diagnostics = {
            "bundle": str(b.path) if b.path else None, "log": str(lg.path) if lg.path else None,
            "rows": lg.n_rows, "units": lg.units, "dropped_rows": lg.dropped_rows,
            "observed_sensors": sorted({ctx.sensor_ids[c // 3] for c in fitter.cols}),
            "extra_columns": {k: _summ(v) for k, v in lg.extra.items()},
            "split": {"n_blocks": used, "holdout_every": self.holdout_every,
                      "train_rows": int(train.sum()), "test_rows": int(test.sum()),
                      "test_spans_s": [[float(lg.t[a]), float(lg.t[b_ - 1])]
                                       for a, b_ in D.segments(test)]},
            "candidates": candidates, "notes": notes, "n_params_after": p_after,
            "selection": sel.log, "selected": list(sel.specs), "probes": sel.probes,
            "probes_located": located, "verdicts": verdicts,
            "fitted_not_written": fitted_not_written,
            "decision": {"noise_floor": floor.sigma, "noise_floor_method": floor.method,
                         "rmse_over_noise_floor": ratio,
                         "probes_selected": [p["name"] for p in sel.probes],
                         "findings": [f["kind"] for f in found], "excess": excess is not None},
            "structure_tests": tests, "before": D.diagnose(fitter, {}, noise_floor=floor.sigma),
            "after": D.diagnose(fitter, written, noise_floor=floor.sigma),
            "thresholds": {"bic": self.bic_threshold, "z": self.z_threshold,
                           "excess": self.excess_threshold, "structure": self.structure_threshold},
            "run_id": run_id, "seconds": round(time.perf_counter() - self._t0, 3)}
        self.diagnostics_ = _finite_json(json.loads(json.dumps(diagnostics, default=_json_default)))
        self.effects_ = effects
        self.report_ = report
        self.bundle_ = cal
        self.model_ = SensorModel(ctx, effects, checked=True)
        self.verdicts_ = verdicts
        self.findings_ = report["unexplained_findings"]
        self.noise_floor_ = floor
        self.selection_ = sel
        self.unexplained_ = unexplained
        self.input_bundle_ = b
        self.log_ = lg
        self.out_dir_ = None
        return self

    def _probe_mask(self, fitter: Fitter, sel) -> np.ndarray | None:
        """The readings the search's located probes say carry structure outside the
        library (a window's sensor inside the window, the channels a step moves after it),
        left out of the refit so that they do not bend the written effects; None without
        such probes. The written model is judged and reported on every reading."""
        loc = [pr for pr in sel.probes if hasattr(PROBES[pr["name"]], "affected")]
        if not loc:
            return None
        P = fitter.predict(sel.specs)[:, fitter.cols]
        sigma = NZ.estimate(fitter.Yobs - P, P, fitter.data.U, fitter.data.t, fitter.Yobs).sigma \
            or float(np.std(fitter.Yobs - P))
        bad = np.zeros(fitter.Yobs.shape, bool)
        for pr in loc:
            bad |= PROBES[pr["name"]].affected(pr["params"], fitter, sigma)
        if bad.mean() > 0.5:   # most of the log: nothing clean to fit on
            return None
        return ~bad

    def _refit(self, fitter: Fitter, specs: dict) -> tuple[dict, dict | None]:
        """Refit ``specs`` jointly; a time window's edges are located on all rows (an edge
        inside a held-out block can be seen nowhere else; they are the only thing the
        held-out rows are used for), then the factors refitted on the training rows."""
        if not specs:
            return {}, None
        self._say("refitting", ", ".join(specs))
        out = fitter.fit(specs, list(specs))
        for n in list(out):
            if hasattr(registry.effect(n), "relocate"):
                out = registry.effect(n).relocate(fitter, out, "all")
        out, info = fitter.fit(out, list(out), with_cov=True)
        return out, info

    def _floor(self, fitter: Fitter, specs: dict, lg: MeasurementLog) -> NZ.NoiseFloor:
        P = fitter.predict(specs)[:, fitter.cols]
        return NZ.estimate(fitter.Yobs - P, P, lg.U, lg.t, fitter.Yobs, held_out=fitter.data.test)

    def _detail(self, found, written, floor, ratio, rmse, bundle_reason, min_size) -> str:
        if floor.known:
            stat = (f"held-out residual RMS {rmse:.4g}; standardised {ratio:.2f} x the noise floor "
                    f"{floor.sigma:.3g} (estimated from {floor.method.replace('_', ' ')})")
        else:
            stat = (f"held-out residual RMS {rmse:.4g}; the noise floor could not be estimated "
                    f"({floor.notes[0] if floor.notes else 'too few samples'})")
        tail = f" No calibrated bundle written: {bundle_reason}." if bundle_reason else ""
        if found:
            return ("Structured residual not explained by the effect library: "
                    + F.summary_words(found) + f". ({stat}.)" + tail)
        if floor.known and ratio is not None and ratio > self.excess_threshold:
            return (f"None: what is left is above the sensor noise but below the practical size "
                    f"{min_size:.3g} of this log ({stat}; no structure of that size is "
                    "predictable on the held-out rows)." + tail)
        if floor.known:
            return (f"None: the residual is consistent with sensor noise ({stat}; no generic "
                    "structure model predicts the held-out residual)." + tail)
        return ("None: no generic structure model predicts the held-out residual, but whether "
                f"what is left is sensor noise is not known ({stat})." + tail)

    # -- use --
    def _check_fitted(self) -> None:
        if not hasattr(self, "report_"):
            raise CalibrationError("this Calibrator is not fitted yet; call fit(bundle, log) first")

    def predict(self, U: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
        """Expected readings (T, 3M) of the written model for commands ``U`` (T, 3N) at
        times ``t`` (seconds; default 0, dt, ... with the log's spacing)."""
        self._check_fitted()
        U = np.asarray(U, float)
        if U.ndim != 2 or U.shape[1] != 3 * self.input_bundle_.n_fixtures:
            raise CalibrationError(f"predict: U must be (T, {3 * self.input_bundle_.n_fixtures}), "
                                   f"got {U.shape}")
        if t is None:
            t = self.log_.t[0] + np.arange(len(U)) * self.model_.ctx.dt
        return self.model_.predict(U, np.asarray(t, float), expected=True)

    def plant(self, **kw) -> SensorPlant:
        """A Plant reproducing the measured behaviour: the calibrated bundle's, or the input
        bundle's ideal one when no calibrated bundle was written."""
        self._check_fitted()
        return plant_from_bundle(self.bundle_ if self.bundle_ is not None else self.input_bundle_, **kw)

    def write(self, out_dir: str | os.PathLike, *, force: bool = False) -> Path:
        """Write report.json, report.md, diagnostics.json, the plots and bundle/ into
        ``out_dir`` as one set (:func:`.outputs.write_outputs`); returns the folder.
        ``force``: replace output files there that lightloop did not write (``--force``)."""
        from .outputs import write_outputs

        self._check_fitted()
        self._say("writing")
        self.out_dir_ = write_outputs(self, out_dir, plots=self.plots, force=force)
        return self.out_dir_


def _summ_unc(se: dict[str, float | None]) -> dict[str, Any]:
    """Standard errors per element when few, else a summary (all in diagnostics.json)."""
    vals = [v for v in se.values() if v is not None]
    if len(se) <= 12:
        return {"std_error": se}
    return {"std_error_median": float(np.median(vals)) if vals else None,
            "std_error_max": float(np.max(vals)) if vals else None, "n_elements": len(se)}


def _pairs(effects: list[dict]) -> list[str]:
    out = []
    for e in effects:
        if e["name"] == "address_swap":
            out += registry.effect("address_swap").pairs(e["params"])
    return out


def _finite_json(obj):
    """Non-finite numbers become null (JSON has no Infinity/NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    return obj


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def _summ(values: list[str]) -> dict[str, Any]:
    uniq = sorted(set(values))
    return {"distinct": len(uniq), "examples": uniq[:8]}


# ---------------------------------------------------------------------------------------
# calibrated bundle
# ---------------------------------------------------------------------------------------
def _bake_plan(model: SensorModel) -> tuple[list, list, list]:
    """(fixture-side effects to bake into C's columns, the transport, the reading-stage
    prefix to bake into C's and D's rows). A fixture address swap is baked only when every
    other command-path effect treats all fixtures alike (so it commutes with the swap); the
    reading stage is baked from its start up to the first effect that is not linear and
    time-invariant."""
    cmd = model.stage("command")
    fix = [(e, p) for e, p in cmd if e.name == "address_swap"]
    if fix and not all(getattr(e, "uniform_over_fixtures", False) for e, p in cmd if e.name != "address_swap"):
        fix = []
    prefix = []
    for e, p in model.stage("reading"):
        if not getattr(e, "bakeable", False):
            break
        prefix.append((e, p))
    return fix, model.stage("transport"), prefix


def calibrated_bundle(bundle: Bundle, effects: list[dict], *, log_path=None,
                      report: dict | None = None) -> Bundle:
    """A copy of ``bundle`` carrying ``effects`` (input untouched).

    ``C`` becomes the calibrated reading, e.g. ``G (I (x) X) C_s P`` (P a fixture wiring
    permutation), when the result stays non-negative (listed under
    ``calibration.baked_into_C``); ``D`` likewise for the reading-side effects (through
    ``D_by_angle`` for the angular response). All effects are recorded in
    ``fixture_effects`` / ``sensor_effects`` (order found); the wiring map (address ->
    device) is ``calibration.wiring``.
    """
    ctx = Context.from_bundle(bundle)
    b = copy.deepcopy(bundle)
    model = SensorModel(ctx, effects, checked=True)
    fix, transport, prefix = _bake_plan(model)
    baked: list[str] = []
    note = ""
    if fix or transport or prefix:
        C = model.transport()
        for e, p in fix:
            C = C[:, e.perm(p, ctx)]
        D_s = b.D
        ws = model.daylight_weights()
        if ws is not None:
            D_s = _ang.daylight(bundle, ws)
            if D_s is None:
                D_s = b.D
                if b.n_times:
                    note = ("daylight D kept as baked (the bundle has no D_by_angle for the "
                            "angular response); ")
        C_eff = C.T.copy()
        D_eff = D_s.copy()
        for e, p in prefix:
            C_eff = e.forward(C_eff, p, None, ctx)
            if D_eff.size:
                D_eff = e.forward(D_eff, p, None, ctx)
        C_eff = C_eff.T
        if np.all(C_eff >= 0) and np.all(D_eff >= 0):
            b.C, b.D = C_eff, D_eff
            baked = [e.name for e, _ in fix + list(transport) + prefix]
        else:
            note += ("linear effects not baked into C (the calibrated transport would have "
                     "negative entries); plant_from_bundle applies them; ")
    b.extra = dict(b.extra)
    b.extra["fixture_effects"] = [e for e in effects if registry.effect(e["name"]).side_for(e["params"]) == "fixture"]
    b.extra["sensor_effects"] = [e for e in effects if registry.effect(e["name"]).side_for(e["params"]) == "sensor"]
    wiring = wiring_map(effects)
    b.extra["calibration"] = {
        "source_bundle": str(bundle.path) if bundle.path else None,
        "log": str(log_path) if log_path else None,
        "effects_order": [e["name"] for e in effects], "baked_into_C": baked,
        "wiring": wiring,
        "note": note + "C/D are in the source bundle's normalised units (not renormalised, so "
                "readings compare with the log). Use lightloop.sensor_models.plant_from_bundle "
                "for a Plant with every effect."
                + (" wiring: address -> device; C's columns (fixtures) / rows (sensors) are "
                   "already permuted to it." if (wiring["fixtures"] or wiring["sensors"]) and
                   "address_swap" in baked else ""),
        "report": {k: v for k, v in (report or {}).items() if k in REPORT_KEYS[1:] or k == "run_id"}}
    # each sensor keeps its row model (what its rows of C and D read, bundle.format.SENSOR_MODELS);
    # the calibration itself is extra["calibration"] and the effects above
    b.path = None
    return b

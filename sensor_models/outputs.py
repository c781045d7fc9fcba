"""Calibrate's outputs, written as one set: ``report.json``, ``report.md``,
``diagnostics.json``, the residual plots and ``bundle/``.

A rerun replaces the whole previous set or none of it, and a kill at any moment never
leaves a new bundle beside old reports (docs/calibration.md, "Outputs"):

1. the new set is staged in ``OUT/.calibrate-new-<pid>-<tag>/``; its journal ``SET.json``
   (the names of the set) is written last, so a staging folder without one is incomplete;
2. the commit starts by creating ``OUT/.calibrate-old-<pid>-<tag>/``; every output of the
   previous set (the plots of a run with plots too, when this one has none) is moved into
   it, and only then is the new set moved in, ``report.json`` last;
3. both folders are removed.

So the live folder holds a part of the old set or a part of the new set, never both, and
``report.json`` is there only when the whole set is. The next calibrate into the same
folder finishes an interrupted commit (the process that began it is gone): with a commit
begun it rolls forward, otherwise it discards the staging; ``.bundle.old-<pid>`` folders
left by earlier versions are removed (or put back when ``bundle/`` is missing). The
manifest of ``bundle/`` and ``report.json`` carry the same ``run_id``.
"""

from __future__ import annotations

import copy
import json
import os
import re
import secrets
import shutil
from pathlib import Path

import numpy as np

from ..bundle import Bundle, claim_files, save_bundle
from ..bundle.outputs import OutputSet
from . import diagnosis as D
from .calibration import CalibrationError, Calibrator

#: every name calibrate writes in OUT (the set)
OUTPUT_NAMES = ("bundle", "residuals_before.png", "residuals_after.png", "diagnostics.json",
                "report.md", "report.json")
JOURNAL = "SET.json"
_NEW = re.compile(r"^\.calibrate-new-(\d+)-[0-9a-f]+$")
_OLD = re.compile(r"^\.calibrate-old-(\d+)-[0-9a-f]+$")
_LEGACY = re.compile(r"^\.bundle\.old-(\d+)$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _move(src: Path, dst: Path) -> None:
    """One rename of the commit (a module function so that tests can interrupt it)."""
    os.replace(src, dst)


def _rm(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        p.unlink()


def recover(out: Path) -> list[str]:
    """Finish or undo what an interrupted calibrate left in ``out`` (module docstring);
    returns what was done, one line each (also written to diagnostics.json's notes)."""
    done: list[str] = []
    if not out.is_dir():
        return done
    entries = {p.name: p for p in out.iterdir()}
    for name, p in sorted(entries.items()):
        m = _NEW.match(name)
        if not m or _alive(int(m.group(1))):
            continue
        tag = name[len(".calibrate-new-"):]
        old = out / f".calibrate-old-{tag}"
        journal = p / JOURNAL
        if journal.is_file() and old.is_dir():
            names = json.loads(journal.read_text(encoding="utf-8"))["names"]
            for n in OUTPUT_NAMES:                      # old outputs still live: move away
                live = out / n
                is_new = n in names and not (p / n).exists()
                if (live.exists() or live.is_symlink()) and not is_new:
                    if (old / n).exists():
                        _rm(live)
                    else:
                        _move(live, old / n)
            for n in [x for x in OUTPUT_NAMES if x in names]:
                if (p / n).exists():
                    _move(p / n, out / n)
            # the moved-in files are lightloop's own set: the ledger says so, so this run may
            # replace them (the interrupted run never got to record them)
            OutputSet(out, tuple(n for n in names if n != "bundle"), "calibrate",
                      whole_folder=False).record()
            done.append(f"finished an interrupted commit of run {tag} (its new outputs moved in)")
        else:
            done.append(f"removed the incomplete staging folder {name} of an interrupted run")
        _rm(p)
        _rm(old)
    for name, p in sorted(entries.items()):
        m = _OLD.match(name)
        if m and p.exists() and not _alive(int(m.group(1))):
            _rm(p)
            done.append(f"removed the leftover folder {name} of an interrupted run")
        m = _LEGACY.match(name)
        if m and p.exists() and not _alive(int(m.group(1))):
            if not (out / "bundle").exists():
                _move(p, out / "bundle")
                done.append(f"put back {name} as bundle/ (an earlier run was interrupted mid-swap)")
            else:
                _rm(p)
                done.append(f"removed the stale staging folder {name}")
    return done


def _check_targets(out: Path) -> None:
    for name in OUTPUT_NAMES:
        p = out / name
        if name == "bundle":
            if p.exists() and not p.is_dir():
                raise CalibrationError(f"--out {out}: {p} is a file where the calibrated bundle "
                                       "folder goes; move or remove it (nothing was written)")
        elif p.is_dir():
            raise CalibrationError(f"--out {out}: {p} is a directory where the output file goes; "
                                   "move or remove it (nothing was written)")


def _check_out(out: Path, src: Bundle) -> None:
    """Refuse an ``--out`` whose writes would touch the input bundle: the bundle itself, a
    folder inside it, or the folder whose ``bundle/`` the input is (a re-calibration of an
    earlier result into that result's folder would replace its own input). :func:`_claim`
    then claims the output files and OUT/bundle (``bundle.outputs``: none of them a user's
    file or folder, nothing inside a bundle, a writable place)."""
    if src.path is not None:
        o, s = Path(out).resolve(), Path(src.path).resolve()
        ob = o / "bundle"
        if o == s or s in o.parents or ob == s or ob in s.parents:
            raise CalibrationError(f"--out {out} would write into the input bundle {src.path} "
                                   "(it writes OUT/bundle and reports there); choose a directory "
                                   "outside it (inputs are never modified)")
    if Path(out).exists() and not Path(out).is_dir():
        raise CalibrationError(f"--out {out} exists and is not a directory")


def _claim(out: Path, force: bool) -> OutputSet:
    return claim_files(out, [n for n in OUTPUT_NAMES if n != "bundle"], command="calibrate",
                       force=force, force_flag="--force", bundles=["bundle"])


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


def _write_file(path: Path, data: bytes | str) -> None:
    with open(path, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        fh.flush()
        os.fsync(fh.fileno())


def write_outputs(cal: Calibrator, out_dir, *, plots: bool = True, force: bool = False) -> Path:
    """Write a fitted :class:`Calibrator`'s outputs into ``out_dir`` as one set."""
    out = Path(out_dir)
    src = cal.input_bundle_
    _check_out(out, src)
    try:
        recovered = recover(out)        # an interrupted earlier run's set, finished or undone
        claim = _claim(out, force)      # after the recovery: its files are in the ledger then
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CalibrationError(f"--out {out}: cannot write there ({e.strerror or e}: "
                               f"{e.filename or out}); choose a folder you can write to") from None
    _check_targets(out)
    diag = dict(cal.diagnostics_)
    if recovered:
        diag["notes"] = list(diag.get("notes", [])) + recovered
    files: dict[str, bytes | str] = {}
    figs = {}
    if plots:
        spans = diag["split"]["test_spans_s"]
        files["residuals_before.png"] = D.plot_png(
            diag["before"], title="Residual before calibration (ideal sensor model)", test_spans=spans)
        files["residuals_after.png"] = D.plot_png(
            diag["after"], title="Residual after calibration (the written model)", test_spans=spans)
        figs = {"before": "residuals_before.png", "after": "residuals_after.png"}
    files["diagnostics.json"] = json.dumps(diag, indent=1) + "\n"
    files["report.md"] = report_markdown(cal, figs, src)
    files["report.json"] = json.dumps(cal.report_, indent=1, allow_nan=False) + "\n"
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    stage = out / f".calibrate-new-{tag}"
    old = out / f".calibrate-old-{tag}"
    bdir = out / "bundle"
    names = [n for n in OUTPUT_NAMES if n in files or (n == "bundle" and cal.bundle_ is not None)]
    try:
        stage.mkdir()
        if cal.bundle_ is not None:
            b = copy.deepcopy(cal.bundle_)
            b.extra = _rebase_paths(b.extra, Path(src.path) if src.path else None, bdir)
            b.extra["calibration"] = {**b.extra["calibration"], "run_id": cal.report_["run_id"]}
            lm = Path(src.path) / "lightmaps" if src.path else None
            save_bundle(b, stage / "bundle", lightmaps_from=lm if lm is not None and lm.is_dir() else None)
        for name, data in files.items():
            _write_file(stage / name, data)
        _write_file(stage / JOURNAL, json.dumps({"names": names, "run_id": cal.report_["run_id"]}))
        # the commit: old outputs out, then the new set in (report.json last)
        old.mkdir()
        for n in OUTPUT_NAMES:
            if (out / n).exists() or (out / n).is_symlink():
                _move(out / n, old / n)
        for n in names:
            _move(stage / n, out / n)
    except OSError as e:
        if old.is_dir():  # the commit had begun: take the new outputs out, put the old back
            for n in names:
                if not (stage / n).exists() and (out / n).exists():
                    _rm(out / n)
            for n in OUTPUT_NAMES:
                if (old / n).exists():
                    os.replace(old / n, out / n)
        _rm(stage)
        _rm(old)
        raise CalibrationError(f"--out {out}: cannot write the outputs there ({e.strerror or e}: "
                               f"{e.filename or out}); nothing of the previous set was lost") from None
    _rm(old)
    _rm(stage)
    claim.record()
    if cal.bundle_ is not None:
        cal.bundle_.path = bdir
    return out


# ---------------------------------------------------------------------------------------
# report.md
# ---------------------------------------------------------------------------------------
def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.2f}%"


def _num(x, fmt=".4g") -> str:
    return "n/a" if x is None else format(x, fmt)


def report_markdown(cal: Calibrator, figs: dict[str, str], src: Bundle) -> str:
    r, d = cal.report_, cal.diagnostics_
    lpu = float(src.lux_per_unit)
    nf = r["noise_floor"]
    L = [f"# Calibration report: {src.room}", ""]
    L += [f"- bundle: `{d['bundle'] or '(in memory)'}`", f"- log: `{d['log'] or '(in memory)'}` ({d['rows']} rows, units "
          f"{d['units']}; readings below in the bundle's normalised units, x {lpu:.4g} for lux)",
          f"- observed sensors: {', '.join(d['observed_sensors'])}",
          f"- split: {d['split']['train_rows']} training rows, {d['split']['test_rows']} "
          f"held-out rows in time blocks {d['split']['test_spans_s']} s",
          f"- run id `{r['run_id']}` (the same in `bundle/manifest.json`)"]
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
        L.append("Effects found and written into the calibrated bundle (each confirmed: it "
                 "improves the held-out prediction significantly, is large enough to matter, "
                 "sits inside its physical bounds and explains its own structure):")
        L.append("")
        for i, e in enumerate(r["effects"], 1):
            hc = e.get("heldout_contribution")
            extra = (f" -- held-out RMSE without it {hc['rmse_without']:.4g} (z {hc['z']:.1f})"
                     if hc else "")
            L.append(f"{i}. `{e['name']}`: {e['describe']}{extra}")
    else:
        L.append("No effect from the library is written: " + (
            r["bundle_not_written_reason"] if r["bundle_not_written_reason"] else
            "none is supported by the data."))
    if r["effects_not_written"]:
        L += ["", "Fitted but not written:", ""]
        for e in r["effects_not_written"]:
            L.append(f"- `{e['name']}` ({e['verdict']}): {e['reason']}")
    if r["wiring"]["pairs"]:
        L += ["", "**Wiring**: " + ", ".join(r["wiring"]["pairs"]) + " (address <-> device). "
              "The calibrated bundle's wiring map routes each address to the device that answers "
              "it; fix the wiring, or keep using the calibrated bundle."]
    L += ["", "| held-out metric | before | after |", "|---|---|---|",
          f"| RMSE (normalised) | {r['rmse_before']:.5g} | {r['rmse_after']:.5g} |",
          f"| RMSE (lux) | {r['rmse_before'] * lpu:.4g} | {r['rmse_after'] * lpu:.4g} |",
          f"| CV(RMSE) | {_pct(r['cv_rmse_before'])} | {_pct(r['cv_rmse_after'])} |",
          f"| NMBE | {_pct(r['nmbe_before'])} | {_pct(r['nmbe_after'])} |", ""]
    L += ["## Noise floor", ""]
    if nf["sigma"]:
        how = {"repeated_commands": "differences of consecutive residuals within runs of "
                                    "identical commands",
               "time_differences": "the innovation of the residual in time (second differences; "
                                   "the log has too few repeated commands)"}[nf["method"]]
        L.append(f"Estimated from {how}: RMS {nf['sigma']:.4g} over the held-out rows; held-out "
                 f"residual / floor (standardised) = {_num(nf['rmse_over_noise_floor'], '.2f')}.")
    else:
        L.append("**No noise floor could be estimated** (" + "; ".join(nf["notes"]) + "), so "
                 "this report does not say whether the residual is at the sensor noise.")
    for n in (nf["notes"] if nf["sigma"] else []):
        L.append(f"- {n}")
    L += ["", f"Minimum practical size of an effect: {r['min_practical_size']:.3g} "
          "(RMS change of a reading channel; half the noise floor or 0.1 % of the reading "
          "range, whichever is larger).", ""]
    L += ["## Unexplained structure", "", f"**unexplained = {str(r['unexplained']).lower()}**",
          "", r["unexplained_detail"], ""]
    if r["unexplained_findings"]:
        L += ["| finding | where | when | share of held-out residual |", "|---|---|---|---|"]
        for f in r["unexplained_findings"]:
            where = ", ".join(f["sensors"] or []) + ("; " if f["sensors"] and f["fixtures"] else "") + \
                ", ".join(f["fixtures"] or [])
            when = ("" if f["t_start"] is None else f"t = {f['t_start']:.4g} s") + \
                ("" if f["t_end"] is None else f" .. {f['t_end']:.4g} s")
            L.append(f"| {f['kind']} | {where or '-'} | {when or '-'} | {100 * f['share_of_residual']:.0f}% |")
        L.append("")
    L += ["Generic structure tests on the final residual (fraction of held-out squared error a "
          "library-free model fitted on the training blocks explains; z > 4 and >= "
          f"{100 * d['thresholds']['structure']:.0f}% count as structure):", "",
          "| test | explained | z |", "|---|---|---|"]
    for k, v in d["structure_tests"].items():
        L.append(f"| {k} | {100 * v['explained']:.1f}% | {_num(v['z'], '.2f')} |")
    L += ["", "## Effect selection", "",
          f"Every round each candidate is fitted on a subsample of the training blocks (in closed "
          f"form where it can be), the best 3 are refitted jointly with what is already chosen, "
          f"and one is kept only if the training BIC falls by more than {d['thresholds']['bic']:g} "
          f"and the held-out error falls with z > {d['thresholds']['z']:g}; the lowest training "
          "BIC wins, and earlier terms it made redundant are dropped. When no single candidate "
          "is admissible, pairs are tried; at the end each chosen effect is exchanged for each "
          "well-screening other. `step_change`, `level_nonlinearity` and `sensor_window` are "
          "probes for structure outside the library; they are never reported as effects. Then "
          "the chosen effects "
          "are refitted without the probes (and without the readings a located probe marks) "
          "and judged one by one (held-out contribution, "
          "practical size, bounds, consistency across halves of the log); only the confirmed are written.", ""]
    for ent in d["selection"]:
        if isinstance(ent.get("round"), str):
            L.append(f"- {ent['round']}: {ent.get('swapped')}")
            continue
        tried = "; ".join(f"{p['name']} (RMSE {p['rmse_test']:.4g}, dBIC {p['delta_bic_train']:.1f}, "
                          f"z {p['heldout_z']:.1f})" for p in ent.get("polished", []))
        L.append(f"- round {ent['round']} (held-out RMSE {ent['rmse_test']:.4g}): chosen "
                 f"**{ent['chosen'] or 'none'}**; " + (f"refitted: {tried}" if tried else
                 "no candidate screened plausibly and the residual is at the noise floor"))
    for tag, label in (("before", "before calibration"), ("after", "after calibration")):
        dg = d[tag]
        L += ["", f"## Residual diagnosis {label}", ""]
        if tag in figs:
            L += [f"![residuals {label}]({figs[tag]})", ""]
        L.append(f"Held-out RMSE {dg['rmse_test']:.5g}; lag-1 autocorrelation "
                 f"{dg['whiteness']['lag1_mean']:.3f}; Ljung-Box p median "
                 f"{dg['whiteness']['ljung_box_p_median']:.3g}; residual correlation r/g/b "
                 f"{np.round(np.asarray(dg['cross_channel']['residual_correlation'], float), 2).tolist()}.")
        worst = sorted(((v.get(k, {}).get('rmse', 0), s, k) for s, v in dg["per_sensor"].items()
                        for k in "rgb"), reverse=True)[:3]
        L.append("Worst sensor channels (held-out RMSE): " +
                 ", ".join(f"{s}.{k} {x:.4g}" for x, s, k in worst) + ".")
    L += ["", "## Calibrated bundle", ""]
    if cal.bundle_ is not None:
        L.append("`bundle/` is the input bundle with the written effects in its manifest "
                 "(`fixture_effects`, `sensor_effects`, `calibration`); baked into C: "
                 f"{cal.bundle_.extra['calibration']['baked_into_C'] or 'nothing'}. Use it as the "
                 "plant: `lightloop.sensor_models.plant_from_bundle(load_bundle(DIR/bundle))`.")
    else:
        L.append(f"None written: {r['bundle_not_written_reason']}.")
    L.append("")
    return "\n".join(L)

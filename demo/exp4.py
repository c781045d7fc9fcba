"""Experiment 4: the smart-space testbed -- measured vs calibrated vs uncalibrated.

The paper ran one controller design on the real testbed and in simulation, found the ideal
simulated sensor wrong, calibrated it (angular sensitivity + a 3x3 colour transform) and
then matched. Here the "real" room is the synthetic twin of :mod:`sensor_models.twin`: the
bundle seen through hidden ``crosstalk`` and ``angular_response`` effects plus noise.

1. ``measured.csv``: the twin's identification log (sweeps, random excitation and the
   Experiment-4 controller run), written by ``Twin.write_log``;
2. ``lightloop calibrate`` on that log (``sensor_models.calibration``) -> ``report.json``
   (effects, RMSE/CV(RMSE)/NMBE before and after on held-out data) and a calibrated bundle;
3. three runs of the Experiment-4 protocol (``scenario.testbed.Exp4``: dark start,
   u_sp = [0.3, 0.3, 0.4], aUc = 1, aUb = 0.01, aE = 0 then 0.04 after 30 s, 144 frames in
   60 s) with the controller's model = the ideal bundle, against three plants: the twin
   ("measured"), the calibrated sensor model ("calibrated"), the ideal transport
   ("uncalibrated").

Saved under ``out/runs/exp4/``: ``{measured,calibrated,uncalibrated}/trace.npz``, ``demo.npz``
(``y_des``, ``full_on_w``), ``calibration/`` (log, report) and ``meta.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..bundle import Bundle, sensor_of_fixture
from ..controller.loop import LinearPlant
from ..scenario import testbed as tb
from ..sensor_models.calibration import Calibrator
from ..sensor_models.twin import LogPlan, make_twin
from . import experiments as X
from . import pipeline

SEED = 4


def run_exp4(bundle: Bundle, out_dir: Path, *, source: str, note: str,
             progress: Callable[[str], None] = print, seed: int = SEED) -> str:
    t0 = time.perf_counter()
    exp = tb.Exp4()  # one iteration per frame: see docs/demo.md, "Experiment 4"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if (out_dir / "meta.json").exists():
        (out_dir / "meta.json").unlink()
    cal_dir = out_dir / "calibration"
    cal_dir.mkdir(exist_ok=True)

    progress(f"  exp4: twin of {bundle.room} with hidden {', '.join(X.EXP4_TWIN_EFFECTS)} "
             f"(seed {seed}); identification log")
    plan = LogPlan(closed_loop=exp)  # sweeps, random excitation, then the Exp-4 run
    twin = make_twin(bundle, list(X.EXP4_TWIN_EFFECTS), seed=seed, plan=plan)
    log_path, truth_path = twin.write_log(cal_dir / "measured.csv")
    progress("  exp4: calibrating on the log (lightloop calibrate)")
    tc = time.perf_counter()
    result = Calibrator().fit(bundle, Path(log_path))
    result.write(cal_dir)
    report = json.loads((cal_dir / "report.json").read_text())
    progress(f"  exp4: calibration found {[e['name'] for e in report.get('effects', [])]} "
             f"in {time.perf_counter() - tc:.1f} s; held-out RMSE {report.get('rmse_before'):.4g} "
             f"-> {report.get('rmse_after'):.4g}")

    plants = {
        # the same hidden truth as the log's
        "measured": make_twin(bundle, list(X.EXP4_TWIN_EFFECTS), seed=seed, plan=plan),
        "calibrated": result.plant(),
        "uncalibrated": LinearPlant(bundle.C),
    }
    for name, plant in plants.items():
        tr = tb.run_exp4(bundle, plant, exp)
        tr.power_w = np.asarray(tr.u, float) @ bundle.power_w.ravel()  # watts
        pipeline.save_npz(out_dir / name / "trace.npz", pipeline.trace_arrays(tr))
    u_sp = np.tile(np.asarray(exp.setpoint, float), bundle.n_fixtures)
    pipeline.save_npz(out_dir / "demo.npz", {"y_des": bundle.C @ u_sp,
                                             "full_on_w": np.float64(bundle.power_w.sum())})
    truth = json.loads(Path(truth_path).read_text())
    meta = {
        "key": X.EXP4.key, "room": X.EXP4.room, "room_name": bundle.room, "bundle_source": source,
        "bundle_note": note, "protocol": exp.to_json(), "twin_effects": list(X.EXP4_TWIN_EFFECTS),
        "seed": seed, "fixture_index": 0, "sensor_index": sensor_of_fixture(bundle, 0),
        "fixture_id": bundle.fixture_ids[0],
        "sensor_id": bundle.sensor_ids[sensor_of_fixture(bundle, 0)],
        "calibration": {k: report.get(k) for k in (
            "effects", "rmse_before", "rmse_after", "cv_rmse_before", "cv_rmse_after",
            "nmbe_before", "nmbe_after", "unexplained", "unexplained_detail")},
        "truth": truth.get("effects"), "seconds": round(time.perf_counter() - t0, 2),
    }
    pipeline.write_meta(out_dir, meta)
    return (f"calibration RMSE {report.get('rmse_before'):.3g} -> {report.get('rmse_after'):.3g} "
            f"({', '.join(e['name'] for e in report.get('effects', [])) or 'no effect'})")

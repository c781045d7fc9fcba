"""Calibration speed: twin log + `calibrate` (no plots) for small rooms.

Prints rows, model evaluations and wall time per room. Target: a 4 x 3 testbed log
(~860 rows, 36 readings each) calibrated in well under 10 s on 2 cores.

    python benchmarks/calibrate.py
"""

from __future__ import annotations

import time

import numpy as np

from lightloop.controller.toyroom import make_toy_bundle
from lightloop.scenario.testbed import Exp4
from lightloop.sensor_models import LogPlan, calibrate, make_twin
from lightloop.sensor_models.logs import MeasurementLog


def main() -> None:
    for nx, ny, effects in ((3, 2, ["crosstalk", "angular_response"]),
                            (4, 3, ["crosstalk", "angular_response"]),
                            (4, 3, ["dimming_curve", "thermal_droop", "gain"])):
        b = make_toy_bundle(nx, ny, n_times=0)
        t0 = time.perf_counter()
        tw = make_twin(b, effects, 1, plan=LogPlan(closed_loop=Exp4()))
        t, U, Y, _ = tw.generate_log()
        t1 = time.perf_counter()
        res = calibrate(b, MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool)))
        t2 = time.perf_counter()
        found = [e["name"] for e in res.effects]
        print(f"{nx}x{ny} {'+'.join(effects):40s} rows {len(t):4d}  twin {t1 - t0:5.2f} s  "
              f"calibrate {t2 - t1:5.2f} s  ({len(t) / (t2 - t1):6.0f} rows/s)  found {found}")


if __name__ == "__main__":
    main()

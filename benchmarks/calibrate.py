"""Calibration speed: a twin log and ``Calibrator().fit`` (the whole library, no plots).

Two sizes (issue 15): a 700-row log of a 4 x 3 room (12 sensors, 12 fixtures) and a
10,000-row log of a 10 x 6 room (60 sensors, 60 fixtures); target for the second: under
2 minutes on the 2-core CI machine. The twin hides crosstalk and an angular response (the
paper's Experiment-4 effects) plus noise. Printed per size: rows, readings, wall time of
the fit, time per stage (from the progress callback), what was found, and the ratio of the
fit's time to a reference workload timed in the same process (a fixed set of matrix
products), so runs on a loaded machine compare.

    python benchmarks/calibrate.py [--small-only]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from lightloop.controller.toyroom import make_toy_bundle
from lightloop.sensor_models import Calibrator, LogPlan, make_twin
from lightloop.sensor_models.logs import MeasurementLog


def reference_seconds() -> float:
    """A fixed workload: 20 products of a (2000, 180) by (180, 180) matrix."""
    rng = np.random.default_rng(0)
    A, B = rng.random((2000, 180)), rng.random((180, 180))
    t0 = time.perf_counter()
    for _ in range(20):
        A @ B
    return time.perf_counter() - t0


def run(nx: int, ny: int, rows: int, effects=("crosstalk", "angular_response"), seed: int = 1):
    b = make_toy_bundle(nx, ny, n_times=0, floor_res=40)
    N = b.n_fixtures
    sweep = 3 * N * 3 * 3
    plan = LogPlan(n_random=max(0, (rows - 6 - sweep) // 3))
    tw = make_twin(b, list(effects), seed, plan=plan)
    t, U, Y, _ = tw.generate_log()
    lg = MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool))
    stages: dict[str, float] = {}
    last = [None, time.perf_counter()]

    def progress(stage, effect, elapsed):
        now = time.perf_counter()
        if last[0] is not None:
            stages[last[0]] = stages.get(last[0], 0.0) + now - last[1]
        last[0], last[1] = stage, now

    ref = reference_seconds()
    t0 = time.perf_counter()
    cal = Calibrator(plots=False, progress=progress).fit(b, lg)
    wall = time.perf_counter() - t0
    progress("end", None, 0.0)
    found = [e["name"] for e in cal.effects_]
    print(f"{nx}x{ny} room ({b.n_sensors} sensors, {N} fixtures): {len(t)} rows, "
          f"{Y.size} readings; hidden {'+'.join(effects)}")
    print(f"  fit {wall:7.1f} s  = {wall / ref:7.0f} x the reference workload ({ref * 1e3:.0f} ms here)")
    print("  stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in stages.items() if k != "end"))
    print(f"  found {found}; unexplained {cal.unexplained_}; held-out RMSE "
          f"{cal.report_['rmse_before']:.4g} -> {cal.report_['rmse_after']:.4g}")
    return wall


def main() -> None:
    print("calibrate benchmark (times on this machine, which may be shared: compare the "
          "ratios to the reference workload)")
    run(4, 3, 700)
    if "--small-only" not in sys.argv:
        wall = run(10, 6, 10_000)
        print(f"  10,000-row 60-sensor target: under 120 s -> {'met' if wall < 120 else 'NOT met'}")


if __name__ == "__main__":
    main()

"""Controller speed, each figure as a ratio against its reference measured in the same run.

Sections (issue 19, section 3 and start-up):

* BLAS threads: a day, ``core.solve`` and a small calibration with the libraries' default
  BLAS pools against one thread (``lightloop.cli.blas_threads``).
* Days and years (N = 60 fixtures, M = 60 sensors, K = 30): the fast path (exact jump)
  against the plain iteration (``accelerate=False``); "sunny" scales the daylight 3x so
  that many channels sit at a bound. A year repeats the toy room's day with a seasonal
  factor (1 +/- 0.4): 52,560 ten-minute steps.
* Sweeps: 1000 weight settings (10 x 10 x 10 grid, 100 distinct (aUc, aUb)) through one
  day (144 ten-minute steps) and one year (8,760 hourly steps, the day of a 24-time toy
  room with the seasonal factor): ``run_batch`` (grouped exact jump, its default worker
  processes) against the plain batch, against the loop over ``run`` (timed on a sample of
  the settings and scaled to all of them; stated on the line) and against itself in one
  process.
* Large rooms: set-up, one jump step and one plain step for N = 60 ... 480 (960 with
  ``--large``), and their scaling exponents (log-log slopes).
* APG: both laws' cost at the end of each step against the optimum (core.solve), on the
  ill-conditioned 6 x 4 toy room.
* Start-up: ``lightloop simulate --help`` and a day's ``lightloop simulate`` of the toy room
  in a fresh interpreter, against ``python -c "import numpy"``.

Timings on a shared machine vary with its load; the ratios within one run are the figures.

Run:  python benchmarks/controller.py [--quick] [--large]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from lightloop.cli import blas_threads
from lightloop.controller import core
from lightloop.controller.compare import law_cost_gaps
from lightloop.controller.core import Weights, energy_weights
from lightloop.controller.loop import LinearPlant, run, run_batch
from lightloop.controller.toyroom import make_toy_bundle

DAY_TARGET_S = 0.1
YEAR_TARGET_S = 10.0
SWEEP_DAY_TARGET_S = 10.0
SWEEP_YEAR_TARGET_S = 120.0
STARTUP_TARGET_S = 0.5
SETPOINT = (0.48, 0.5, 0.52)
W_TYPICAL = Weights(1.0, 0.001, 0.0)


def timed(fn, repeat=1):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def line(label, seconds, ref=None, ref_label="", target=None, extra=""):
    msg = f"  {label:<50s} {seconds:9.3f} s"
    if ref is not None:
        msg += f"   {ref / seconds:6.2f}x faster than {ref_label} ({ref:.3f} s)"
    if target:
        msg += f"   [{seconds / target:5.2f} of the {target:g} s target]"
    print(msg + extra, flush=True)


def setup(b):
    e = energy_weights(b.power_w, b.n_fixtures)
    return e, b.C @ np.tile(SETPOINT, b.n_fixtures)


def year_of(D_day, days=365):
    season = 1.0 + 0.4 * np.cos(2 * np.pi * np.arange(days) / 365)
    return (D_day[None] * season[:, None, None]).reshape(-1, D_day.shape[1])


def grid_1000():
    g = np.array([0.0, 0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0])
    return np.array([(a, bb, c) for a in g for bb in g for c in g])


# ---------------------------------------------------------------------------------------
def bench_threads(quick):
    print("\n-- BLAS threads: the libraries' default pools vs one thread --")
    print("  pools: " + ", ".join(f"{d['prefix']} ({d['num_threads']} threads)"
                                  for d in threadpool_info() if d["user_api"] == "blas"))
    b = make_toy_bundle(10, 6, n_times=144)
    e, y_des = setup(b)
    adj = b.adjacency_index
    cases = [
        ("a day, 144 steps (run, fast path)",
         lambda: run(b.C, y_des, LinearPlant(b.C, b.D), 144, adjacency=adj, e=e, weights=W_TYPICAL), 3),
        ("core.solve (FISTA to 1e-9), 60 fixtures",
         lambda: core.solve(b.C, b.D[72], y_des, adj, e, (1.0, 0.001, 0.1), tol=1e-9), 1),
    ]
    if not quick:
        cases.append(("calibration: 3 x 2 room, crosstalk + angular", _calibration_case(), 1))
    for label, fn, rep in cases:
        fn()  # warm (imports, caches)
        with threadpool_limits(limits=None):
            t_default, _ = timed(fn, rep)
        with blas_threads(1):
            t_one, _ = timed(fn, rep)
        line(label + ", one thread", t_one, t_default, "default pools")


def _calibration_case():
    from lightloop.scenario.testbed import Exp4
    from lightloop.sensor_models import LogPlan, calibrate, make_twin
    from lightloop.sensor_models.logs import MeasurementLog

    b = make_toy_bundle(3, 2, n_times=0)
    tw = make_twin(b, ["crosstalk", "angular_response"], 1, plan=LogPlan(closed_loop=Exp4()))
    t, U, Y, _ = tw.generate_log()
    log = MeasurementLog(t=t, U=U, Y=Y, observed=np.ones(Y.shape[1], bool))
    return lambda: calibrate(b, log)


# ---------------------------------------------------------------------------------------
def bench_days_years(quick):
    rooms = {"typical": make_toy_bundle(10, 6, n_times=144),
             "sunny": make_toy_bundle(10, 6, n_times=144, daylight_scale=3.0)}
    b = rooms["typical"]
    e, y_des = setup(b)
    adj = b.adjacency_index
    print(f"\n-- one day: N = {b.n_fixtures}, M = {b.n_sensors}, K = 30, 144 steps (best of 3) --")

    def go(room, D, **kw):
        return lambda: run(room.C, y_des, LinearPlant(room.C, D), len(D), adjacency=adj, e=e,
                           weights=W_TYPICAL, power_w=room.power_w, **kw)

    for name, room in rooms.items():
        t_plain, _ = timed(go(room, room.D, accelerate=False), 3)
        t_fast, tr = timed(go(room, room.D), 3)
        line(f"day, {name} daylight (exact jump on {tr.jumps / 144:.0%} of steps)", t_fast,
             t_plain, "the plain iteration", DAY_TARGET_S)

    class Measured:  # not a LinearPlant: the per-iteration measured form
        def measure(self, u, t, step):
            return b.C @ u + b.D[step]

    t_meas, _ = timed(lambda: run(b.C, y_des, Measured(), 144, adjacency=adj, e=e,
                                  weights=W_TYPICAL), 1)
    t_plain, _ = timed(go(b, b.D, accelerate=False), 1)
    line("day, typical, generic plant (measured form)", t_meas, extra=
         f"   ({t_meas / t_plain:.1f}x the linear plain iteration)")

    print("\n-- one year of 10-minute steps: 52,560 steps x 30 iterations --")
    for name, room in rooms.items():
        Dy = year_of(room.D)
        t_fast, tr = timed(go(room, Dy))
        if quick:
            line(f"year, {name} (exact jump on {tr.jumps / len(Dy):.0%} of steps)", t_fast,
                 target=YEAR_TARGET_S)
            continue
        t_plain, ref = timed(go(room, Dy, accelerate=False))
        assert np.allclose(tr.u, ref.u, atol=1e-9)
        line(f"year, {name} (exact jump on {tr.jumps / len(Dy):.0%} of steps)", t_fast,
             t_plain, "the plain iteration", YEAR_TARGET_S)
        if name == "sunny":
            _clip_breakdown(room, Dy, y_des, e, adj, ref)


def _clip_breakdown(room, Dy, y_des, e, adj, ref):
    """Why the other steps cannot jump: in which the plain iteration's clip acts."""
    A = np.eye(room.C.shape[1]) - ref.eta[0] * core.hessian(room.C, adj, W_TYPICAL)
    c = ref.eta[0] * (2 * (Dy - y_des) @ room.C)
    U0 = np.vstack([np.full(room.C.shape[1], 0.1), ref.u[:-1]])
    sample = np.arange(0, len(Dy), 7)  # every 7th step of the year
    held = moved = 0
    for t in sample:
        u, acted, status0 = U0[t], False, (U0[t] <= 0) | (U0[t] >= 1)
        changed = False
        for _ in range(30):
            v = A @ u - c[t]
            acted |= bool(v.min() < 0 or v.max() > 1)
            u = np.clip(v, 0, 1)
            changed |= bool(np.any(((u <= 0) | (u >= 1)) != status0))
        held += acted and not changed
        moved += acted and changed
    n = len(sample)
    print(f"  {'':<50s} steps where a clip acts: {(held + moved) / n:.0%} (the active set "
          f"changes within the step in {moved / n:.0%}, stays in {held / n:.0%})")


# ---------------------------------------------------------------------------------------
def bench_sweeps(quick):
    W = grid_1000()
    print(f"\n-- weight sweeps: {len(W)} settings ({len({(a, b) for a, b, _ in W})} distinct "
          "(aUc, aUb)), run_batch --")
    b = make_toy_bundle(10, 6, n_times=144)
    e, y_des = setup(b)
    adj = b.adjacency_index
    kw = dict(adjacency=adj, e=e, iterations=30, power_w=b.power_w, record=False)
    t_group, bt = timed(lambda: run_batch(b.C, y_des, b.D, W, **kw))
    t_plain, bp = timed(lambda: run_batch(b.C, y_des, b.D, W, accelerate=False, **kw))
    assert np.allclose(bt.u_final, bp.u_final, atol=1e-9)
    t_one, _ = timed(lambda: run_batch(b.C, y_des, b.D, W, workers=1, **kw))
    t_loop, n = _loop_over_run(b.C, y_des, b.D, W, e, adj, 100)
    share = bt.jumps.sum() / bt.jumps.size / 144
    line(f"day sweep, grouped exact jump ({share:.0%} jumps)", t_group, t_plain,
         "the plain batch", SWEEP_DAY_TARGET_S)
    line("", t_group, t_loop, f"the loop over run (est. from {n} settings)")
    line(f"  (its default: {_cpus()} processes)", t_group, t_one, "one process")
    if quick:
        return
    hourly = make_toy_bundle(10, 6, n_times=24)
    Dy = year_of(hourly.D)
    e, y_des = setup(hourly)
    kw = dict(adjacency=hourly.adjacency_index, e=e, iterations=30, power_w=hourly.power_w,
              record=False)
    t_group, bt = timed(lambda: run_batch(hourly.C, y_des, Dy, W, **kw))
    t_one, b1 = timed(lambda: run_batch(hourly.C, y_des, Dy, W, workers=1, **kw))
    assert np.allclose(bt.u_final, b1.u_final, atol=1e-12)
    t_loop, n = _loop_over_run(hourly.C, y_des, Dy, W, e, hourly.adjacency_index, 20)
    share = bt.jumps.sum() / bt.jumps.size / len(Dy)
    line(f"year sweep, 8,760 hourly steps ({share:.0%} jumps)", t_group, t_loop,
         f"the loop over run (est. from {n} settings)", SWEEP_YEAR_TARGET_S)
    line(f"  (its default: {_cpus()} processes)", t_group, t_one, "one process")


def _cpus():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _loop_over_run(C, y_des, D, W, e, adj, n):
    """Seconds the loop over ``run`` would take for all of W, timed on n evenly spread."""
    pick = np.linspace(0, len(W) - 1, n).astype(int)
    t = time.perf_counter()
    for s in pick:
        run(C, y_des, LinearPlant(C, D), len(D), adjacency=adj, e=e, weights=W[s])
    return (time.perf_counter() - t) * len(W) / n, n


# ---------------------------------------------------------------------------------------
def bench_large(large):
    print("\n-- large rooms: set-up, one step by the exact jump, one plain step --")
    grids = [(10, 6), (15, 8), (20, 12), (24, 20)] + ([(32, 30)] if large else [])
    Ns, setups, jumps, plains = [], [], [], []
    for nx, ny in grids:
        b = make_toy_bundle(nx, ny, n_times=1)
        e, y_des = setup(b)
        u0 = np.tile(SETPOINT, b.n_fixtures) * 0.9  # interior: every step jumps (no daylight)
        kw = dict(adjacency=b.adjacency_index, e=e, weights=W_TYPICAL, u0=u0)
        p = LinearPlant(b.C)
        scale = (60 / b.n_fixtures) ** 2
        nj, npl = max(1000, int(3000 * scale)), max(20, int(1000 * scale))
        t1, _ = timed(lambda: run(b.C, y_des, p, 1, **kw), 3)
        tn, tr = timed(lambda: run(b.C, y_des, p, 1 + nj, **kw), 3)
        assert tr.jumps == 1 + nj
        t1p, _ = timed(lambda: run(b.C, y_des, p, 1, accelerate=False, **kw), 3)
        tnp, _ = timed(lambda: run(b.C, y_des, p, 1 + npl, accelerate=False, **kw), 3)
        jump, plain = max(tn - t1, 1e-9) / nj, max(tnp - t1p, 1e-9) / npl
        Ns.append(b.n_fixtures)
        setups.append(max(t1 - jump, 1e-9))
        jumps.append(jump)
        plains.append(plain)
        print(f"  N = {b.n_fixtures:4d} (3N = {3 * b.n_fixtures:4d}):  set-up {setups[-1]:8.3f} s   "
              f"jump step {jump * 1e3:8.3f} ms   plain step {plain * 1e3:8.3f} ms   "
              f"(plain/jump {plain / jump:5.1f}x)", flush=True)
    lg = np.log(Ns)
    slope = {k: np.polyfit(lg, np.log(v), 1)[0] for k, v in
             (("set-up", setups), ("jump", jumps), ("plain", plains))}
    print("  scaling exponents (time ~ N^p): " + ", ".join(f"{k} {v:.2f}" for k, v in slope.items()))


# ---------------------------------------------------------------------------------------
def bench_apg():
    print("\n-- laws: cost at the end of each step against the optimum (core.solve), "
          "6 x 4 toy room, 24 steps, K = 30 --")
    b = make_toy_bundle(6, 4, n_times=24)
    e, y_des = setup(b)
    for w in (Weights(1.0, 0.001, 0.1), Weights(0.0, 0.0, 0.1)):
        g = law_cost_gaps(b.C, y_des, b.D, 24, adjacency=b.adjacency_index, e=e, weights=w,
                          u0=(0.1, 0.1, 0.1))
        p, a = g["paper"], g["apg"]
        print(f"  weights {tuple(w)}: J / J* mean over steps: paper {p['mean_ratio']:.3f}, "
              f"apg {a['mean_ratio']:.3f}; mean excess J - J*: paper {np.mean(p['excess']):.4g}, "
              f"apg {np.mean(a['excess']):.4g} ({np.mean(p['excess']) / np.mean(a['excess']):.1f}x "
              "smaller)")


# ---------------------------------------------------------------------------------------
def bench_startup():
    print("\n-- start-up in a fresh interpreter (best of 3) --")
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        scn = Path(tmp) / "toy.toml"
        scn.write_text('bundle = "toy"\n[weights]\nalpha_Uc = 1.0\nalpha_Ub = 0.001\n')

        def sh(*args):
            return lambda: subprocess.run([py, *args], check=True, capture_output=True)

        t_np, _ = timed(sh("-c", "import numpy"), 3)
        t_help, _ = timed(sh("-m", "lightloop.cli", "simulate", "--help"), 3)
        t_sim, _ = timed(sh("-m", "lightloop.cli", "simulate", str(scn), "--out",
                            str(Path(tmp) / "out"), "-q"), 3)
    line("python -c 'import numpy' (the floor)", t_np)
    line("lightloop simulate --help", t_help, extra=f"   ({t_help / t_np:.2f}x the floor)")
    line("lightloop simulate toy.toml (a day, 24 steps)", t_sim, target=STARTUP_TARGET_S,
         extra=f"   ({t_sim / t_np:.2f}x the floor)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="skip the plain-iteration years, the year sweep and the calibration")
    ap.add_argument("--large", action="store_true", help="include N = 960 in the large rooms")
    ap.add_argument("--only", default="", help="comma-separated sections: threads, days, "
                    "sweeps, large, apg, startup")
    args = ap.parse_args(argv)
    print(f"lightloop controller benchmark (cpus: {os.cpu_count()}, numpy {np.__version__}, "
          f"load average {os.getloadavg()[0]:.1f})")
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    sections = [("threads", lambda: bench_threads(args.quick)),
                ("days", lambda: bench_days_years(args.quick)),
                ("sweeps", lambda: bench_sweeps(args.quick)),
                ("large", lambda: bench_large(args.large)),
                ("apg", bench_apg),
                ("startup", bench_startup)]
    for name, fn in sections:
        if only and name not in only:
            continue
        # every section but the thread comparison runs as the commands do: one BLAS thread
        with (contextlib.nullcontext() if name == "threads" else blas_threads(1)):
            fn()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Bench server under load: 10 concurrent clients x 1,000 advances each, on loopback.

Target (issue 18, on the 2-core machine): zero errors, p99 server-side latency under 10 ms,
memory flat over the run. The room is conference-60 when ``--bundle`` names its baked
bundle, else the 60-fixture toy of its shape (6 x 10 fixtures, a sensor under each, 144
daylight steps). Each client selects its own test run and advances with a body that sets
all 180 channels (the largest body there is), at the default step (the law's tick, so
1,000 advances stay inside the day).

Latency is read server-side from each answer's ``Server-Timing: app;dur=`` header (request
arrival to answer start, inside the server process) and client-side as the round trip. As a
same-machine reference the pure advance (``serve.testrun.TestRun.advance``, no HTTP) is timed
in this process first, so the printed ratio says what HTTP and JSON add. Memory is the server
process's resident set (/proc), sampled while the clients run: its growth from the moment
every client has its run (the results history is allocated then) to the end must stay under
``--flat-mib``. Everything is bounded: ``--max-seconds`` stops the clients (and the run
counts as failed) and the server process is always ended.

Run:  python benchmarks/serve_load.py [--clients 10] [--advances 1000] [--bundle DIR]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import orjson

from lightloop.bench.server import ServerProcess, rss_bytes
from lightloop.bundle import save_bundle
from lightloop.controller.toyroom import make_toy_bundle
from lightloop.serve.testcase import TestCase
from lightloop.serve.testrun import TestRun

P99_TARGET_MS = 10.0
JSON = {"Content-Type": "application/json"}


def pure_advance_ms(bundle: str, body: dict, n: int = 300) -> float:
    """Median time of TestRun.advance in this process (the reference without HTTP)."""
    run = TestRun(TestCase.from_bundle(bundle), "ref")
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        run.advance(body, 0.0)
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def client(url: str, testcase: str, n: int, body_of, barrier, done, release, deadline: float,
           out: dict) -> None:
    srv, cpu, rtt, errors = [], [], [], []
    try:
        with httpx.Client(base_url=url, timeout=30.0) as c:
            testid = c.post(f"/testcases/{testcase}/select").json()["testid"]
            barrier.wait()
            for i in range(n):
                if time.monotonic() > deadline:
                    errors.append("stopped by --max-seconds")
                    break
                t = time.perf_counter()
                r = c.post(f"/advance/{testid}", content=body_of(i), headers=JSON)
                answer = orjson.loads(r.content)
                rtt.append(time.perf_counter() - t)
                if r.status_code != 200 or not answer["payload"]:
                    errors.append(f"HTTP {r.status_code}: {r.text[:120]}")
                    continue
                timing = dict(part.strip().split(";dur=")
                              for part in r.headers["server-timing"].split(","))
                srv.append(float(timing["app"]))
                cpu.append(float(timing["cpu"]))
            out.update(srv=srv, cpu=cpu, rtt=rtt, errors=errors)
            try:  # every run still held: the main thread reads the server's memory now
                done.wait(timeout=max(1.0, deadline - time.monotonic() + 30))
            except threading.BrokenBarrierError:
                pass
            release.wait(timeout=60)
            c.put(f"/stop/{testid}")
    except Exception as e:  # a failed client is an error of the run, not a crash of the benchmark
        errors.append(f"{type(e).__name__}: {e}")
        try:
            barrier.abort()
        except threading.BrokenBarrierError:
            pass
    out.update(srv=srv, cpu=cpu, rtt=rtt, errors=errors)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=10)
    ap.add_argument("--advances", type=int, default=1000, help="advances per client")
    ap.add_argument("--bundle", help="a baked bundle directory (default: the 60-fixture toy)")
    ap.add_argument("--max-seconds", type=float, default=600.0, help="stop the clients after this")
    ap.add_argument("--flat-mib", type=float, default=16.0,
                    help="largest server memory growth counted as flat (MiB)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        if args.bundle:
            bundle = str(Path(args.bundle).resolve())
            room = "conference-60 (baked)" if "conference-60" in bundle else bundle
        else:
            b = make_toy_bundle(6, 10, n_times=144, width=8.0, depth=12.0, room="toy60")
            bundle = str(save_bundle(b, Path(tmp) / "toy60"))
            room = "60-fixture toy (conference-60's shape)"
        case = TestCase.from_bundle(bundle)
        names = case.points
        rng = np.random.default_rng(0)
        levels = rng.uniform(0.0, 1.0, (64, len(names.u_names))).round(6)
        bodies = []  # encoded once: the clients' own JSON work would compete for the 2 cores
        for lv in levels:
            body = dict(zip(names.u_names, lv.tolist()))
            body.update(dict.fromkeys(names.a_names, 1))
            bodies.append(body)
        encoded = [orjson.dumps(b) for b in bodies]
        print(f"lightloop serve load benchmark: {args.clients} clients x {args.advances} advances; "
              f"{room}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start "
              "(other work on this machine competes for them)")
        ref_ms = pure_advance_ms(bundle, bodies[0])
        print(f"reference: TestRun.advance without HTTP, median {ref_ms:.3f} ms (this process)")

        with ServerProcess([bundle]) as srv:
            samples: list[tuple[float, int]] = []
            stop = threading.Event()

            def sampler():
                while not stop.is_set():
                    samples.append((time.monotonic(), rss_bytes(srv.pid)))
                    stop.wait(0.2)

            barrier = threading.Barrier(args.clients + 1)
            done = threading.Barrier(args.clients + 1)
            release = threading.Event()
            deadline = time.monotonic() + args.max_seconds
            outs = [{} for _ in range(args.clients)]
            threads = [threading.Thread(target=client, args=(srv.url, case.name, args.advances,
                                                             lambda i, k=k: encoded[(i + 7 * k) % 64],
                                                             barrier, done, release, deadline,
                                                             outs[k]))
                       for k in range(args.clients)]
            for t in threads:
                t.start()
            try:
                barrier.wait(timeout=args.max_seconds)
            except threading.BrokenBarrierError:
                pass
            rss_start = rss_bytes(srv.pid)
            t0 = time.monotonic()
            threading.Thread(target=sampler, daemon=True).start()
            try:
                done.wait(timeout=max(1.0, deadline - time.monotonic() + 30))
            except threading.BrokenBarrierError:
                pass
            wall = time.monotonic() - t0
            stop.set()
            rss_end = rss_bytes(srv.pid)  # every run still held
            alive = srv.alive()
            release.set()
            for t in threads:
                t.join(60)

    srv_ms = np.concatenate([np.asarray(o.get("srv", []), float) for o in outs])
    cpu_ms = np.concatenate([np.asarray(o.get("cpu", []), float) for o in outs])
    rtt_ms = 1e3 * np.concatenate([np.asarray(o.get("rtt", []), float) for o in outs])
    errors = [e for o in outs for e in o.get("errors", ["client did not finish"])]
    n_ok = srv_ms.size
    peak = max((r for _, r in samples), default=rss_end)
    growth_mib = (rss_end - rss_start) / 2 ** 20
    p50, p99 = (np.percentile(srv_ms, [50, 99]) if n_ok else (np.nan, np.nan))
    c50, c99 = (np.percentile(rtt_ms, [50, 99]) if rtt_ms.size else (np.nan, np.nan))
    print(f"advances answered: {n_ok} of {args.clients * args.advances} in {wall:.1f} s "
          f"({n_ok / max(wall, 1e-9):,.0f} /s); errors: {len(errors)}"
          + (f" (first: {errors[0]})" if errors else ""))
    print(f"server-side latency: p50 {p50:.3f} ms, p99 {p99:.3f} ms  "
          f"(p99 = {p99 / P99_TARGET_MS:.2f} x the {P99_TARGET_MS:g} ms target; "
          f"p50 = {p50 / ref_ms:.1f} x the pure advance)")
    if cpu_ms.size:
        q50, q99 = np.percentile(cpu_ms, [50, 99])
        print(f"server CPU per answer: p50 {q50:.3f} ms, p99 {q99:.3f} ms (the wall time above less "
              "the time the server waited for a core on this shared machine)")
    print(f"client round trip:   p50 {c50:.3f} ms, p99 {c99:.3f} ms (the {args.clients} client "
          "threads share one interpreter: this includes waiting for one another)")
    print(f"server memory: {rss_start / 2 ** 20:.1f} MiB with every run selected, "
          f"{rss_end / 2 ** 20:.1f} MiB after the last advance (growth {growth_mib:+.1f} MiB, "
          f"peak {peak / 2 ** 20:.1f} MiB); server process alive to the end: {alive}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    if cpu_ms.size and not p99 < P99_TARGET_MS and q99 < P99_TARGET_MS:
        print(f"the server's own work meets the target (CPU p99 {q99:.3f} ms); the wall-time p99 "
              "is time spent waiting for a core on this machine")
    ok = not errors and alive and p99 < P99_TARGET_MS and growth_mib < args.flat_mib
    print("PASS" if ok else "FAIL: " + "; ".join(
        x for x, bad in (("errors", bool(errors)), ("server died", not alive),
                         (f"p99 >= {P99_TARGET_MS:g} ms", not p99 < P99_TARGET_MS),
                         (f"memory grew {growth_mib:.1f} MiB", growth_mib >= args.flat_mib)) if bad))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

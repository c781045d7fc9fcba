"""``lightloop bench``: every controller on every scenario, through a real server; a leaderboard.

``lightloop bench --controllers paper_law,pi,onoff --scenarios a.toml,b.toml [--bundle B]
--out DIR`` starts ``lightloop serve`` on a free loopback port with one test case per
scenario, runs each controller on each test case over HTTP (:mod:`.runner`), and writes
the leaderboard page (:mod:`.leaderboard`) into ``DIR`` (default ``out/report/bench``).
A controller is a built-in name (:data:`.controllers.BUILTIN`) or ``FILE.py:CLASS``, a class
of yours whose ``__init__(info)`` takes a :class:`.controllers.CaseInfo` and whose
``compute(state) -> inputs`` answers each state (docs/serve.md, "Your controller").
:func:`run_bench` is the server-and-runs part alone (the demo's ``bench`` section calls it).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from ..bundle import UserError, claim_folder
from .client import BenchClient, BenchClientError
from .controllers import BUILTIN
from .leaderboard import write_leaderboard
from .runner import RunResult, run_controller
from .server import ServerError, ServerProcess


class BenchError(UserError):
    """A bad ``lightloop bench`` command line, or a controller that cannot be loaded."""


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "bench", help="run controllers on scenarios through the HTTP bench; write a leaderboard",
        description="Start lightloop serve, run every controller on every scenario over HTTP and "
                    "write a leaderboard (KPI table, plots, JSON) (docs/serve.md).")
    p.add_argument("--controllers", default="paper_law,pi,onoff",
                   help=f"comma-separated: {', '.join(BUILTIN)} or FILE.py:CLASS (default: all three)")
    p.add_argument("--scenarios", default="", help="comma-separated scenario files (one test case each)")
    p.add_argument("--bundle", help="bundle directory or toy:NXxNY (replaces the scenarios' "
                                    "bundles; alone: its default test case)")
    p.add_argument("--out", default="out/report/bench", help="output folder (default %(default)s)")
    p.add_argument("--step", type=float, help="communication step in s (default: the law's tick)")
    p.add_argument("--force", action="store_true",
                   help="write into an --out folder that holds files lightloop did not write")
    p.set_defaults(func=_bench)


def load_controller(spec: str):
    """A built-in controller class by name, or ``FILE.py:CLASS`` from your file."""
    if spec in BUILTIN:
        return BUILTIN[spec]
    if ":" not in spec:
        raise BenchError(f"--controllers: unknown controller {spec!r}; give one of "
                         f"{', '.join(BUILTIN)} or FILE.py:CLASS")
    path, cls = spec.rsplit(":", 1)
    p = Path(path)
    if not p.is_file():
        raise BenchError(f"--controllers {spec}: no file {p}; give FILE.py:CLASS")
    mod_spec = importlib.util.spec_from_file_location(f"bench_user_{p.stem}", p)
    mod = importlib.util.module_from_spec(mod_spec)
    try:
        mod_spec.loader.exec_module(mod)
    except Exception as e:  # the user's file: report its error on one line
        raise BenchError(f"--controllers {spec}: {p} failed to load ({type(e).__name__}: {e})") from None
    if not hasattr(mod, cls):
        raise BenchError(f"--controllers {spec}: {p} has no {cls!r}")
    return getattr(mod, cls)


def _bench(args) -> int:
    ctls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    scns = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    if not ctls:
        raise BenchError("--controllers: give at least one controller")
    if not scns and not args.bundle:
        raise BenchError("give --scenarios (scenario files) or --bundle")
    if args.step is not None and not args.step > 0:
        raise BenchError(f"--step {args.step}: give a number of seconds > 0")
    factories = [load_controller(c) for c in ctls]
    for s in scns:
        if not Path(s).is_file():
            raise BenchError(f"--scenarios: no scenario file {s}")
    srv_args = ([args.bundle] if args.bundle else []) + [x for s in scns for x in ("--scenario", s)]
    # the folder is refused before any run: in a bundle, unwritable, or holding files lightloop
    # did not write (bundle/outputs.py)
    claim = claim_folder(args.out, command="bench", marker="leaderboard.json", force=args.force)
    results = run_bench(srv_args, factories, step=args.step)
    with claim:
        page = write_leaderboard(args.out, results)
    print(f"wrote {page} (and leaderboard.json, one PNG per test case)", file=sys.stdout)
    return 0


def run_bench(server_args: list[str], factories: list, *, step: float | None = None,
              steps_of: tuple[str, ...] = (), start_timeout: float = 120.0,
              progress=lambda s: print(s, flush=True)) -> list[RunResult]:
    """Start ``lightloop serve SERVER_ARGS`` on a free loopback port and run every controller
    factory on every test case over HTTP; the server is stopped on return, always.

    ``steps_of``: names of controllers whose results keep every command and reading at each
    daylight step's end (:func:`.runner.run_controller`'s ``steps``). A server that does not
    start or a refused request is a :class:`BenchError` saying why."""
    results = []
    try:
        with ServerProcess(server_args, start_timeout=start_timeout) as srv, \
                BenchClient(srv.url) as client:
            cases = [c["testcaseid"] for c in client.testcases()]
            progress(f"bench: server {srv.url}, test cases {', '.join(cases)}")
            for case in cases:
                for f in factories:
                    r = run_controller(client, case, f, step=step,
                                       steps=getattr(f, "name", None) in steps_of)
                    k = r.kpi
                    progress(f"  {case} / {r.controller}: {r.n_advances} advances in {r.wall_s:.1f} s; "
                             f"{k['energy_kwh']:.3f} kWh ({_p(k['energy_pct_full'])} of full), "
                             f"RMS rel. error {_g(k['rms_rel_error'])}")
                    results.append(r)
    except ServerError as e:
        raise BenchError(str(e)) from None
    except BenchClientError as e:
        raise BenchError(f"a controller's request was refused: {e}") from None
    return results


def _p(x) -> str:
    return "n/a" if x is None else f"{x:.1f} %"


def _g(x) -> str:
    return "n/a" if x is None else f"{x:.4f}"

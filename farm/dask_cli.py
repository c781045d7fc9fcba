"""Command-line glue for the Dask farm: ``lightloop bake --scheduler/--cluster ...`` and
``lightloop farm doctor``.

Imports nothing from Dask at import time (``lightloop --help`` stays fast and works
without Dask); the executor module is imported only when a Dask option is used.

``farm/cli.py`` calls :func:`add_executor_arguments` on the ``bake`` parser,
:func:`executor_from_args` for each bake, and :func:`add_farm_commands` under ``farm``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..bundle import UserError


class DaskOptionError(UserError, ValueError):
    """Bad or conflicting Dask options (user-facing)."""


def _add_connection_arguments(g: argparse._ArgumentGroup, *, with_cluster: bool) -> None:
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                   help="run on this running Dask scheduler (tcp:// or tls:// address)")
    g.add_argument("--scheduler-file", metavar="PATH", default=None,
                   help="... or the scheduler named in this file (dask scheduler --scheduler-file)")
    if with_cluster:
        g.add_argument("--cluster", choices=["local"], default=None,
                       help="start a Dask LocalCluster on this machine (listens on 127.0.0.1)")
        g.add_argument("--cluster-workers", type=int, default=None, metavar="N",
                       help="worker processes of --cluster local (default: --workers)")
        g.add_argument("--cluster-host", default="127.0.0.1", metavar="HOST",
                       help="interface the LocalCluster listens on (default 127.0.0.1; anything "
                            "else lets other machines connect: use TLS)")
        g.add_argument("--dashboard-address", default=None, metavar="HOST:PORT",
                       help="dashboard of --cluster local (default 127.0.0.1:8787)")
    g.add_argument("--tls-ca-file", default=None, metavar="PEM",
                   help="TLS: the CA certificate that signed the cluster's certificates")
    g.add_argument("--tls-cert", default=None, metavar="PEM",
                   help="TLS: this client's certificate (may hold the key too)")
    g.add_argument("--tls-key", default=None, metavar="PEM", help="TLS: this client's private key")
    g.add_argument("--worker-blender", default=None, metavar="PATH",
                   help="Blender binary on the workers (default: the workers' bpy module, else "
                        "their LIGHTLOOP_BLENDER, else blender on their PATH)")


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the Dask options to ``lightloop bake``."""
    g = parser.add_argument_group(
        "Dask distributed (docs/farm-dask.md)",
        "Without --scheduler/--scheduler-file/--cluster the local process pool (--workers) runs "
        "the tasks. The cache (--cache, default BUNDLE.farm) must be on storage every worker "
        "sees under the same path.")
    _add_connection_arguments(g, with_cluster=True)
    g.add_argument("--dask-retries", type=int, default=1, metavar="N",
                   help="extra Dask attempts for a task that raises (on top of --retries)")
    g.add_argument("--task-isolation", choices=["serve", "process", "thread"], default="serve",
                   help="serve (default): each worker thread keeps one child process that imports "
                        "bpy once and runs its tasks (a Cycles crash kills only the child); process: "
                        "a fresh child per task; thread: inside the Dask worker (debugging)")
    g.add_argument("--no-workers-timeout", type=float, default=None, metavar="SECONDS",
                   help="report the remaining tasks as failed when no worker has been connected for "
                        "this long (default: wait, e.g. for queued batch jobs)")
    g.add_argument("--render-threads", default="auto", metavar="N|auto",
                   help="Cycles threads per task on a worker (auto: the worker machine's cores / "
                        "its task slots)")


def security_from_args(args: argparse.Namespace) -> Any:
    """A ``distributed.Security`` from ``--tls-*`` (None when no TLS option is given)."""
    ca, cert, key = (getattr(args, n, None) for n in ("tls_ca_file", "tls_cert", "tls_key"))
    if not (ca or cert or key):
        return None
    if not (ca and cert):
        raise DaskOptionError("TLS needs at least --tls-ca-file and --tls-cert (and --tls-key unless "
                              "the certificate file holds the key)")
    from distributed.security import Security

    return Security(tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key,
                    tls_scheduler_cert=cert, tls_scheduler_key=key,
                    tls_worker_cert=cert, tls_worker_key=key, require_encryption=True)


def _render_threads(v: Any) -> int | str | None:
    if v in (None, "auto"):
        return "auto"
    try:
        n = int(v)
    except (TypeError, ValueError):
        raise DaskOptionError(f"--render-threads must be a positive integer or 'auto', not {v!r}") from None
    if n < 1:
        raise DaskOptionError("--render-threads must be at least 1")
    return n


def check_scheduler_address(sched: str | None) -> None:
    """Refuse a ``--scheduler`` that is not ``SCHEME://HOST:PORT`` before Dask sees it."""
    if not sched:
        return
    host = sched.split("://", 1)[1] if "://" in sched else ""
    if not host or ":" not in host.rsplit("]", 1)[-1]:
        raise DaskOptionError(f"--scheduler {sched!r}: expected an address like tcp://HOST:8786 "
                              f"or tls://HOST:8786")


def check_scheduler_file(path: str | None) -> None:
    """Refuse a ``--scheduler-file`` that is missing or is not the JSON a Dask scheduler
    writes, before Dask waits for it (it would wait out its whole timeout)."""
    if not path:
        return
    import json

    try:
        d = json.loads(open(path, encoding="utf-8").read())
    except OSError as e:
        raise DaskOptionError(f"--scheduler-file {path}: cannot be read ({e.strerror}); give "
                              "the file 'dask scheduler --scheduler-file' wrote") from None
    except ValueError:
        raise DaskOptionError(f"--scheduler-file {path}: not a scheduler file (JSON with an "
                              "'address'); give the file 'dask scheduler --scheduler-file' "
                              "wrote") from None
    if not isinstance(d, dict) or not isinstance(d.get("address"), str):
        raise DaskOptionError(f"--scheduler-file {path}: has no 'address'; give the file "
                              "'dask scheduler --scheduler-file' wrote")
    check_scheduler_address(d["address"])


def executor_from_args(args: argparse.Namespace) -> Any:
    """A :class:`DaskExecutor` for ``--scheduler``/``--scheduler-file``/``--cluster``, else None."""
    sched, sfile, cluster = (getattr(args, n, None) for n in ("scheduler", "scheduler_file", "cluster"))
    chosen = [n for n, v in (("--scheduler", sched), ("--scheduler-file", sfile), ("--cluster", cluster)) if v]
    if not chosen:
        return None
    if len(chosen) > 1:
        raise DaskOptionError(f"give only one of {' / '.join(chosen)}")
    check_scheduler_address(sched)
    check_scheduler_file(sfile)
    try:
        from .dask_executor import DaskExecutor
    except ImportError as e:  # pragma: no cover - dask missing
        raise DaskOptionError(f"Dask is not installed ({e}); pip install 'distributed'") from e
    if getattr(args, "task_isolation", None) == "thread" and getattr(args, "worker_blender", None):
        raise DaskOptionError("--task-isolation thread runs bpy inside the Dask worker; "
                              "--worker-blender needs serve or process")
    sec = security_from_args(args)
    n = getattr(args, "cluster_workers", None) or getattr(args, "workers", None) or 2
    if n < 1:
        raise DaskOptionError("--cluster-workers must be at least 1")
    stream = None if getattr(args, "quiet", False) else sys.stderr
    return DaskExecutor(scheduler=sched, scheduler_file=sfile, cluster=cluster or "local",
                        n_workers=n, host=getattr(args, "cluster_host", None) or "127.0.0.1",
                        dashboard_address=getattr(args, "dashboard_address", None), security=sec,
                        retries=max(0, getattr(args, "dask_retries", 1)),
                        blender=getattr(args, "worker_blender", None),
                        isolation=getattr(args, "task_isolation", "serve"),
                        render_threads=_render_threads(getattr(args, "render_threads", "auto")),
                        stream=stream, no_workers_timeout=getattr(args, "no_workers_timeout", None))


# ---------------------------------------------------------------------------------------
# lightloop farm doctor
# ---------------------------------------------------------------------------------------
def add_farm_commands(farm_subparsers: argparse._SubParsersAction) -> None:
    """Add ``doctor`` under ``lightloop farm`` (farm/cli.py calls it)."""
    p = farm_subparsers.add_parser(
        "doctor", help="check that this machine / every Dask worker can bake",
        description="Report Python, bpy/Blender version and Cycles devices on every Dask worker "
                    "(or on this machine without --scheduler), and whether each --path is shared "
                    "storage the workers can write. Exit status 1 if any worker cannot bake.")
    g = p.add_argument_group("where to check")
    _add_connection_arguments(g, with_cluster=False)
    p.add_argument("--path", action="append", default=[], metavar="DIR",
                   help="a directory every worker must share with this client (e.g. the bake "
                        "cache's parent); repeatable")
    p.add_argument("--json", action="store_true", help="print the reports as JSON")
    p.set_defaults(func=_doctor)


def _doctor(args: argparse.Namespace) -> int:
    from .doctor import doctor_ok, format_report, run_doctor

    client = None
    if args.scheduler or args.scheduler_file:
        if args.scheduler and args.scheduler_file:
            raise DaskOptionError("give either --scheduler or --scheduler-file, not both")
        check_scheduler_address(args.scheduler)
        check_scheduler_file(args.scheduler_file)
        try:
            from distributed import Client
        except ImportError as e:  # pragma: no cover
            raise DaskOptionError(f"Dask is not installed ({e})") from e
        try:
            client = (Client(scheduler_file=args.scheduler_file, security=security_from_args(args), timeout=30)
                      if args.scheduler_file else Client(args.scheduler, security=security_from_args(args),
                                                         timeout=30))
        except (OSError, TimeoutError) as e:
            raise DaskOptionError(f"cannot connect to {args.scheduler or args.scheduler_file}: {e}") from e
    try:
        reports = run_doctor(client, args.path, blender=args.worker_blender)
    finally:
        if client is not None:
            client.close()
    if args.json:
        print(json.dumps(reports, indent=1))
    else:
        print(format_report(reports))
    return 0 if doctor_ok(reports) else 1

"""The ``lightloop`` console script: one entry point, one subcommand per tool.

Each package owns its subcommands in its own ``cli.py`` module, which defines
``add_commands(subparsers)``; this file only assembles them, in the order ``--help`` shows.
A mistake the user can fix raises a :class:`~.bundle.errors.UserError` (every package's
own error class derives from it): it is printed on one line, without a traceback, and the
exit status is 2. So are a mistyped option (argparse's own errors, without the usage block)
and an operating-system refusal that no command foresaw (an ``OSError``: the path and the
reason). None of the command modules imports bpy at import time.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys

from . import __version__
from .bench import cli as bench_cli
from .bundle.errors import UserError
from .demo import cli as demo_cli
from .farm import cli as farm_cli
from .farm.validation import cli as validation_cli
from .scenario import cli as scenario_cli
from .sensor_models import cli as sensor_models_cli
from .serve import cli as serve_cli

#: Command modules in the order ``--help`` lists them.
COMMAND_MODULES = (
    scenario_cli,         # simulate, twin
    farm_cli,             # bake, farm doctor
    sensor_models_cli,    # calibrate
    validation_cli,       # validate
    demo_cli,             # demo, report
    serve_cli,            # serve
    bench_cli,            # bench
)


class LightloopError(UserError):
    """A user-facing error raised by the top-level command line itself."""


#: Environment variables that set the BLAS pool size of a library loaded later (scipy's own
#: OpenBLAS is loaded on first use, after numpy's), and the override for the commands'.
_BLAS_ENV = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")
BLAS_THREADS_ENV = "LIGHTLOOP_BLAS_THREADS"


@contextlib.contextmanager
def blas_threads(n: int | None = None):
    """Run the enclosed work with ``n`` BLAS threads (default: ``$LIGHTLOOP_BLAS_THREADS``,
    else 1; ``LIGHTLOOP_BLAS_THREADS=default`` leaves the libraries' own pools).

    Why one: the controller and the calibration do many small dense products (3N x 3N with
    N <= a few hundred), where a BLAS thread pool costs more in hand-offs than it gains, and
    numpy and scipy each bring their own OpenBLAS pool, which stall each other when calls
    alternate (a day of L-BFGS-B took 300 s with the default pools against 1.85 s on one
    thread; benchmarks/controller.py prints the ratio). Scoped: the pools already loaded
    are limited with threadpoolctl and restored on exit; libraries loaded inside (scipy's,
    on first use) and processes started inside (farm workers) read the environment
    variables set here, which are restored on exit too.
    """
    if n is None:
        v = os.environ.get(BLAS_THREADS_ENV, "1").strip().lower()
        if v == "default":
            yield
            return
        try:
            n = int(v)
        except ValueError:
            raise LightloopError(f"${BLAS_THREADS_ENV} must be a number of threads >= 1 or "
                                 f"'default', got {v!r}") from None
    if n < 1:
        raise LightloopError(f"BLAS threads must be >= 1, got {n}")
    from threadpoolctl import threadpool_limits

    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    for k, v in saved.items():
        if v is None:
            os.environ[k] = str(n)
    try:
        with threadpool_limits(limits=n, user_api="blas"):
            yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors on one line, like every other error (exit 2); the
    subcommands' parsers are of this class too."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def os_error_line(e: OSError) -> str:
    """An operating-system error as one line: the path, the reason, what to check."""
    if e.filename is not None and e.strerror:
        return (f"{e.filename}: {e.strerror}; check the path, its permissions and the free "
                "space, then rerun")
    return str(e)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="lightloop",
        description="Pre-visualise and tune a lighting controller in one specific room.",
    )
    parser.add_argument("--version", action="version", version=f"lightloop {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in COMMAND_MODULES:
        mod.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    name = " ".join(x for x in (args.command, getattr(args, "farm_command", None)) if x)
    try:
        with blas_threads():
            rc = args.func(args)
    except KeyboardInterrupt:
        print("\nlightloop: interrupted; finished work is kept, rerun to resume", file=sys.stderr)
        return 130
    except (UserError, FileNotFoundError) as e:  # carry their own clear message
        print(f"lightloop {name}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the operating system refused something no check foresaw
        print(f"lightloop {name}: error: {os_error_line(e)}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

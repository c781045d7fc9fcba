"""The ``lightloop`` console script: one entry point, one subcommand per tool.

Each package owns its subcommands in its own ``cli.py`` module, which defines
``add_commands(subparsers)``; this file only assembles them. A package whose
commands are not built yet is reported as such instead of breaking the others.
None of the command modules imports bpy at import time.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (module relative to this package) -- order is the order shown in --help
COMMAND_MODULES = (
    ".controller.cli",      # simulate
    ".farm.cli",            # bake, farm doctor
    ".sensor_models.cli",   # twin, calibrate
    ".farm.validation.cli", # validate
    ".demo.cli",            # demo, report
)


class LightloopError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lightloop",
        description="Pre-visualise and tune a lighting controller in one specific room.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"lightloop {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod_name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(mod_name, __package__)
        except ImportError as e:  # a part not built yet, or a missing optional dependency
            missing = mod_name.strip(".").rsplit(".cli", 1)[0].replace(".", "-")
            p = sub.add_parser(f"{missing}-unavailable", help=f"(not available: {e})")
            p.set_defaults(func=lambda a, e=e: _unavailable(e))
            continue
        add = getattr(mod, "add_commands", None)
        if add is not None:
            add(sub)
    return parser


def _unavailable(e: Exception) -> int:
    print(f"lightloop: this part is not available here: {e}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print("\nlightloop: interrupted; finished work is kept, rerun to resume", file=sys.stderr)
        return 130
    except Exception as e:  # user-facing errors carry their own clear message
        from .controller.bundle import BundleError, OutputError

        user_errors = (LightloopError, BundleError, OutputError, FileNotFoundError)
        extra = tuple(getattr(importlib.import_module(m, __package__), "USER_ERRORS", ())
                      for m in COMMAND_MODULES if _importable(m))
        for t in extra:
            user_errors += tuple(t)
        if isinstance(e, user_errors):
            print(f"lightloop {args.command}: error: {e}", file=sys.stderr)
            return 2
        raise
    return int(rc or 0)


def _importable(mod_name: str) -> bool:
    try:
        importlib.import_module(mod_name, __package__)
        return True
    except ImportError:
        return False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

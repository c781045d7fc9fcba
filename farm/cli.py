"""``lightloop bake`` and ``lightloop farm doctor``.

``bake`` runs on the local process pool by default and on a Dask cluster with the options
that ``dask_cli`` adds (``--scheduler``, ``--cluster``, ...; docs/farm-dask.md); ``farm
doctor`` checks that this machine, or every Dask worker, can bake.
"""

from __future__ import annotations

import argparse

from . import dask_cli
from .quality import PRESETS
from .roomspec import builtin_rooms
from .runner import FarmError


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bake", help="bake a room's basis bundle with Cycles (resumable, parallel, cached)",
        description="Plan one task per basis (lightmaps, sensor transport C/D/C_by_angle, camera "
                    "views), run the missing ones in parallel worker processes, and assemble a "
                    "bundle. Rerunning after a crash or Ctrl-C does only what is missing; a changed "
                    "room or quality re-bakes only what changed. Built-in rooms: "
                    + ", ".join(builtin_rooms()))
    p.add_argument("room", metavar="ROOM_OR_BLEND",
                   help="a built-in room name, a room spec (.toml) or your own .blend")
    p.add_argument("--quality", choices=sorted(PRESETS), default="draft")
    p.add_argument("--out", required=True, metavar="BUNDLE", help="bundle directory to write")
    p.add_argument("--workers", type=int, default=2, help="parallel worker processes (default 2)")
    p.add_argument("--cache", default=None, help="task output cache (default BUNDLE.farm beside it)")
    p.add_argument("--retries", type=int, default=1, help="extra attempts for a failed task")
    p.add_argument("--blender", default=None,
                   help="run workers in this Blender binary instead of the bpy module")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--force", action="store_true",
                   help="replace a bundle that calibrate (not the farm) made, or write the cache "
                        "into a folder that is not a farm cache")
    p.add_argument("--max-memory", type=float, default=None, metavar="GB",
                   help="memory the bake may use (default: what this machine has available); the "
                        "bake is refused before it starts when its estimate is larger")
    p.set_defaults(func=_bake)
    dask_cli.add_executor_arguments(p)

    fp = subparsers.add_parser("farm", help="bake-farm tools")
    dask_cli.add_farm_commands(fp.add_subparsers(dest="farm_command", metavar="FARM_COMMAND"))


def _bake(args: argparse.Namespace) -> int:
    from .runner import bake

    if args.workers < 1:
        raise FarmError(f"--workers must be at least 1, got {args.workers}")
    if args.retries < 0:
        raise FarmError(f"--retries must be 0 or more, got {args.retries}")
    if args.max_memory is not None and not args.max_memory > 0:
        raise FarmError(f"--max-memory: expected a number of GB > 0, got {args.max_memory}")
    executor = dask_cli.executor_from_args(args)
    try:
        out = bake(args.room, args.out, quality=args.quality, workers=args.workers,
                   executor=executor, progress=not args.quiet, cache=args.cache,
                   retries=args.retries, blender=args.blender, force=args.force,
                   max_memory_gb=args.max_memory)
    finally:
        if executor is not None and hasattr(executor, "close"):
            executor.close()
    print(out)
    return 0

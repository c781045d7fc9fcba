"""The bake farm: rooms, Cycles basis bakes, sensor transport and ``lightloop bake``.

Pure, bpy-free modules (importable anywhere): ``roomspec`` (TOML room specs), ``geometry``
(room meshes and the lightmap UV atlas), ``sun`` (solar position, sky settings),
``photometry`` (units), ``readout`` (virtual sensor readings from images), ``quality`` (presets),
``plan`` (tasks and content hashes), ``executors``, ``runner``, ``assemble``.
The bpy layer: ``render`` (low-level Cycles helpers), ``build`` (room -> .blend) and
``worker`` (runs one task); they import bpy lazily, inside worker processes.

Python API::

    from lightloop.farm import bake
    bake("conference-60", "out/bundles/conference-60", quality="draft", workers=2)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def bake(room: Any, out: Any, quality: str = "draft", workers: int = 2, executor: Any = None,
         progress: Any = True, **kw: Any) -> Path:
    """Bake a room into a bundle directory; see :func:`lightloop.farm.runner.bake`."""
    from .runner import bake as _bake

    return _bake(room, out, quality=quality, workers=workers, executor=executor, progress=progress, **kw)


__all__ = ["bake"]

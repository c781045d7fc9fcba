"""The validation cases by name, and running a selection of them.

``CASES`` maps a case name to its module; each module has ``run(quality, seed) ->
CaseResult``, a ``QUALITY`` dict and a docstring saying what it compares against what.
``NEEDS`` says which optional parts a case needs (``bpy`` for Cycles, ``radiance`` for
pyradiance), so the CLI and the tests can say clearly what is missing.
"""

from __future__ import annotations

import importlib
import time
from typing import Callable, Iterable

from ...bundle import UserError
from .report import CaseResult

CASES = {
    "direct": "case_direct",
    "sun": "case_sun",
    "enclosure": "case_enclosure",
    "daylight": "case_daylight",
    "solar": "case_solar",
    "panels": "case_panels",
}
NEEDS = {
    "direct": ("bpy",),
    "sun": ("bpy",),
    "enclosure": ("bpy", "pyradiance"),
    "daylight": ("bpy", "pyradiance"),
    "solar": (),
    "panels": ("bpy",),
}
QUALITIES = ("draft", "final")


class ValidationError(UserError, ValueError):
    """A user-facing error of ``lightloop validate`` (bad case name, missing part)."""


def case_module(name: str):
    if name not in CASES:
        raise ValidationError(f"unknown validation case {name!r}; choose from "
                              f"{', '.join(CASES)}")
    return importlib.import_module(f".{CASES[name]}", __package__)


def missing_parts(name: str) -> list[str]:
    """The optional modules case ``name`` needs that cannot be imported here."""
    out = []
    for mod in NEEDS[name]:
        try:
            importlib.import_module(mod)
        except ImportError:
            out.append(mod)
    return out


def parse_only(only: str | Iterable[str] | None) -> list[str]:
    """``'direct,sun'`` or a list -> validated case names (all when empty)."""
    if not only:
        return list(CASES)
    names = [n.strip() for n in (only.split(",") if isinstance(only, str) else only)]
    names = [n for n in names if n]
    for n in names:
        case_module(n)
    return names


def run_cases(names: list[str], quality: str = "draft", *, seed: int = 0,
              progress: Callable[[str], None] | None = None) -> list[CaseResult]:
    """Run the named cases in order; a case whose optional parts are missing raises
    :class:`ValidationError` before anything runs."""
    if quality not in QUALITIES:
        raise ValidationError(f"quality must be one of {', '.join(QUALITIES)}, not {quality!r}")
    for n in names:
        miss = missing_parts(n)
        if miss:
            raise ValidationError(
                f"case {n!r} needs {' and '.join(miss)}: install it (bpy 4.5 for Cycles; "
                "'pip install pyradiance==1.3.1' for the Radiance reference) or leave the "
                f"case out with --only")
    out = []
    for n in names:
        if progress:
            progress(f"{n} [{quality}] ...")
        t0 = time.perf_counter()
        res = case_module(n).run(quality, seed=seed)
        res.seconds = max(res.seconds, time.perf_counter() - t0)
        if progress:
            bad = len(res.failures())
            progress(f"{n}: {'PASS' if not bad else f'FAIL ({bad} rows)'} in {res.seconds:.1f} s")
        out.append(res)
    return out

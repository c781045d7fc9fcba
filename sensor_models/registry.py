"""The effect registry: every effect the model, the twin and the calibrator know, by name.

Three ways in, all ending in :func:`register_effect`:

* the built-in effects (:mod:`.effects`, :mod:`.faults`), registered when first needed;
* Python entry points in the group ``lightloop.effects`` of any installed distribution
  (``[project.entry-points."lightloop.effects"] my_effect = "my_pkg.fx:MyEffect"``): the
  object may be an :class:`~.base.Effect` subclass, an instance, or a list of either; loaded
  once, the first time an effect is looked up;
* a call at run time: ``register_effect(MyEffect())``.

``library=True`` (the default) puts the effect among the calibrator's candidates (the
default ``--effects``); ``library=False`` makes it twin-only (an effect the calibrator must
*not* explain away, used to test its honesty).
"""

from __future__ import annotations

import difflib
import keyword
from importlib import metadata
from typing import Iterable

from .base import STAGE_HOOK, STAGES, Effect, EffectError

ENTRY_POINT_GROUP = "lightloop.effects"

#: name -> effect, every registered effect (library and twin-only)
EFFECTS: dict[str, Effect] = {}
_library: list[str] = []
_twin_only: list[str] = []
_state = {"builtins": False, "entry_points": False}


def register_effect(effect: Effect | type[Effect], *, library: bool = True,
                    replace: bool = False) -> Effect:
    """Add ``effect`` (an :class:`Effect` subclass or instance) under its ``name``.

    Checks what the fitter and the forward chain rely on (a valid name and stage, the
    stage's hook, the parameter methods) and raises :class:`EffectError` naming what is
    missing. A name already taken is refused unless ``replace=True``. Returns the instance.
    """
    if isinstance(effect, type):
        if not issubclass(effect, Effect):
            raise EffectError(f"register_effect: {effect!r} is not an Effect subclass")
        effect = effect()
    if not isinstance(effect, Effect):
        raise EffectError(f"register_effect: {effect!r} is not an Effect (subclass "
                          "lightloop.sensor_models.Effect)")
    name = effect.name
    if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
        raise EffectError(f"register_effect: effect name {name!r} must be a plain identifier "
                          "(letters, digits, underscores)")
    if effect.stage not in STAGES:
        raise EffectError(f"register_effect: effect {name!r} has stage {effect.stage!r}; use one "
                          f"of {', '.join(STAGES)} (docs/sensor_models.md, 'The forward chain')")
    hook = STAGE_HOOK[effect.stage]
    need = ["identity", "check", "to_vector", "from_vector", "bounds", hook]
    missing = [m for m in need if getattr(type(effect), m, None) is getattr(Effect, m, None)
               or not callable(getattr(effect, m, None))]
    if missing:
        raise EffectError(f"register_effect: effect {name!r} does not implement "
                          f"{', '.join(missing)} (needed at stage {effect.stage!r})")
    _ensure_builtins()
    if name in EFFECTS and not replace and EFFECTS[name] is not effect:
        raise EffectError(f"register_effect: an effect called {name!r} is already registered; "
                          "choose another name or pass replace=True")
    EFFECTS[name] = effect
    for lst in (_library, _twin_only):
        if name in lst:
            lst.remove(name)
    (_library if library else _twin_only).append(name)
    return effect


def unregister_effect(name: str) -> None:
    """Remove a registered effect (tests; a plug-in being reloaded)."""
    EFFECTS.pop(name, None)
    for lst in (_library, _twin_only):
        if name in lst:
            lst.remove(name)


def _register_builtin(effects: Iterable[Effect], *, library: bool) -> None:
    for e in effects:
        EFFECTS[e.name] = e
        (_library if library else _twin_only).append(e.name)


def _ensure_builtins() -> None:
    if not _state["builtins"]:
        _state["builtins"] = True
        from . import effects as _effects
        from . import faults as _faults

        _register_builtin(_effects.BUILTIN_LIBRARY, library=True)
        _register_builtin(_faults.BUILTIN_LIBRARY, library=True)
        _register_builtin(_effects.BUILTIN_TWIN_ONLY + _faults.BUILTIN_TWIN_ONLY, library=False)


def load_entry_points(*, force: bool = False) -> list[str]:
    """Register the effects of the ``lightloop.effects`` entry points (once); their names.

    A plug-in that fails to load is an :class:`EffectError` naming the entry point."""
    if _state["entry_points"] and not force:
        return []
    _state["entry_points"] = True
    _ensure_builtins()
    names = []
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
        except Exception as e:  # a broken plug-in names itself, not a traceback
            raise EffectError(f"effect plug-in {ep.name!r} ({ep.value}) in entry-point group "
                              f"{ENTRY_POINT_GROUP!r} failed to load: {type(e).__name__}: {e}") from None
        items = obj if isinstance(obj, (list, tuple)) else [obj]
        for it in items:
            e = register_effect(it, library=getattr(it, "library", True), replace=True)
            names.append(e.name)
    return names


def _ready() -> None:
    _ensure_builtins()
    if not _state["entry_points"]:
        load_entry_points()


def library() -> tuple[str, ...]:
    """The calibrator's candidate effects (built-in, plug-ins, run-time registrations)."""
    _ready()
    return tuple(_library)


def twin_only() -> tuple[str, ...]:
    """Effects the twin can hide that the calibrator must not claim (out of the library)."""
    _ready()
    return tuple(_twin_only)


def get(name: str, *, allow_twin_only: bool = False) -> Effect:
    """The effect called ``name`` (exact names); a clear error otherwise."""
    _ready()
    ok = tuple(_library) + (tuple(_twin_only) if allow_twin_only else ())
    if name not in ok:
        close = difflib.get_close_matches(name, ok, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        where = "" if allow_twin_only or name not in _twin_only else \
            f"{name!r} is twin-only (outside the calibration library); "
        raise EffectError(f"unknown effect {name!r}; {where}{hint}known effects: {', '.join(ok)}")
    return EFFECTS[name]


def effect(name: str) -> Effect:
    """A registered effect by name, twin-only included (internal lookups)."""
    _ready()
    try:
        return EFFECTS[name]
    except KeyError:
        raise EffectError(f"unknown effect {name!r}; known effects: "
                          f"{', '.join(_library + _twin_only)}") from None


def parse_names(text: str | list[str], *, allow_twin_only: bool = False) -> list[str]:
    """'crosstalk,angular_response' -> ['crosstalk', 'angular_response'] (validated, no repeats)."""
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    for n in names:
        get(n, allow_twin_only=allow_twin_only)
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise EffectError(f"effect(s) {dup} listed twice; list each effect once")
    return names


_ensure_builtins()  # the built-in effects are always there (plug-ins load on first lookup)

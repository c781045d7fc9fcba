"""Declarative checks of configuration tables: a schema of fields walked by one reader.

In the manner of scikit-learn's ``_param_validation``: each :class:`Field` of a table says
what its value must be (a constraint: :class:`Number`, :class:`Integer`, :class:`Vector`,
:class:`Text`, :class:`Boolean`, :class:`Id`, or a caller's own), its default, its unit and
its plausibility limit; one :class:`Reader` walks a table against its :class:`Schema` and
raises the caller's error class with a message that names the file, the field and the fix::

    WINDOW = Schema(
        Field("wall", Text(choices=WALLS)),
        Field("size", Vector(2, unit="m", positive=True)),
        Field("transmittance", Number(0, 1), 0.7),
    )
    w = Reader("room.toml", RoomSpecError).read(table, "windows[0]", WINDOW)
    w["size"]   # (1.2, 0.8) in metres, whatever the file's length unit

A new field is one line. Checks that relate several fields (a window must fit its wall)
stay in the caller's code, after the read. Every message has the form
``<file>: field '<table.key>': <what is wrong>; <the fix>``.

Units: a constraint's ``unit`` is named in its messages; one with ``length=True`` is a
length in the file's unit, which the reader converts to metres (``Reader.length_scale``,
0.3048 for a file in feet).
Plausibility limits: a field with ``limit="name"`` is compared with ``Reader.limits[name]``
(a :class:`Limit`: the largest believable value, e.g. a room side of 200 m); a larger value
is refused with the unit and the way to raise the limit (``Limit.override``), so a
millimetre typo is caught before a bake eats the machine.

Pure standard library: this module is on the ground floor and imports nothing of ours but
the error base class.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from .errors import UserError


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: the default of a field that must be given
REQUIRED: Any = _Required()


def is_number(v: Any) -> bool:
    """A real number of the file (a bool is not one, although Python says it is an int)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _g(x: float) -> str:
    return f"{x:g}"


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest known word, or ``""`` when none is close."""
    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


# ---------------------------------------------------------------------------------------
# limits
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Limit:
    """The largest believable value of a quantity (``what``, in ``unit``); ``override`` says
    how a user with a genuinely larger one raises it (e.g. ``[limits] room_side_m = 500``)."""

    maximum: float
    unit: str
    what: str
    override: str

    def message(self, value: float, raw: Any) -> str:
        u = f" {self.unit}" if self.unit else ""
        raw = raw if isinstance(raw, str) else repr(raw)
        return (f"{raw}{u} is more than the plausible maximum {_g(self.maximum)}{u} for "
                f"{self.what}; check the value and its unit, or if it is right, {self.override}")


# ---------------------------------------------------------------------------------------
# constraints
# ---------------------------------------------------------------------------------------
class Constraint:
    """What a value must be. ``check`` returns the value as the program uses it (numbers as
    floats in SI units, lists as tuples) or raises ``reader.err(fld, message)``;
    ``expect`` completes "missing; give ..." when a required field is absent."""

    expect = "a value"

    def check(self, r: "Reader", fld: str, v: Any) -> Any:
        raise NotImplementedError

    def describe(self, r: "Reader") -> str:
        """What to give, in the words of ``r``'s file format."""
        return self.expect


class Number(Constraint):
    """A finite real number in ``[lo, hi]`` (``lo_open``: ``> lo``), in ``unit``; ``length``:
    a length in the file's unit, converted to metres (the bounds are in metres)."""

    expect = "a number"

    def __init__(self, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                 unit: str | None = None, length: bool = False, hint: str = ""):
        self.lo, self.hi, self.lo_open, self.hint = lo, hi, lo_open, hint
        self.length = length
        self.unit = unit or ("m" if length else None)

    def check(self, r: "Reader", fld: str, v: Any) -> float:
        if not is_number(v) or not math.isfinite(v):
            raise r.err(fld, f"expected a finite number, got {v!r}{self.hint}")
        x = float(v) * (r.length_scale if self.length else 1.0)
        u = f" {self.unit}" if self.unit else ""
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            raise r.err(fld, f"must be {'>' if self.lo_open else '>='} {_g(self.lo)}{u}, got {v!r}"
                        f"{self.hint}")
        if self.hi is not None and x > self.hi:
            raise r.err(fld, f"must be <= {_g(self.hi)}{u}, got {v!r}{self.hint}")
        return x


class Integer(Constraint):
    """A whole number (not a bool, not 2.0) in ``[lo, hi]``."""

    expect = "a whole number"

    def __init__(self, lo: int | None = None, hi: int | None = None, *, hint: str = ""):
        self.lo, self.hi, self.hint = lo, hi, hint

    def check(self, r: "Reader", fld: str, v: Any) -> int:
        bad = not isinstance(v, int) or isinstance(v, bool)
        if bad or (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            rng = "" if self.lo is None else f" >= {self.lo}"
            if self.hi is not None:
                rng = f" in [{self.lo}, {self.hi}]" if self.lo is not None else f" <= {self.hi}"
            raise r.err(fld, f"expected a whole number{rng}, got {v!r}{self.hint}")
        return v


class Boolean(Constraint):
    expect = "true or false"

    def __init__(self, hint: str = ""):
        self.hint = hint

    def check(self, r: "Reader", fld: str, v: Any) -> bool:
        if not isinstance(v, bool):
            raise r.err(fld, f"expected true or false, got {v!r}{self.hint}")
        return v


class Text(Constraint):
    """A string, non-empty unless ``allow_empty``, one of ``choices`` when given, accepted by
    ``check_fn`` when given (it returns an error message or ``None``)."""

    expect = "a string"

    def __init__(self, choices: Iterable[str] = (), *, check_fn: Callable[[str], str | None] | None = None,
                 allow_empty: bool = False):
        self.choices = tuple(choices)
        self.check_fn = check_fn
        self.allow_empty = allow_empty

    def check(self, r: "Reader", fld: str, v: Any) -> str:
        if not isinstance(v, str) or not (v or self.allow_empty):
            raise r.err(fld, f"expected a non-empty string, got {v!r}")
        if self.choices and v not in self.choices:
            raise r.err(fld, f"unknown value {v!r}; use one of {list(self.choices)}"
                        + did_you_mean(v, self.choices))
        if self.check_fn is not None:
            msg = self.check_fn(v)
            if msg:
                raise r.err(fld, msg)
        return v


class Vector(Constraint):
    """A list of ``n`` finite numbers in ``unit``, returned as a tuple of floats (``length``:
    converted from the file's length unit to metres); ``positive``: every entry > 0;
    ``nonnegative``: every entry >= 0; ``direction``: not all zero, returned as a unit
    vector."""

    def __init__(self, n: int, *, unit: str | None = None, length: bool = False,
                 positive: bool = False, nonnegative: bool = False, direction: bool = False,
                 what: str = "numbers"):
        self.n, self.positive, self.nonnegative = n, positive, nonnegative
        self.length = length
        self.unit = unit or ("m" if length else None)
        self.direction, self.what = direction, what

    @property
    def expect(self) -> str:  # type: ignore[override]
        return f"a list of {self.n} {self.what}"

    def check(self, r: "Reader", fld: str, v: Any) -> tuple[float, ...]:
        if not isinstance(v, (list, tuple)) or len(v) != self.n:
            raise r.err(fld, f"expected a list of {self.n} {self.what}, got {v!r}")
        if not all(is_number(x) and math.isfinite(x) for x in v):
            raise r.err(fld, f"expected finite numbers, got {v!r}")
        s = r.length_scale if self.length else 1.0
        out = tuple(float(x) * s for x in v)
        if self.positive and min(out) <= 0:
            raise r.err(fld, f"all entries must be > 0, got {v!r}")
        if self.nonnegative and min(out) < 0:
            u = f" {self.unit}" if self.unit else ""
            raise r.err(fld, f"entries must be >= 0{u}, got {list(out)}")
        if self.direction:
            n = math.hypot(*out)
            if n == 0:
                raise r.err(fld, "must be a non-zero direction")
            out = tuple(x / n for x in out)
        return out


class Id(Constraint):
    """A fixture or sensor id: a name. ``strict``: it must be a JSON string already (a
    bundle); otherwise numbers are taken as their text (a room file's ``id = 1``).
    ``path_safe``: no ``/`` or ``\\`` (ids name basis files)."""

    expect = "an id"

    def __init__(self, *, strict: bool = False, path_safe: bool = True):
        self.strict, self.path_safe = strict, path_safe

    def check(self, r: "Reader", fld: str, v: Any) -> str:
        if self.strict and not isinstance(v, str):
            raise r.err(fld, f"expected a non-empty string, got {v!r} (ids are names, e.g. \"F01\")")
        s = str(v)
        if not s.strip() or (self.path_safe and ("/" in s or "\\" in s)):
            sep = " without '/' or '\\'" if self.path_safe else ""
            raise r.err(fld, f"{s!r}: give a non-empty name{sep}, e.g. 'F01'")
        return s


class OneOf(Constraint):
    """Exactly one of ``values`` (compared with ``==``; e.g. a format name or version);
    ``fix`` is appended to the message."""

    def __init__(self, *values: Any, fix: str = ""):
        self.values, self.fix = values, fix

    @property
    def expect(self) -> str:  # type: ignore[override]
        return " or ".join(repr(v) for v in self.values)

    def check(self, r: "Reader", fld: str, v: Any) -> Any:
        if isinstance(v, bool) or not any(type(v) is type(x) and v == x or
                                          (is_number(v) and is_number(x) and v == x)
                                          for x in self.values):
            want = repr(self.values[0]) if len(self.values) == 1 else \
                f"one of {list(self.values)}"
            raise r.err(fld, f"expected {want}, got {v!r}{self.fix}")
        return v


class Array(Constraint):
    """A JSON/TOML array (a list), returned as it is; its entries are the caller's."""

    expect = "a list"

    def check(self, r: "Reader", fld: str, v: Any) -> list:
        if not isinstance(v, list):
            raise r.err(fld, f"expected a list, got {type(v).__name__}")
        return v


class Object(Constraint):
    """A JSON object / TOML table (a dict); ``values_are_objects``: every value is one too.
    ``what`` shows its expected shape and ``fix`` what to do."""

    def __init__(self, what: str = "", *, values_are_objects: bool = False, fix: str = ""):
        self.what, self.values_are_objects, self.fix = what, values_are_objects, fix

    def describe(self, r: "Reader") -> str:
        return f"{r.table_word} {self.what}".rstrip()

    def check(self, r: "Reader", fld: str, v: Any) -> dict:
        if not isinstance(v, dict) or (self.values_are_objects and not all(
                isinstance(x, dict) for x in v.values())):
            raise r.err(fld, f"expected {self.describe(r)}, got {type(v).__name__}{self.fix}")
        return v


class Anything(Constraint):
    """Any value, passed through (for keys whose check lives in the caller's code)."""

    def check(self, r: "Reader", fld: str, v: Any) -> Any:
        return v


# ---------------------------------------------------------------------------------------
# fields and schemas
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Field:
    """One key of a table: its constraint, its default (:data:`REQUIRED`: must be given;
    ``None``: optional, read as ``None``), the fix to name when it is missing, and the
    name of its plausibility limit in ``Reader.limits``."""

    key: str
    check: Constraint
    default: Any = REQUIRED
    missing: str = ""
    limit: str | None = None


class Schema:
    """The fields of one kind of table. ``open``: other keys are allowed (kept by the
    caller, e.g. a bundle fixture's extra keys); otherwise an unknown key is an error with
    the known keys and a "did you mean"."""

    def __init__(self, *fields: Field, open: bool = False):
        self.fields = fields
        self.open = open
        self.keys = tuple(f.key for f in fields)
        if len(set(self.keys)) != len(self.keys):
            raise ValueError(f"schema lists a key twice: {self.keys}")

    def __iter__(self):
        return iter(self.fields)

    def __getitem__(self, key: str) -> Field:
        return next(f for f in self.fields if f.key == key)

    def with_fields(self, *fields: Field) -> "Schema":
        """A copy with more fields (or fields replaced by key)."""
        new = {f.key: f for f in fields}
        kept = tuple(f for f in self.fields if f.key not in new)
        return Schema(*kept, *fields, open=self.open)


def join(a: str, b: str | int) -> str:
    """The dotted name of key ``b`` in table ``a`` (``a[b]`` for an index)."""
    if isinstance(b, int):
        return f"{a}[{b}]"
    return f"{a}.{b}" if a else b


class Reader:
    """Reads tables of one file against schemas; every error names ``src`` and the field.

    ``error``: the caller's :class:`~.errors.UserError` subclass; ``length_scale``: metres
    per length unit of the file (0.3048 for a file in feet); ``limits``: limit name ->
    :class:`Limit`; ``table``: what the file calls a table ("a table" in TOML, "an object"
    in JSON).
    """

    def __init__(self, src: str, error: type[UserError] = UserError, *,
                 length_scale: float = 1.0, limits: dict[str, Limit] | None = None,
                 table: str = "a table"):
        self.table_word = table
        self.src = src
        self.error = error
        self.length_scale = length_scale
        self.limits = dict(limits or {})

    def err(self, fld: str, msg: str) -> UserError:
        return self.error(f"{self.src}: field '{fld}': {msg}")

    # ---- tables -------------------------------------------------------------------------
    def table(self, d: dict, where: str, key: str, *, required: bool = False) -> dict:
        """The sub-table ``d[key]`` (``{}`` when absent and not required)."""
        v = d.get(key)
        name = join(where, key)
        if v is None:
            if required:
                raise self.err(name, f"missing; add a [{name}] table")
            return {}
        if not isinstance(v, dict):
            raise self.err(name, f"expected {self.table_word}, got {type(v).__name__}")
        return v

    def tables(self, d: dict, where: str, key: str, *, hint: str = "") -> list[dict]:
        """The array of tables ``d[key]`` (``[[key]]`` in TOML; ``[]`` when absent); each
        entry must be a table."""
        v = d.get(key, [])
        name = join(where, key)
        if not isinstance(v, list):
            raise self.err(name, f"expected an array (e.g. [[{key}]] tables), got "
                           f"{type(v).__name__}")
        for i, x in enumerate(v):
            if not isinstance(x, dict):
                raise self.err(f"{name}[{i}]", f"expected {self.table_word}{hint}")
        return v

    def unknown(self, d: dict, where: str, known: Iterable[str]) -> None:
        """Refuse keys of ``d`` outside ``known``, with a "did you mean"."""
        known = set(known)
        extra = sorted(set(map(str, d)) - known)
        if extra:
            raise self.err(join(where, extra[0]), f"unknown key; known keys here: {sorted(known)}"
                           + did_you_mean(extra[0], known))

    # ---- values -------------------------------------------------------------------------
    def value(self, d: dict, where: str, f: Field) -> Any:
        """The value of field ``f`` in table ``d`` (its default when absent), checked."""
        name = join(where, f.key)
        if f.key not in d or d[f.key] is None and f.default is None:
            if f.default is REQUIRED:
                raise self.err(name, f.missing or f"missing; give {f.check.describe(self)}")
            return f.default
        v = f.check.check(self, name, d[f.key])
        if f.limit is not None:
            self.check_limit(name, f.limit, v, d[f.key])
        return v

    def check_limit(self, name: str, limit: str, value: Any, raw: Any = None) -> None:
        """Refuse a value (a number, or a vector: its largest entry) above ``limits[limit]``."""
        lim = self.limits.get(limit)
        if lim is None:
            return
        x = max(abs(v) for v in value) if isinstance(value, (tuple, list)) else abs(value)
        if x > lim.maximum:
            raise self.err(name, lim.message(x, value if raw is None else raw))

    def read(self, d: dict, where: str, schema: Schema, *, also: Iterable[str] = ()) -> dict[str, Any]:
        """Every field of ``schema`` from table ``d``, checked, defaults filled in.

        ``also``: further keys allowed in ``d`` that the caller reads itself.
        """
        if not isinstance(d, dict):
            raise self.err(where, f"expected {self.table_word}, got {type(d).__name__}")
        if not schema.open:
            self.unknown(d, where, set(schema.keys) | set(also))
        return {f.key: self.value(d, where, f) for f in schema}


def unique_ids(r: Reader, where: str, ids: list[str]) -> None:
    """Refuse ids listed more than once (every fixture and sensor id names one thing)."""
    dup = sorted({x for x in ids if ids.count(x) > 1})
    if dup:
        raise r.err(where, f"duplicate ids {dup}; every id must be unique")


def check_pairs(r: Reader, where: str, pairs: Any, known: set[str]) -> list[tuple[str, str]]:
    """An adjacency list: ``[[id, id], ...]`` of known, distinct ids (order kept)."""
    out = []
    for i, pair in enumerate(pairs):
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise r.err(f"{where}[{i}]", f"expected [fixture_id, fixture_id], got {pair!r}")
        a, b = str(pair[0]), str(pair[1])
        for x in (a, b):
            if x not in known:
                raise r.err(f"{where}[{i}]", f"unknown fixture id {x!r}" + did_you_mean(x, known))
        if a == b:
            raise r.err(f"{where}[{i}]", f"a fixture cannot neighbour itself ({a!r})")
        out.append((a, b))
    return out


__all__ = ["REQUIRED", "Limit", "Constraint", "Number", "Integer", "Boolean", "Text", "Vector",
           "Id", "OneOf", "Array", "Object", "Anything", "Field", "Schema", "Reader", "join", "is_number", "did_you_mean",
           "unique_ids", "check_pairs"]

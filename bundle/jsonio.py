"""JSON out and TOML in, written once: NumPy values to JSON, and user TOML files read with
errors that name the file.

``json`` knows dicts, lists, str, int, float, bool and None. The controller's summaries and
the demo's records also hold NumPy arrays and scalars, tuples, paths and, now and then, a
NaN or an infinity (an energy figure over an empty window). :func:`jsonable` turns all of
them into plain JSON values:

* arrays -> nested lists, NumPy scalars -> Python ``int``/``float``/``bool``;
* a float that is not finite -> ``None`` (``null``): JSON has no NaN, and ``null`` is
  what a reader of any language takes for "no value";
* a tuple -> a list, dict keys -> ``str``, a ``pathlib.Path`` -> its text;
* anything else is refused (``TypeError`` naming the type), so a value that cannot be read
  back is never written.

:func:`read_toml` reads a file the user wrote (a scenario, a room spec) and turns the two
ways it can be unreadable -- not TOML, not UTF-8 -- into the caller's error class, with the
file, the place and the fix in the message.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path, PurePath
from typing import Any

import numpy as np


def jsonable(x: Any) -> Any:
    """``x`` with every NumPy value, tuple, path and non-finite float made plain JSON."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, PurePath):
        return str(x)
    raise TypeError(f"cannot write a {type(x).__name__} as JSON: {x!r}")


def dumps(x: Any, *, indent: int | None = 1) -> str:
    """``json.dumps(jsonable(x))`` with a final newline (files end in one)."""
    return json.dumps(jsonable(x), indent=indent, allow_nan=False) + "\n"


def read_toml(path: str | Path, error: type[Exception]) -> dict[str, Any]:
    """The TOML file ``path`` as a dict; ``error(message)`` when it is not TOML or not UTF-8."""
    p = Path(path)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise error(f"{p}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{p}: not UTF-8 text (byte {e.start}); save it as UTF-8 TOML") from None

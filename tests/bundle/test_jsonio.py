"""bundle.jsonio: NumPy values to JSON that any reader parses, and TOML read with clear errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from lightloop.bundle import UserError, json_dumps, jsonable, read_toml


def test_numpy_values_become_plain_json():
    x = {1: np.float32(0.5), "a": np.arange(3), "b": (np.int64(2), np.bool_(True)),
         "c": [np.nan, np.inf, -np.inf, 1.5], "p": Path("out") / "x", "n": None, "s": "t"}
    got = jsonable(x)
    assert got == {"1": 0.5, "a": [0, 1, 2], "b": [2, True], "c": [None, None, None, 1.5],
                   "p": "out/x", "n": None, "s": "t"}
    assert type(got["b"][0]) is int and type(got["b"][1]) is bool
    text = json_dumps(x)
    assert text.endswith("\n") and json.loads(text) == got   # strict JSON: no NaN tokens
    assert "NaN" not in text and "Infinity" not in text


def test_values_json_cannot_hold_are_refused():
    with pytest.raises(TypeError, match="complex"):
        jsonable({"z": 1j})


class _Err(UserError):
    pass


def test_read_toml_names_the_file_and_the_fix(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('a = 1\n[b]\nc = "x"\n')
    assert read_toml(p, _Err) == {"a": 1, "b": {"c": "x"}}
    p.write_text("a = \n")
    with pytest.raises(_Err, match=r"s\.toml: not valid TOML"):
        read_toml(p, _Err)
    p.write_bytes(b'a = "\xff"\n')
    with pytest.raises(_Err, match=r"s\.toml: not UTF-8 text \(byte 5\); save it as UTF-8"):
        read_toml(p, _Err)

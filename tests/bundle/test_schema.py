"""The declarative reader (bundle/schema.py): one schema of fields walked by one reader."""

from __future__ import annotations

import pytest

from lightloop.bundle.errors import UserError
from lightloop.bundle.schema import (REQUIRED, Boolean, Field, Integer, Limit, Number, Reader,
                                     Schema, Text, Vector)


class SpecError(UserError):
    pass


LAMP = Schema(
    Field("kind", Text(("panel", "can"))),
    Field("size", Vector(2, length=True, positive=True)),
    Field("lumens", Number(0, lo_open=True, unit="lm"), limit="lumens"),
    Field("dimmable", Boolean(), True),
    Field("count", Integer(1), 1),
)
LIMITS = {"lumens": Limit(1e6, "lm", "a lamp's flux", "raise [limits] lumens")}


def _read(table, schema=LAMP, **kw):
    return Reader("lamp.toml", SpecError, limits=LIMITS, **kw).read(table, "lamp", schema)


def test_defaults_are_filled_and_lengths_converted_to_metres():
    got = _read({"kind": "can", "size": [1, 2], "lumens": 800}, length_scale=0.3048)
    assert got == {"kind": "can", "size": (0.3048, 0.6096), "lumens": 800.0, "dimmable": True,
                   "count": 1}


@pytest.mark.parametrize("table, field, words", [
    ({"size": [1, 1], "lumens": 1}, "lamp.kind", "missing; give a string"),
    ({"kind": "spot", "size": [1, 1], "lumens": 1}, "lamp.kind", "use one of ['panel', 'can']"),
    ({"kind": "can", "size": [1, 0], "lumens": 1}, "lamp.size", "> 0"),
    ({"kind": "can", "size": [1, 1], "lumens": float("nan")}, "lamp.lumens", "finite number"),
    ({"kind": "can", "size": [1, 1], "lumens": 0}, "lamp.lumens", "must be > 0 lm"),
    ({"kind": "can", "size": [1, 1], "lumens": True}, "lamp.lumens", "finite number"),
    ({"kind": "can", "size": [1, 1], "lumens": 1, "count": 2.0}, "lamp.count", "whole number"),
    ({"kind": "can", "size": [1, 1], "lumens": 1, "dimmable": "yes"}, "lamp.dimmable", "true or false"),
])
def test_every_refusal_names_the_file_the_field_and_what_to_give(table, field, words):
    with pytest.raises(SpecError) as ei:
        _read(table)
    msg = str(ei.value)
    assert msg.startswith(f"lamp.toml: field '{field}': ") and words in msg, msg


def test_an_unknown_key_lists_the_known_ones_and_the_closest():
    with pytest.raises(SpecError, match=r"field 'lamp.lumen': unknown key; known keys here: "
                                        r"\[.*\]; did you mean 'lumens'\?"):
        _read({"kind": "can", "size": [1, 1], "lumen": 10})


def test_a_value_over_its_plausibility_limit_names_the_unit_and_the_override():
    with pytest.raises(SpecError) as ei:
        _read({"kind": "can", "size": [1, 1], "lumens": 1e300})
    msg = str(ei.value)
    assert "'lamp.lumens'" in msg and "1e+300 lm" in msg and "1e+06 lm" in msg
    assert "raise [limits] lumens" in msg


def test_a_new_field_is_one_line():
    schema = LAMP.with_fields(Field("cct_k", Number(1000, 20000, unit="K"), REQUIRED))
    assert _read({"kind": "can", "size": [1, 1], "lumens": 5, "cct_k": 3000}, schema)["cct_k"] == 3000
    with pytest.raises(SpecError, match=r"'lamp.cct_k': must be <= 20000 K"):
        _read({"kind": "can", "size": [1, 1], "lumens": 5, "cct_k": 1e5}, schema)
    with pytest.raises(SpecError, match=r"'lamp.cct_k': unknown key"):
        _read({"kind": "can", "size": [1, 1], "lumens": 5, "cct_k": 3000})


def test_a_direction_is_returned_as_a_unit_vector_and_zero_is_refused():
    s = Schema(Field("aim", Vector(3, direction=True)))
    r = Reader("f", SpecError)
    assert r.read({"aim": [0, 3, 4]}, "x", s)["aim"] == pytest.approx((0, 0.6, 0.8))
    with pytest.raises(SpecError, match="non-zero direction"):
        r.read({"aim": [0, 0, 0]}, "x", s)

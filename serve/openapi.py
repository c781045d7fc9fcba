"""The request and response schemas the OpenAPI document shows, and its regeneration.

The handlers read their JSON bodies themselves (so every bad body gets the bench's own
message, not a generic validation error); these schemas are what the generated document
(``GET /openapi.json``, and the committed ``docs/serve-openapi.json``) says of them.
Regenerate the committed copy with ``python -m lightloop.serve.openapi`` (a test checks
that doing so changes nothing).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

NUM = {"type": "number"}


def _body(props: dict, required: list[str], example: dict, extra: bool = False) -> dict:
    schema = {"type": "object", "properties": props, "required": required}
    if extra:
        schema["additionalProperties"] = extra
    return {"required": True, "content": {"application/json": {"schema": schema, "example": example}}}


BODIES = {
    "initialize": _body({"start_time": {**NUM, "description": "seconds since the test case's first "
                                                             "daylight time"},
                         "warmup_period": {**NUM, "description": "seconds of the baseline law "
                                                                 "before start_time (not recorded)"}},
                        ["start_time", "warmup_period"], {"start_time": 28800, "warmup_period": 0}),
    "step": _body({"step": {**NUM, "description": "communication step in seconds (> 0)"}},
                  ["step"], {"step": 600}),
    "scenario": _body({
        "time_period": {"type": "string", "description": "\"day\", \"working_hours\" or "
                                                         "\"HH:MM-HH:MM\" (restarts the run there)"},
        "date": {"type": "string", "description": "YYYY-MM-DD; only the bundle's own day until "
                                                  "annual weather exists"},
        "weather": {"type": "string", "nullable": True, "description": "reserved for annual "
                                                                        "weather (must be null)"},
        "noise_std": {**NUM, "description": "sensor noise std in reading units"},
        "seed": {"type": "integer", "nullable": True},
        "sensor_effects": {"type": "string", "enum": ["on", "off"]},
        "daylight": {"type": "string", "enum": ["on", "off"]},
        "daylight_readings": {"type": "string", "enum": ["on", "off"]},
        "below_fraction": {**NUM, "description": "fraction of the setpoint for the hours_below KPI"},
    }, [], {"time_period": "working_hours", "noise_std": 0.002, "seed": 1}),
    "forecast": _body({"point_names": {"type": "array", "items": {"type": "string"}},
                       "horizon": {**NUM, "description": "seconds ahead"},
                       "interval": {**NUM, "description": "seconds between points"}},
                      ["point_names", "horizon", "interval"],
                      {"point_names": ["S01_r_d"], "horizon": 3600, "interval": 600}),
    "results": _body({"point_names": {"type": "array", "items": {"type": "string"}},
                      "start_time": NUM, "final_time": NUM},
                     ["point_names", "start_time", "final_time"],
                     {"point_names": ["P_el_y", "S01_r_y"], "start_time": 0, "final_time": 86400}),
    "advance": {"required": False, "content": {"application/json": {
        "schema": {"type": "object", "description": "<fixture>_<r|g|b>_u: number in [0, 1]; "
                                                    "<fixture>_<r|g|b>_activate: 0 or 1",
                   "additionalProperties": {"oneOf": [NUM, {"type": "boolean"}]}},
        "example": {"F01_r_u": 0.5, "F01_r_activate": 1}}}},
}

_ENVELOPE = {"type": "object", "required": ["status", "message", "payload"],
             "properties": {"status": {"type": "integer", "description": "the HTTP status"},
                            "message": {"type": "string", "description": "what happened; for an "
                                        "error, the input at fault and the fix"},
                            "payload": {"description": "the data (null on errors)"}}}
RESPONSES = {
    200: {"description": "done", "content": {"application/json": {"schema": _ENVELOPE}}},
    400: {"description": "bad input: the message names it and the fix",
          "content": {"application/json": {"schema": _ENVELOPE}}},
    401: {"description": "missing or wrong bearer token (servers started with --token-file)"},
    404: {"description": "unknown test run"},
    410: {"description": "the test run was stopped or expired"},
}


def describe() -> str:
    return ("A lighting-control test bench in the style of IBPSA's BOPTEST: a GI-rendered room "
            "(a lightloop bundle) with daylight and sensor models behind BOPTEST's routes. "
            "Select a test case, initialize, then advance with inputs <fixture>_<r|g|b>_u (and "
            "_activate) and read the measurements <sensor>_<r|g|b>_y. See docs/serve.md.")


def openapi_document() -> dict:
    """The OpenAPI document of the app (independent of the test cases served)."""
    from .app import create_app

    return create_app({}).openapi()


def render() -> str:
    return json.dumps(openapi_document(), indent=1, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    from ..bundle import atomic_write_text

    root = Path(__file__).resolve().parents[1]
    out = Path(argv[0]) if argv else root / "docs" / "serve-openapi.json"
    atomic_write_text(out, render())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))

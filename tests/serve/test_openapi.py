"""The committed OpenAPI document is the one the app generates (regenerate it with
``python -m lightloop.serve.openapi`` after changing a route)."""

from __future__ import annotations

import json
from pathlib import Path

from lightloop.serve.openapi import render

DOC = Path(__file__).resolve().parents[2] / "docs" / "serve-openapi.json"


def test_committed_openapi_matches_the_app():
    assert DOC.read_text(encoding="utf-8") == render(), (
        "docs/serve-openapi.json is stale: run python -m lightloop.serve.openapi")


def test_the_document_has_boptests_routes_and_bodies():
    doc = json.loads(DOC.read_text(encoding="utf-8"))
    paths = doc["paths"]
    for route, method in [("/testcases/{testcase_name}/select", "post"),
                          ("/initialize/{testid}", "put"), ("/advance/{testid}", "post"),
                          ("/inputs/{testid}", "get"), ("/measurements/{testid}", "get"),
                          ("/step/{testid}", "put"), ("/step/{testid}", "get"),
                          ("/scenario/{testid}", "put"), ("/forecast/{testid}", "put"),
                          ("/kpi/{testid}", "get"), ("/results/{testid}", "put"),
                          ("/stop/{testid}", "put"), ("/forecast_points/{testid}", "get")]:
        assert method in paths[route], route
    body = paths["/initialize/{testid}"]["put"]["requestBody"]["content"]["application/json"]
    assert body["schema"]["required"] == ["start_time", "warmup_period"]

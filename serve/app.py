"""The HTTP face of the bench: a FastAPI (ASGI) app with BOPTEST's routes and payloads.

Every answer is ``{"status": <int>, "message": <str>, "payload": <data>}`` with that HTTP
status (``POST /testcases/{name}/select`` answers ``{"testid": ...}`` and ``GET
/testcases`` a list, as BOPTEST's service does). Handlers are thin: they read and check
the JSON body, call one method of :class:`.testrun.TestRun` (pure, tested without HTTP),
and encode the result. A :class:`.errors.RequestError` becomes its 4xx answer; anything
else becomes a 500 answer and is logged; the server never dies on a request.

The app runs on one event loop (uvicorn, one worker) and its handlers never wait, so
requests are served one at a time: a run is never touched by two requests at once. An
advance costs one plant reading and one law update per tick it crosses (microseconds on a
60-fixture room), so a long step blocks the loop only for as long as it takes.

A pure-ASGI middleware checks the bearer token (when the server has one) and adds a
``Server-Timing: app;dur=<ms>, cpu;dur=<ms>`` header to every answer: the wall time from
the request's arrival to the answer's start (what the load benchmark reports as
server-side latency) and the CPU time the server's thread spent on it in that time (on a
shared machine the difference is time the process waited for a core).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import math
import time

import orjson
from contextlib import asynccontextmanager
from typing import Any, Callable

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from .. import __version__
from .errors import RequestError
from .openapi import BODIES, RESPONSES, describe
from .registry import Limits, Registry
from .testcase import TestCase

log = logging.getLogger("lightloop.serve")


def _clean(x: Any) -> Any:
    """NaN and infinities to None (JSON has no such numbers), recursively."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def json_response(obj: Any, status: int = 200, headers: dict | None = None) -> Response:
    """``obj`` as JSON; orjson writes each float's shortest repr that reads back exactly
    (a state payload is ~1,000 numbers: 10x faster than the standard library), and NaN or
    infinities as null."""
    try:
        body = orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:  # something orjson does not know: plain Python
        body = json.dumps(_clean(obj), allow_nan=False, separators=(",", ":"),
                          default=float).encode()
    return Response(body, status_code=status, media_type="application/json", headers=headers)


def reply(status: int, message: str, payload: Any = None, headers: dict | None = None) -> Response:
    return json_response({"status": status, "message": message, "payload": payload}, status,
                         headers)


class BenchMiddleware:
    """Bearer-token check and the ``Server-Timing`` header (see module docstring)."""

    def __init__(self, app, token: str | None):
        self.app = app
        self.token = token.encode() if token else None

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0, c0 = time.perf_counter(), time.thread_time()
        if self.token is not None:
            got = dict(scope.get("headers") or []).get(b"authorization", b"")
            if not hmac.compare_digest(got, b"Bearer " + self.token):
                resp = reply(401, "missing or wrong token: send the header 'Authorization: Bearer "
                                  "<token>' with the token in the server's --token-file",
                             headers={"WWW-Authenticate": "Bearer"})
                return await resp(scope, receive, send)

        async def timed_send(message):
            if message["type"] == "http.response.start":
                ms = (time.perf_counter() - t0) * 1e3
                cpu = (time.thread_time() - c0) * 1e3
                message = dict(message)
                message["headers"] = list(message.get("headers", [])) + [
                    (b"server-timing", f"app;dur={ms:.3f}, cpu;dur={cpu:.3f}".encode())]
            await send(message)

        return await self.app(scope, receive, timed_send)


async def read_json(request: Request, limit: int, *, required: bool) -> dict:
    """The request's JSON object body (``{}`` when empty and not required)."""
    ctype = request.headers.get("content-type", "")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise RequestError(f"the body is larger than {limit} bytes, the server's limit; send "
                               "only the points you set", status=413)
        chunks.append(chunk)
    raw = b"".join(chunks)
    if not raw.strip():
        if required:
            raise RequestError("the body is empty; send a JSON object (see GET /docs for this "
                               "route's fields)")
        return {}
    form = "application/x-www-form-urlencoded" in ctype or "multipart/form-data" in ctype
    if form and not raw.lstrip().startswith(b"{"):  # curl -d '{...}' labels JSON as a form
        raise RequestError("the body is form data; send JSON with the header 'Content-Type: "
                           "application/json' (e.g. requests.put(url, json={...}), curl "
                           "-H 'Content-Type: application/json' -d '{...}')", status=415)
    try:
        body = json.loads(raw)
    except json.JSONDecodeError as e:
        raise RequestError(f"the body is not valid JSON ({e.msg} at line {e.lineno} column "
                           f"{e.colno}); send a JSON object such as {{\"step\": 600}}") from None
    except (UnicodeDecodeError, RecursionError, ValueError) as e:
        raise RequestError(f"the body cannot be read as JSON ({type(e).__name__}); send UTF-8 "
                           "JSON text") from None
    if not isinstance(body, dict):
        raise RequestError(f"the body is a JSON {type(body).__name__}, not an object; send "
                           "{\"name\": value, ...}")
    return body


def create_app(cases: dict[str, TestCase] | None = None, *, token: str | None = None,
               limits: Limits = Limits(), sweep_every_s: float = 30.0) -> FastAPI:
    """The bench app serving ``cases`` (name -> :class:`.testcase.TestCase`)."""
    reg = Registry(cases or {}, limits)

    @asynccontextmanager
    async def lifespan(app):
        async def sweeper():
            while True:
                await asyncio.sleep(sweep_every_s)
                reg.sweep()
        task = asyncio.create_task(sweeper())
        try:
            yield
        finally:
            task.cancel()

    app = FastAPI(title="lightloop bench", version=__version__, lifespan=lifespan,
                  description=describe(), redoc_url=None)
    app.state.registry = reg

    def internal_error(request: Request, e: Exception) -> Response:
        log.exception("internal error on %s %s", request.method, request.url.path)
        return reply(500, f"internal error ({type(e).__name__}: {e}); the test run is unchanged "
                          "where the error came before any change; please report it")

    async def handle(request: Request, action: Callable, *, body: bool | str = False,
                     run_id: str | None = None, arrival: bool = False,
                     starts_clock: bool = False) -> Response:
        """Read the body, call ``action(run, body[, arrival time])``, answer; every error
        becomes its answer. ``starts_clock``: the answer starts the client controller's
        time (the ``ctrl_time`` KPIs: until its next advance arrives)."""
        t_arrival = time.perf_counter()
        try:
            data = await read_json(request, limits.max_body_bytes, required=body == "required") \
                if body else None
            run = reg.get(run_id) if run_id is not None else None
            args = [a for a in (run, data) if a is not None] + ([t_arrival] if arrival else [])
            message, payload = action(*args)
            resp = reply(200, message, payload)
            if run is not None and starts_clock:
                run.mark_response()
            return resp
        except RequestError as e:
            return reply(e.status, str(e))
        except Exception as e:  # never die on a request
            return internal_error(request, e)

    T_MAN, T_SET, T_EXE = "Test Management", "Test Setup", "Test Execution"

    def route(method: str, path: str, tag: str, summary: str, body_key: str | None = None):
        extra = {"requestBody": BODIES[body_key]} if body_key else None
        return getattr(app, method)(path, tags=[tag], summary=summary, openapi_extra=extra,
                                    responses=RESPONSES, response_model=None)

    @route("get", "/version", T_MAN, "The bench's version")
    async def version(request: Request):
        return await handle(request, lambda: ("Queried the version number successfully.",
                                              {"version": __version__}))

    @app.get("/testcases", tags=[T_MAN], summary="The test cases this server offers",
             response_model=None)
    async def testcases():
        return json_response([{"testcaseid": n, "description": c.description, "room": c.bundle.room}
                              for n, c in reg.cases.items()])

    @app.post("/testcases/{testcase_name}/select", tags=[T_MAN],
              summary="Start a new test run of a test case; answers {\"testid\": ...}",
              response_model=None)
    async def select(testcase_name: str, request: Request):
        try:
            return json_response({"testid": reg.select(testcase_name)})
        except RequestError as e:
            return reply(e.status, str(e))
        except Exception as e:
            return internal_error(request, e)

    @route("get", "/name/{testid}", T_MAN, "The test case's name, room and bundle")
    async def name(testid: str, request: Request):
        return await handle(request, lambda r: ("Queried the name of the test case successfully.",
                                                {"name": r.case.name, "room": r.case.bundle.room,
                                                 "bundle": r.case.bundle_spec}), run_id=testid)

    @route("get", "/status/{testid}", T_MAN, "The test run's status (Running)")
    async def status(testid: str, request: Request):
        return await handle(request, lambda r: ("Queried the status successfully.", "Running"),
                            run_id=testid)

    @route("put", "/stop/{testid}", T_MAN, "End a test run and free its memory")
    async def stop(testid: str, request: Request):
        try:
            reg.stop(testid)
            return reply(200, f"Test run {testid} stopped.", None)
        except RequestError as e:
            return reply(e.status, str(e))
        except Exception as e:
            return internal_error(request, e)

    @route("put", "/initialize/{testid}", T_SET,
           "Restart the run at start_time after warmup_period s of the baseline law", "initialize")
    async def initialize(testid: str, request: Request):
        return await handle(request, lambda r, b: r.initialize(b), body="required", run_id=testid,
                            starts_clock=True)

    @route("get", "/step/{testid}", T_SET, "The communication step (s)")
    async def get_step(testid: str, request: Request):
        return await handle(request, lambda r: r.get_step(), run_id=testid)

    @route("put", "/step/{testid}", T_SET, "Set the communication step (s)", "step")
    async def set_step(testid: str, request: Request):
        return await handle(request, lambda r, b: r.set_step(b), body="required", run_id=testid)

    @route("get", "/scenario/{testid}", T_SET, "The run's scenario settings and baseline law")
    async def get_scenario(testid: str, request: Request):
        return await handle(request, lambda r: r.get_scenario(), run_id=testid)

    @route("put", "/scenario/{testid}", T_SET,
           "Change the scenario (period, noise, effects, daylight); restarts the run", "scenario")
    async def set_scenario(testid: str, request: Request):
        return await handle(request, lambda r, b: r.set_scenario(b), body="required",
                            run_id=testid, starts_clock=True)

    @route("get", "/inputs/{testid}", T_MAN, "Input points (F_c_u, F_c_activate) and metadata")
    async def inputs(testid: str, request: Request):
        return await handle(request, lambda r: r.inputs(), run_id=testid)

    @route("get", "/measurements/{testid}", T_MAN, "Measurement points and metadata")
    async def measurements(testid: str, request: Request):
        return await handle(request, lambda r: r.measurements(), run_id=testid)

    @route("get", "/forecast_points/{testid}", T_MAN, "Forecast points (daylight terms)")
    async def forecast_points(testid: str, request: Request):
        return await handle(request, lambda r: r.forecast_points(), run_id=testid)

    @route("put", "/forecast/{testid}", T_EXE, "The daylight terms ahead of the run's time", "forecast")
    async def forecast(testid: str, request: Request):
        return await handle(request, lambda r, b: r.forecast(b, limits.max_forecast_points),
                            body="required", run_id=testid)

    @route("post", "/advance/{testid}", T_EXE,
           "Apply the inputs for one step and answer the measurements at its end", "advance")
    async def advance(testid: str, request: Request):
        return await handle(request, lambda r, b, t: r.advance(b, t), body=True, run_id=testid,
                            arrival=True, starts_clock=True)

    @route("put", "/results/{testid}", T_EXE, "Time series of chosen points", "results")
    async def results(testid: str, request: Request):
        return await handle(request, lambda r, b: r.results(b), body="required", run_id=testid)

    @route("get", "/kpi/{testid}", T_EXE, "The run's KPIs so far")
    async def kpi(testid: str, request: Request):
        return await handle(request, lambda r: r.kpis(), run_id=testid)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        if exc.status_code == 404:
            msg = (f"no route {request.method} {request.url.path}; the routes are BOPTEST's "
                   "(GET /docs lists them)")
        elif exc.status_code == 405:
            msg = (f"{request.method} is not allowed on {request.url.path}; GET /docs shows "
                   "each route's method")
        else:
            msg = str(exc.detail)
        return reply(exc.status_code, msg)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        return reply(400, f"bad request: {exc.errors()[:1]}")

    generated = app.openapi

    def openapi() -> dict:
        """FastAPI's document without its 422 answers: bad input here is a 400."""
        doc = generated()
        for ops in doc.get("paths", {}).values():
            for op in ops.values():
                op.get("responses", {}).pop("422", None)
        for name in ("HTTPValidationError", "ValidationError"):
            doc.get("components", {}).get("schemas", {}).pop(name, None)
        return doc

    app.openapi = openapi
    return ASGIApp(app, BenchMiddleware(app, token))


class ASGIApp:
    """The FastAPI app wrapped in :class:`BenchMiddleware`, with the app's attributes."""

    def __init__(self, fastapi_app: FastAPI, wrapped):
        self.fastapi = fastapi_app
        self._wrapped = wrapped

    async def __call__(self, scope, receive, send):
        await self._wrapped(scope, receive, send)

    def openapi(self) -> dict:
        return self.fastapi.openapi()

    @property
    def registry(self) -> Registry:
        return self.fastapi.state.registry

"""A small Python client for the lightloop bench (and, in its calls, for BOPTEST).

Needs only ``httpx`` and the standard library (no lightloop), so it can be copied beside
anyone's controller. Each method is one route of docs/serve.md and returns the answer's
``payload``; an answer other than 200 raises :class:`BenchClientError` with the server's
message (which names the input at fault and the fix)::

    with BenchClient("http://127.0.0.1:5000") as c:
        run = c.select("conference-60")              # a TestRunClient for one testid
        y = run.initialize(start_time=0, warmup_period=0)
        run.set_step(600)
        while y:
            y = run.advance({"F01_r_u": 0.4, "F01_r_activate": 1})
        print(run.kpi())
        run.stop()
"""

from __future__ import annotations

from typing import Any

import httpx


class BenchClientError(RuntimeError):
    """A bench answer other than 200: ``status`` and the server's ``message``."""

    def __init__(self, status: int, message: str, route: str):
        super().__init__(f"{route}: HTTP {status}: {message}")
        self.status, self.message, self.route = status, message, route


class BenchClient:
    """The server: test cases and selection. ``token``: the bearer token, if it has one."""

    def __init__(self, base_url: str, *, token: str | None = None, timeout: float = 60.0,
                 http: httpx.Client | None = None):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = http or httpx.Client(base_url=base_url.rstrip("/"), headers=headers,
                                         timeout=timeout)

    def __enter__(self) -> "BenchClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def call(self, method: str, route: str, body: dict | None = None, *, envelope: bool = True) -> Any:
        r = self.http.request(method, route, json=body) if body is not None else \
            self.http.request(method, route)
        try:
            data = r.json()
        except ValueError:
            raise BenchClientError(r.status_code, r.text[:300], route) from None
        if r.status_code != 200:
            msg = data.get("message", r.text[:300]) if isinstance(data, dict) else r.text[:300]
            raise BenchClientError(r.status_code, msg, route)
        return data["payload"] if envelope else data

    def version(self) -> str:
        return self.call("GET", "/version")["version"]

    def testcases(self) -> list[dict]:
        return self.call("GET", "/testcases", envelope=False)

    def select(self, testcase: str) -> "TestRunClient":
        testid = self.call("POST", f"/testcases/{testcase}/select", envelope=False)["testid"]
        return TestRunClient(self, testid)


class TestRunClient:
    """One test run (one ``testid``) on a :class:`BenchClient`'s server."""

    __test__ = False  # not a pytest class

    def __init__(self, client: BenchClient, testid: str):
        self.client, self.testid = client, testid

    def _c(self, method: str, route: str, body: dict | None = None) -> Any:
        return self.client.call(method, f"/{route}/{self.testid}", body)

    def name(self) -> dict:
        return self._c("GET", "name")

    def initialize(self, start_time: float = 0.0, warmup_period: float = 0.0) -> dict:
        return self._c("PUT", "initialize", {"start_time": start_time, "warmup_period": warmup_period})

    def get_step(self) -> float:
        return self._c("GET", "step")

    def set_step(self, step: float) -> dict:
        return self._c("PUT", "step", {"step": step})

    def scenario(self) -> dict:
        return self._c("GET", "scenario")

    def set_scenario(self, **settings) -> dict:
        return self._c("PUT", "scenario", settings)

    def inputs(self) -> dict:
        return self._c("GET", "inputs")

    def measurements(self) -> dict:
        return self._c("GET", "measurements")

    def forecast_points(self) -> dict:
        return self._c("GET", "forecast_points")

    def forecast(self, point_names: list[str], horizon: float, interval: float) -> dict:
        return self._c("PUT", "forecast", {"point_names": list(point_names), "horizon": horizon,
                                           "interval": interval})

    def advance(self, inputs: dict | None = None) -> dict:
        """The measurements at the step's end; ``{}`` once the test period is over."""
        return self._c("POST", "advance", inputs or {})

    def results(self, point_names: list[str], start_time: float, final_time: float) -> dict:
        return self._c("PUT", "results", {"point_names": list(point_names),
                                          "start_time": start_time, "final_time": final_time})

    def kpi(self) -> dict:
        return self._c("GET", "kpi")

    def stop(self) -> None:
        self._c("PUT", "stop")

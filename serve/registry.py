"""The server's test runs: selection, lookup, stop, idle expiry and the limits.

Each ``POST /testcases/{name}/select`` makes a new :class:`.testrun.TestRun` with its own
plant, random generator, baseline law state and history, under a fresh random ``testid``
(a UUID4): two clients on the same test case never see each other's state.

Limits (docs/serve.md, "Limits"), all set on the command line:

* at most ``max_tests`` runs at once (a further select gets 503 until one is stopped or
  expires);
* a run that has had no request for ``idle_timeout_s`` is dropped (a later request on it
  gets 410, as does one on a stopped run; ids of the last ``TOMBSTONES`` ended runs are
  remembered for that message);
* a run's results history may take ``max_run_bytes`` (checked when its period or step is
  set, see :mod:`.testrun`), so the server's run memory is at most
  ``max_tests * max_run_bytes`` plus the test cases themselves.
"""

from __future__ import annotations

import time as _time
import uuid
from collections import OrderedDict
from dataclasses import dataclass

from .errors import RequestError, did_you_mean
from .testcase import TestCase
from .testrun import TestRun

TOMBSTONES = 4096


@dataclass(frozen=True)
class Limits:
    max_tests: int = 16
    idle_timeout_s: float = 900.0
    max_run_bytes: int = 64 * 2 ** 20
    max_body_bytes: int = 2 ** 20
    max_forecast_points: int = 10_000


class Registry:
    """Test cases by name and live test runs by id (see module docstring)."""

    def __init__(self, cases: dict[str, TestCase], limits: Limits = Limits(), clock=_time.monotonic):
        self.cases = dict(cases)
        self.limits = limits
        self.clock = clock
        self.runs: dict[str, TestRun] = {}
        self.seen: dict[str, float] = {}
        self.ended: OrderedDict[str, str] = OrderedDict()

    def _end(self, testid: str, why: str) -> None:
        self.runs.pop(testid, None)
        self.seen.pop(testid, None)
        self.ended[testid] = why
        while len(self.ended) > TOMBSTONES:
            self.ended.popitem(last=False)

    def sweep(self) -> int:
        """Drop the runs idle longer than the limit; return how many."""
        now = self.clock()
        old = [t for t, s in self.seen.items() if now - s > self.limits.idle_timeout_s]
        for t in old:
            self._end(t, f"expired after {self.limits.idle_timeout_s:g} s without a request")
        return len(old)

    def case(self, name: str) -> TestCase:
        c = self.cases.get(name)
        if c is None:
            raise RequestError(f"no test case {name!r} on this server"
                               f"{did_you_mean(name, self.cases, 'test cases')}; GET /testcases lists them",
                               status=404)
        return c

    def select(self, name: str) -> str:
        case = self.case(name)
        self.sweep()
        if len(self.runs) >= self.limits.max_tests:
            raise RequestError(
                f"the server holds {len(self.runs)} test runs, its limit (--max-tests "
                f"{self.limits.max_tests}); stop one with PUT /stop/{{testid}} or wait for an idle "
                f"one to expire ({self.limits.idle_timeout_s:g} s without a request)", status=503)
        testid = str(uuid.uuid4())
        try:
            run = TestRun(case, testid, max_bytes=self.limits.max_run_bytes)
        except RequestError as e:  # the default period and step do not fit the budget
            raise RequestError(f"test case {name!r} does not fit the server's memory limit per "
                               f"run at its default step: {e}; restart the server with a larger "
                               "--max-run-mib", status=503) from None
        self.runs[testid] = run
        self.seen[testid] = self.clock()
        return testid

    def get(self, testid: str) -> TestRun:
        self.sweep()
        run = self.runs.get(testid)
        if run is None:
            if testid in self.ended:
                raise RequestError(f"test run {testid!r} has ended ({self.ended[testid]}); select "
                                   "the test case again: POST /testcases/{name}/select", status=410)
            raise RequestError(f"no test run {testid!r} on this server; start one with POST "
                               "/testcases/{name}/select (GET /testcases lists the names)", status=404)
        self.seen[testid] = self.clock()
        return run

    def stop(self, testid: str) -> None:
        self.get(testid)
        self._end(testid, "stopped by PUT /stop")

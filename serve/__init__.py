"""The room as a test bench for anyone's controller: ``lightloop serve``.

A BOPTEST-style HTTP service (docs/serve.md) around a bundle's room: clients select a test
case, get a ``testid``, advance the emulated room with fixture commands and read sensor
readings, forecasts, results and KPIs. The emulation and the KPIs are pure and testable
without HTTP; the HTTP app is a thin layer on top:

* ``law`` -- the paper's law one update at a time, and the tick grid it runs on;
* ``testcase`` -- a scenario prepared once (model, setpoint, baseline law, plant factory);
* ``points`` -- input and measurement names, metadata, parsing of advance bodies;
* ``testrun`` -- one isolated run: clock, plant, baseline law, results, KPIs;
* ``kpi`` -- the KPIs, accumulated reading by reading;
* ``registry`` -- test runs by id, limits and idle expiry;
* ``app`` / ``openapi`` -- the FastAPI app and its documented schemas;
* ``cli`` -- ``lightloop serve``.

Imports ``bundle``, ``controller``, ``sensor_models`` and ``scenario``; nothing above.
"""

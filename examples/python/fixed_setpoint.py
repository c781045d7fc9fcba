"""A controller of your own for ``lightloop bench``: the open-loop reference.

Every fixture holds its setpoint commands all day, whatever the daylight: what a room
without daylight control does, and the energy every daylight-harvesting scheme is measured
against. Run it beside the built-in controllers::

    lightloop bench --controllers examples/python/fixed_setpoint.py:FixedSetpoint,pi,onoff \\
                    --scenarios demo/scenarios/exp-1f.toml

A bench controller is a class whose ``__init__(info)`` takes a
``lightloop.bench.controllers.CaseInfo`` (the bundle, the point names, the setpoints, the
baseline law's settings, the tick) and whose ``compute(state)`` answers each state the
server returns with the next advance's inputs; ``step`` (optional) is the communication
step in seconds. See docs/serve.md, "Your controller".
"""


class FixedSetpoint:
    name = "fixed"
    label = "fixed at the setpoint (no control)"

    def __init__(self, info):
        self.info = info
        self.body = info.inputs(info.setpoint_u.reshape(-1))
        self.step = 600.0  # nothing to react to: one advance per 10 minutes is enough

    def compute(self, state):
        return self.body

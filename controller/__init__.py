"""The control law: the paper's cost, its gradient and the projected-gradient feedback loop.

Pure NumPy/SciPy; imports nothing of ours but ``bundle``. ``core`` (cost terms, gradients,
step size, the exact optimum), ``loop`` (the law run against any Plant over time),
``energy`` (the paper's energy figures), ``toyroom`` (an analytic bundle for tests).
Wiring a scenario (bundle, plant, weights, schedule) to the law is ``scenario/``'s job.
See docs/controller.md.
"""

"""``lightloop demo`` and ``lightloop report``: the paper's experiments end to end, and the report.

The top floor: it bakes the built-in rooms with the farm, runs the rows of the paper's table
(``scenario.paper``) and its own parts (weight sweep, daylight what-if, day-long video),
and writes ``out/report/index.html`` from the saved runs. ``run`` (the pipeline and its
order), ``experiments`` (what runs), ``runs``/``exp4``/``sweep``/``shade``/``video`` (the
sections), ``pipeline`` (bundles in, runs out), ``metrics`` and ``report`` (every number
recomputed from the saved files), ``cli``. Never imports bpy (the farm bakes in its own
processes). See docs/demo.md.
"""

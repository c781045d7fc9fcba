"""The Lightloop Blender add-on (extension): tuning panel, controller runs, lightmap preview.

Layout (docs/addon.md):

* bpy-free logic, tested with plain pytest: ``logic`` (settings -> controller run ->
  per-frame values, fixture matching), ``presets`` (the rows of ``scenario.paper``, the
  paper's experiments), ``node_plans`` (node-tree plans for the superposition preview), ``plotting``, ``sun``, ``bakejob``
  (the background farm process), ``report``, ``weatherday`` (a day of the weather year as
  the schedule), ``build_extension`` (the extension zip);
* thin bpy layers: ``props`` (``scene.lightloop``), ``runtime`` (run + apply to the scene),
  ``scene`` (keyframes, materials, sun/sky), ``preview`` (the superposition material),
  ``operators``, ``panel``, ``handlers``.

Importing this package does not import bpy; :func:`register` does.
"""

_state = {"registered": False}


def _mods():
    """The bpy modules, in registration order (imported here: importing the package must not
    import bpy)."""
    from . import handlers, operators, panel, props

    return [props, operators, panel, handlers]


def register():
    """Register the add-on's classes, the ``scene.lightloop`` settings and its handlers."""
    import atexit

    for m in _mods():
        m.register()
    _state["registered"] = True
    # The PyPI bpy module hangs at interpreter exit while properties with Python update
    # callbacks are still registered (measured with bpy 4.5); a full Blender disables
    # add-ons before it quits, so this is then a no-op.
    atexit.register(_unregister_at_exit)


def unregister():
    """Undo :func:`register` in reverse order; leaves no handlers or timers behind."""
    import atexit

    if not _state["registered"]:
        return
    for m in reversed(_mods()):
        m.unregister()
    _state["registered"] = False
    atexit.unregister(_unregister_at_exit)


def _unregister_at_exit():
    try:
        unregister()
    except Exception:   # never turn a clean exit into a traceback
        pass

"""App handlers and the debounced live re-run (bpy).

* ``request_rerun(scene)``: a setting changed. In the UI a :class:`logic.Debouncer` waits
  until the user has stopped dragging (0.25 s) and a ``bpy.app.timers`` callback re-runs
  the controller once; in background mode (scripts, tests), where timers never fire, the
  re-run happens at once.
* ``frame_change_pre``: swap the daylight lightmap of the superposition preview.
* ``load_post`` / ``undo_post`` / ``redo_post``: drop caches (they hold no bpy data) and
  refresh the preview's daylight image.
* a message-bus subscription on the active object: selecting a fixture makes it the
  panel's fixture (and redraws its plot). File loads clear subscriptions, so ``load_post``
  subscribes again.

All handlers are removed again by :func:`unregister`; none are left behind.
"""

from __future__ import annotations

import sys

import bpy
from bpy.app.handlers import persistent

from . import logic

DEBOUNCE_S = 0.25
_debounce = logic.Debouncer(DEBOUNCE_S)
_pending: dict[str, str] = {}   # scene name -> "run" | "plot"


def _report_error(scene, e: Exception) -> None:
    try:
        scene.lightloop.last_error = str(e)
    except (AttributeError, ReferenceError):
        pass
    print(f"Lightloop: {e}", file=sys.stderr)


def _do(scene_name: str, what: str) -> None:
    from . import runtime

    scene = bpy.data.scenes.get(scene_name)
    if scene is None or not hasattr(scene, "lightloop"):
        return
    if not scene.lightloop.bundle_path.strip():
        return
    try:
        if what == "run":
            runtime.run_scene(scene)
        else:
            runtime.update_plot(scene)
        scene.lightloop.last_error = ""
    except Exception as e:   # shown in the panel; a live update must never raise into the UI
        _report_error(scene, e)
    _tag_redraw()


def _tag_redraw() -> None:
    wm = getattr(bpy.context, "window_manager", None)
    for win in (wm.windows if wm else []):
        for area in win.screen.areas:
            if area.type in ("VIEW_3D", "IMAGE_EDITOR", "PROPERTIES"):
                area.tag_redraw()


def _timer():
    left = _debounce.remaining()
    if left > 0:
        return left
    _debounce.done()
    jobs = dict(_pending)
    _pending.clear()
    for name, what in jobs.items():
        _do(name, what)
    return None


def _request(scene, what: str) -> None:
    if scene is None or not hasattr(scene, "lightloop"):
        return
    if what == "run" and not scene.lightloop.live_update:
        return
    if bpy.app.background:
        _do(scene.name, what)
        return
    if _pending.get(scene.name) != "run":
        _pending[scene.name] = what
    if _debounce.poke() or not bpy.app.timers.is_registered(_timer):
        if not bpy.app.timers.is_registered(_timer):
            bpy.app.timers.register(_timer, first_interval=DEBOUNCE_S)


def request_rerun(scene) -> None:
    """Re-run the controller for ``scene`` soon (debounced), or now in background mode."""
    _request(scene, "run")


def request_replot(scene) -> None:
    _request(scene, "plot")


def flush() -> None:
    """Run whatever is pending now (tests, and before a render)."""
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)
    _debounce.done()
    jobs = dict(_pending)
    _pending.clear()
    for name, what in jobs.items():
        _do(name, what)


@persistent
def on_frame_change(scene, depsgraph=None):
    if not getattr(scene, "lightloop", None) or not scene.lightloop.preview_active:
        return
    from . import preview, runtime

    try:
        preview.update_daylight(scene, runtime.get_bundle(scene))
    except Exception as e:   # never break playback or a render
        _report_error(scene, e)


_MSGBUS_OWNER = object()


def _on_active_object():
    ctx = bpy.context
    scene = getattr(ctx, "scene", None)
    vl = getattr(ctx, "view_layer", None)
    if scene is None or vl is None or not hasattr(scene, "lightloop"):
        return
    obj = vl.objects.active
    if obj is None:
        return
    fid = obj.get(logic.FIXTURE_ID_PROP)
    if fid is not None and str(fid) != scene.lightloop.fixture_id:
        scene.lightloop.fixture_id = str(fid)     # its update callback re-plots


def subscribe() -> None:
    bpy.msgbus.clear_by_owner(_MSGBUS_OWNER)
    bpy.msgbus.subscribe_rna(key=(bpy.types.LayerObjects, "active"), owner=_MSGBUS_OWNER,
                             args=(), notify=_on_active_object)


@persistent
def on_load(*_args):
    from . import preview, runtime

    runtime.clear_caches()
    preview.clear_cache()
    _pending.clear()
    _debounce.done()
    subscribe()
    for scene in bpy.data.scenes:
        if getattr(scene, "lightloop", None) and scene.lightloop.preview_active:
            try:   # the stack and daylight images are not saved with the file: refill them
                bundle = runtime.get_bundle(scene)
                preview.build_stack_image(bundle, preview.lightmap_info(
                    bundle, scene.lightloop.preview_denoised), force=True)
            except Exception as e:
                _report_error(scene, e)
            on_frame_change(scene)


@persistent
def on_undo(*_args):
    from . import runtime

    runtime.clear_caches()


HANDLERS = (
    ("frame_change_pre", on_frame_change),
    ("load_post", on_load),
    ("undo_post", on_undo),
    ("redo_post", on_undo),
)


def register():
    for name, fn in HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        if fn not in lst:
            lst.append(fn)
    subscribe()


def _ours(h, fn) -> bool:
    """Our handler, also when this module was reloaded since it was registered."""
    return h is fn or (getattr(h, "__module__", None) == fn.__module__
                       and getattr(h, "__name__", None) == fn.__name__)


def unregister():
    for name, fn in HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        for h in [h for h in lst if _ours(h, fn)]:
            lst.remove(h)
    if bpy.app.timers.is_registered(_timer):
        bpy.app.timers.unregister(_timer)
    bpy.msgbus.clear_by_owner(_MSGBUS_OWNER)
    _pending.clear()
    _debounce.done()

"""A stand-in for ``blender`` (background mode) on top of the bpy module, for tests.

No Blender executable is installed where the farm's tests run; this shim lets the farm's
``--blender BINARY`` code paths run for real. It parses the command line the way Blender
4.5 does for the options the farm (and a user) would pass, and runs the scripts in a Python
that has bpy, in Blender's order:

* ``-b`` / ``--background`` (required: the shim has no UI), ``--factory-startup``
  (factory settings are loaded), ``-noaudio``, ``-y`` / ``-Y``, ``--offline-mode``,
  ``-t N`` / ``--threads N``, ``--debug*``, ``--log-level N``, ``--python-use-system-env``;
* ``--python-exit-code N``: exit with N when a command-line script raises (Blender's
  default 0 means: print the traceback and carry on);
* processed **in order**: a ``.blend`` file argument (opened), ``-P`` / ``--python FILE``,
  ``--python-expr EXPR``;
* ``--``: everything after it is left to the scripts (``sys.argv`` is the whole command
  line, as in Blender: ``[binary, "-b", ..., "--", args...]``);
* ``-v`` / ``--version`` prints ``Blender <version>``; anything else (``-f``, ``-a``, ``-o``,
  ``--python-text``, ...) is refused with an error rather than silently ignored.

Scripts run like Blender runs them: in a fresh ``__main__`` module (``__file__`` set,
``__package__`` and ``__spec__`` None), and the script's directory is *not* put on ``sys.path``. ``SystemExit``
ends the process with its code; after the last argument the process exits 0 (Blender
quits in background mode).

Blender's Python sees only its own modules (the standard library, bpy and its scripts,
numpy, OpenImageIO, requests, ...), not the farm's virtual environment. Unless
``LIGHTLOOP_SHIM_STRICT=0``, the shim enforces that too: importing a top-level module
that a Blender 4.5 build does not bundle (``lightloop`` as installed, scipy, pvlib,
colour, ...) fails with ModuleNotFoundError, so code that works only in the venv fails here
as it would in a real Blender.

Not emulated: the UI, rendering from the command line (``-f``/``-a``), Blender's own
OpenImageIO build (the PyPI wheel is used), and anything a real binary does differently
from the bpy module internally (a real Blender was not available to compare).
"""

from __future__ import annotations

import builtins
import importlib.abc
import os
import sys
import sysconfig
import traceback
import types

# Third-party top-level modules bundled with Blender 4.5's Python (besides bpy's own).
BUNDLED = {"numpy", "OpenImageIO", "PyOpenColorIO", "MaterialX", "pxr", "requests", "certifi", "idna",
           "urllib3", "charset_normalizer", "zstandard", "pip", "setuptools", "_distutils_hack",
           "autopep8", "pycodestyle"}
FLAG_ONLY = {"-b", "--background", "--factory-startup", "-noaudio", "-y", "--enable-autoexec", "-Y",
             "--disable-autoexec", "--offline-mode", "--python-use-system-env", "--debug", "--debug-python",
             "--debug-cycles", "--debug-all", "-d", "--quiet", "-q"}
WITH_VALUE = {"-t", "--threads", "--log-level", "--python-exit-code", "--log"}


def _die(msg: str) -> None:
    print(f"blender-shim: {msg}", file=sys.stderr)
    sys.exit(1)


class _BlenderOnlyModules(importlib.abc.MetaPathFinder):
    """Refuse top-level modules that Blender's own Python would not have."""

    def __init__(self, bpy_dir: str):
        self.bpy_dir = os.path.realpath(bpy_dir)
        self.std = {os.path.realpath(sysconfig.get_paths()[k]) for k in ("stdlib", "platstdlib")}
        self._busy = False

    def _allowed_origin(self, origin: str | None) -> bool:
        if not origin or origin in ("built-in", "frozen"):
            return True
        o = os.path.realpath(origin)
        if o.startswith(self.bpy_dir + os.sep):
            return True
        site = {os.path.realpath(p) for p in (sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"])}
        if any(o.startswith(s + os.sep) for s in site):
            return False  # the venv's site-packages: not in a Blender build
        return any(o.startswith(s + os.sep) for s in self.std)

    def find_spec(self, name, path=None, target=None):  # noqa: D401 - importlib protocol
        if "." in name or self._busy or name in sys.builtin_module_names or name in BUNDLED:
            return None
        self._busy = True
        try:
            import importlib.util

            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            return None
        finally:
            self._busy = False
        if spec is None or self._allowed_origin(spec.origin or next(iter(spec.submodule_search_locations or []), None)):
            return None
        raise ModuleNotFoundError(f"No module named {name!r} (blender-shim: not bundled with Blender; "
                                  "the farm's venv is not on a real Blender's sys.path)", name=name)


def _exec_as_main(code, path: str | None) -> None:
    """Run ``code`` in a fresh ``__main__`` module, as Blender does (``PyC_DefaultNameSpace``:
    a new module -- so ``__package__``/``__spec__`` are None -- with ``__file__`` and
    ``__builtins__``, installed as ``sys.modules["__main__"]`` while it runs)."""
    mod = types.ModuleType("__main__")
    if path is not None:
        mod.__file__ = path
    mod.__builtins__ = builtins
    saved = sys.modules.get("__main__")
    sys.modules["__main__"] = mod
    try:
        exec(code, mod.__dict__)
    finally:
        if saved is not None:
            sys.modules["__main__"] = saved


def _run_file(path: str) -> None:
    with open(path, encoding="utf-8") as fh:
        _exec_as_main(compile(fh.read(), path, "exec"), path)


def _run_expr(expr: str) -> None:
    _exec_as_main(compile(expr, "<string>", "exec"), None)


def main(argv: list[str]) -> int:
    args, rest = (argv[:argv.index("--")], argv[argv.index("--"):]) if "--" in argv else (argv, [])
    if any(a in ("-v", "--version") for a in args):
        import bpy

        print(f"Blender {bpy.app.version_string} (blender-shim on the bpy module)")
        return 0
    if not any(a in ("-b", "--background") for a in args):
        _die("only background mode (-b) is supported")
    exit_code = 0
    actions: list[tuple[str, str]] = []
    i = 0
    while i < len(args):
        a = args[i]
        if a in FLAG_ONLY or a.startswith("--debug"):
            i += 1
        elif a in WITH_VALUE:
            if i + 1 >= len(args):
                _die(f"{a} needs a value")
            if a == "--python-exit-code":
                exit_code = int(args[i + 1])
            i += 2
        elif a in ("-P", "--python", "--python-expr"):
            if i + 1 >= len(args):
                _die(f"{a} needs a value")
            actions.append(("expr" if a == "--python-expr" else "file", args[i + 1]))
            i += 2
        elif a.startswith("-"):
            _die(f"option {a!r} is not supported by the shim")
        else:
            actions.append(("blend", a))
            i += 1

    import bpy

    print(f"Blender {bpy.app.version_string} (blender-shim on the bpy module)", flush=True)
    if "--factory-startup" in args:
        bpy.ops.wm.read_factory_settings()
    # Blender's sys.argv is its whole command line; no script directory on sys.path
    sys.argv = [os.path.abspath(sys.argv[0].replace("blender_shim.py", "blender"))] + argv
    sys.path[:] = [p for p in sys.path if os.path.realpath(p) != os.path.realpath(os.path.dirname(__file__))]
    if os.environ.get("LIGHTLOOP_SHIM_STRICT", "1") != "0":
        sys.meta_path.insert(0, _BlenderOnlyModules(os.path.dirname(bpy.__file__)))
    for kind, val in actions:
        if kind == "blend":
            if "FINISHED" not in bpy.ops.wm.open_mainfile(filepath=val):
                _die(f"cannot read file {val!r}")
            continue
        try:
            _run_file(val) if kind == "file" else _run_expr(val)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
            sys.stdout.flush()
            os._exit(code)
        except BaseException:  # noqa: BLE001 - Blender prints it and carries on (or exits)
            traceback.print_exc()
            if exit_code:
                sys.stdout.flush()
                os._exit(exit_code)
    print("\nBlender quit", flush=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # like Blender: no slow interpreter teardown


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

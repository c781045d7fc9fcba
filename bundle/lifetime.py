"""Child processes (farm workers, the bench's server) exit when the process that started them dies.

Workers run in their own session (so a Ctrl-C at the terminal reaches only the parent,
which then stops them in order), which also means nothing kills them when the parent is
killed outright (``kill -9``, the kernel's out-of-memory killer): one would go on rendering,
or allocating, with no one to read its result. So the parent names itself in the
environment (:data:`PARENT_ENV`, :func:`child_env`) and each worker calls
:func:`exit_with_parent` first thing:

* on Linux it asks the kernel to SIGKILL it when its parent dies (``prctl(PR_SET_PDEATHSIG)``,
  which works even while the worker's main thread is deep in a Cycles render); the kernel
  means the *thread* that started the worker, which is the thread that owns its pool;
* everywhere, a daemon thread checks once a second that the parent is still the one named,
  and ends the process when it is not (this also covers a parent that died before the
  ``prctl`` call).

Finished work is safe either way: every output is written atomically (``bundle.atomic``).
Standard library only (the worker runs it inside Blender's Python too).
"""

from __future__ import annotations

import os
import signal
import sys
import threading

PARENT_ENV = "LIGHTLOOP_PARENT_PID"
PR_SET_PDEATHSIG = 1


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default: this process's environment) plus this process's pid as the parent
    of a worker about to be started."""
    out = dict(os.environ if env is None else env)
    out[PARENT_ENV] = str(os.getpid())
    return out


def _pdeathsig() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def exit_with_parent(poll_seconds: float = 1.0) -> int | None:
    """Make this worker die with the parent named in :data:`PARENT_ENV` (no-op without it).
    Returns the parent's pid, or ``None`` when none is named."""
    try:
        parent = int(os.environ.get(PARENT_ENV, ""))
    except ValueError:
        return None
    _pdeathsig()
    if os.getppid() != parent:  # the parent is already gone
        os._exit(1)

    def watch() -> None:
        while True:
            threading.Event().wait(poll_seconds)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="lightloop-parent-watch", daemon=True).start()
    return parent

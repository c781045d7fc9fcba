"""The one error a bench request can raise: a message for the client and an HTTP status.

A :class:`RequestError` is a :class:`~..bundle.errors.UserError` (the client can fix it):
its message names the input that was wrong and the fix, and the server answers it as
``{"status": <code>, "message": <text>, "payload": null}`` with that HTTP status. Nothing
of the test run changes when one is raised (every request is checked before it acts).
"""

from __future__ import annotations

import difflib

from ..bundle.errors import UserError


class RequestError(UserError, ValueError):
    """A bad request: ``status`` is the HTTP code (400 unless said otherwise)."""

    def __init__(self, message: str, status: int = 400):
        super().__init__(message)
        self.status = int(status)


def did_you_mean(name: str, known, what: str) -> str:
    """' (did you mean 'X'?)' or a short list of the known names, for an unknown ``name``."""
    known = list(known)
    close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
    if close:
        return f" (did you mean '{close[0]}'?)"
    shown = ", ".join(known[:6]) + (", ..." if len(known) > 6 else "")
    return f" ({what}: {shown})" if known else ""

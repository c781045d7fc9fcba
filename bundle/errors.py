"""The one base class of every user-facing error in lightloop.

A :class:`UserError` is a mistake the user can fix (a malformed file, a bad flag, an output
path that cannot take the file): its message names the file, the field and the fix, and
``lightloop`` prints it on one line without a traceback and exits with status 2. Every
package's own error class (``BundleError``, ``ScenarioError``, ``RoomSpecError``,
``CalibrationError``, ...) derives from it, so ``cli.py`` catches exactly one class.

It lives at the bottom floor (``bundle/`` imports nothing of ours), so every other package
can derive from it without importing one another.
"""

from __future__ import annotations


class UserError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""

"""Which paths a command may write: nothing the user made is ever replaced.

Every ``lightloop`` command that writes files claims its output paths here first, and
this module refuses, before anything is written, with one line naming the flag, the path
and the fix:

1. **nothing is written inside a bundle** (a folder whose ``manifest.json`` says
   ``"format": "lightloop-bundle"``), except by the farm, which makes bundles, and by
   ``calibrate``'s own swap of ``OUT/bundle`` (both go through ``save_bundle`` /
   ``swap_in_dir``, never through a claim);
2. **a command replaces only files lightloop wrote**: each output folder keeps a small
   ledger, ``.lightloop-outputs.json``, naming the files written there with their SHA-256
   and the command. An existing file that is not in the ledger (a real measurement log, a
   file of the user's), or that changed since lightloop wrote it, is refused unless the user
   passes ``--force``. A rerun of the same command replaces its own earlier outputs freely;
3. **the folder must be writable**: it is created (with its parents) and probed with a
   temporary file, so an unwritable ``--out`` is one line at the start, not a traceback at
   the end of a long run.

Commands whose output is a whole tree (``demo``, ``validate``) claim the folder instead of
file names (:func:`claim_folder`): it must be absent, empty, or one lightloop wrote before.

Use::

    with claim_files(out, ["trace.npz", "summary.json"], command="simulate", force=args.force):
        atomic_write_files(out, files)      # recorded in the ledger on success

Pure standard library (ground floor).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Iterable

from .atomic import OutputError, atomic_write_text

LEDGER = ".lightloop-outputs.json"
LEDGER_FORMAT = "lightloop-outputs"
#: what the ledger tells a person who finds it
LEDGER_NOTE = ("files lightloop wrote in this folder and their SHA-256: a rerun may replace "
               "exactly these; any other file here is never replaced without --force")


def is_bundle(path: str | os.PathLike) -> bool:
    """True when ``path`` is a lightloop bundle folder: it holds ``manifest.json`` and
    ``transport.npz``, or a manifest that says ``"lightloop-bundle"``."""
    p = Path(path)
    try:
        with open(p / "manifest.json", "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return (p / "transport.npz").is_file() or b'"lightloop-bundle"' in head


def bundle_containing(path: str | os.PathLike) -> Path | None:
    """The bundle folder that ``path`` is, or lies inside; ``None`` when there is none."""
    p = Path(os.path.abspath(path))
    for q in (p, *p.parents):
        if is_bundle(q):
            return q
    return None


def refuse_inside_bundle(path: str | os.PathLike, flag: str = "--out",
                         shown: str | os.PathLike | None = None) -> None:
    """:class:`OutputError` when writing in ``path`` would write inside a bundle (``shown``:
    the path the user gave, when ``path`` is the folder it goes in)."""
    b = bundle_containing(path)
    if b is not None:
        shown = path if shown is None else shown
        where = "is the bundle" if Path(os.path.abspath(shown)) == b else "is inside the bundle"
        raise OutputError(f"{flag} {shown}: {where} {b}; only 'lightloop bake' (and calibrate's "
                          "own OUT/bundle) write bundles: choose a path outside it (nothing was "
                          "written)")


def sha256_of(path: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


def read_ledger(folder: Path) -> dict:
    """The folder's ledger (``{}`` when it has none or it cannot be read)."""
    try:
        d = json.loads((folder / LEDGER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) and d.get("format") == LEDGER_FORMAT else {}


def _not_a_folder(folder: Path) -> Path | None:
    """The first of ``folder`` and its parents that exists and is not a directory."""
    for q in (folder, *folder.parents):
        if q.exists():
            return None if q.is_dir() else q
    return None


def ensure_writable_folder(folder: Path, flag: str = "--out", shown: str | None = None) -> None:
    """Probe that files can be made in ``folder`` (or, when it does not exist yet, that it
    can be made in its nearest existing parent) with a temporary entry that is removed at
    once; any operating-system refusal becomes one :class:`OutputError` line naming the path
    (``shown``: the path as the user gave it, when that was a file in ``folder``). Nothing
    is left behind: the command creates the folder when it writes."""
    shown = str(folder) if shown is None else shown
    blocker = _not_a_folder(folder)
    if blocker is not None:
        raise OutputError(f"{flag} {shown}: {blocker} is a file, not a folder; choose another "
                          "path (nothing was written)")
    base = next(q for q in (folder, *folder.parents) if q.exists())
    try:
        if base == folder:
            fd, probe = tempfile.mkstemp(prefix=".lightloop-probe.", dir=folder)
            os.close(fd)
            os.unlink(probe)
        else:
            os.rmdir(tempfile.mkdtemp(prefix=".lightloop-probe.", dir=base))
    except OSError as e:
        what = f"cannot write in {folder}" if base == folder else f"cannot create {folder}"
        raise OutputError(f"{flag} {shown}: {what} ({e.strerror or e}); choose a writable "
                          "folder or fix its permissions (nothing was written)") from None


class OutputSet:
    """Files one command is about to write into one folder, checked before any is written.

    Build one with :func:`claim_files` or :func:`claim_folder`; call :meth:`record` (or use
    it as a context manager) once the files are on disk, so a rerun may replace them."""

    def __init__(self, folder: Path, names: tuple[str, ...], command: str, whole_folder: bool):
        self.folder, self.names, self.command = folder, names, command
        self.whole_folder = whole_folder

    def record(self) -> None:
        """Add the files now on disk to the folder's ledger (written atomically; left as it
        is when nothing in it changes, so an unchanged rerun touches nothing)."""
        old = read_ledger(self.folder)
        led = json.loads(json.dumps(old)) if old else {"format": LEDGER_FORMAT, "note": LEDGER_NOTE}
        files = led.setdefault("files", {})
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        for n in self.names:
            digest = sha256_of(self.folder / n)
            prev = files.get(n, {})
            if digest is not None and (prev.get("sha256"), prev.get("command")) != (digest, self.command):
                files[n] = {"sha256": digest, "command": self.command, "written": now}
        if self.whole_folder and led.get("folder", {}).get("command") != self.command:
            led["folder"] = {"command": self.command, "written": now}
        if led == old:
            return
        try:
            atomic_write_text(self.folder / LEDGER, json.dumps(led, indent=1, sort_keys=True) + "\n")
        except OSError:
            pass  # the outputs are written; without the record a rerun asks for --force

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.record()


def _owned(folder: Path, name: str, ledger: dict) -> bool:
    rec = ledger.get("files", {}).get(name)
    return isinstance(rec, dict) and rec.get("sha256") == sha256_of(folder / name)


def _fix(force_flag: str | None) -> str:
    return f"pass {force_flag} to replace it" if force_flag else "remove it yourself to replace it"


def claim_files(folder: str | os.PathLike, names: Iterable[str], *, command: str,
                flag: str = "--out", force: bool = False,
                force_flag: str | None = "--force", shown: str | None = None,
                bundles: Iterable[str] = ()) -> OutputSet:
    """Claim the files ``names`` in ``folder`` for ``command`` (see the module's rules);
    ``bundles`` names sub-folders the command replaces with a bundle (calibrate's
    ``OUT/bundle``): each must be absent, empty or a bundle, never a folder of other files.

    Refuses (:class:`OutputError`, nothing written) a folder in or under a bundle, a folder
    that cannot be written, a directory where a file goes, and, unless ``force``, an existing
    file lightloop did not write there or that changed since (``force_flag`` is the
    command's option that sets ``force``, named in the message; ``None`` when it has none).
    """
    d = Path(folder)
    names = tuple(dict.fromkeys(names))
    refuse_inside_bundle(d, flag)
    blocker = _not_a_folder(d)
    if blocker is not None:
        raise OutputError(f"{flag} {shown or d}: {blocker} is a file, not a folder; choose "
                          "another path (nothing was written)")
    ledger = read_ledger(d)
    for n in names:
        p = d / n
        if p.is_dir():
            raise OutputError(f"{flag} {d}: {p} is a directory where the output file goes; move "
                              "or remove it (nothing was written)")
        if p.exists() and not force and not _owned(d, n, ledger):
            why = "changed since lightloop wrote it" if n in ledger.get("files", {}) else \
                "was not written by lightloop"
            raise OutputError(f"{flag}: {p} exists and {why}; refusing to replace it: choose "
                              f"another path, or {_fix(force_flag)} (nothing was written)")
    for b in bundles:
        p = d / b
        if p.exists() and not (p.is_dir() and (is_bundle(p) or not any(p.iterdir()))):
            raise OutputError(f"{flag}: {p} exists and is not a lightloop bundle; '{command}' "
                              "would replace it with one: move it away or choose another path "
                              "(nothing was written)")
    ensure_writable_folder(d, flag, shown)
    return OutputSet(d, names, command, whole_folder=False)


def claim_file(path: str | os.PathLike, *, command: str, flag: str = "--out",
               force: bool = False, also: Iterable[str] = (),
               force_flag: str | None = "--force", what: str = "the output",
               example: str = "out.csv") -> OutputSet:
    """:func:`claim_files` for one file path (plus sidecars ``also`` beside it); ``what``
    and ``example`` word the message for a directory given in its place."""
    p = Path(path)
    refuse_inside_bundle(p, flag)
    if p.is_dir():
        raise OutputError(f"{flag} {p}: is a directory; give {what}'s file name, e.g. "
                          f"{p / example} (nothing was written)")
    return claim_files(p.parent, [p.name, *also], command=command, flag=flag, force=force,
                       force_flag=force_flag, shown=str(p))


def claim_folder(folder: str | os.PathLike, *, command: str, flag: str = "--out",
                 force: bool = False, marker: str | Iterable[str] = (),
                 force_flag: str | None = "--force") -> OutputSet:
    """Claim all of ``folder`` for ``command``: it must be absent, empty, or written by
    lightloop before (its ledger says so, or it holds a ``marker``, a file an earlier run
    of the command leaves); otherwise it is refused unless ``force``. Not in a bundle,
    writable."""
    d = Path(folder)
    markers = (marker,) if isinstance(marker, str) else tuple(marker)
    refuse_inside_bundle(d, flag)
    if d.is_dir() and not force:
        led = read_ledger(d)
        try:
            names = {p.name for p in d.iterdir()} - {LEDGER}
        except OSError:
            names = {""}
        ours = bool(led.get("folder")) or any((d / m).exists() for m in markers) \
            or names <= set(led.get("files", {}))  # empty, or only files lightloop wrote
        if not ours:
            fix = f", or pass {force_flag}" if force_flag else ""
            raise OutputError(f"{flag} {d}: holds files lightloop did not write; refusing to write "
                              f"'{command}' output among them: choose an empty or new folder{fix} "
                              "(nothing was written)")
    ensure_writable_folder(d, flag)
    return OutputSet(d, (), command, whole_folder=True)


__all__ = ["LEDGER", "OutputSet", "claim_files", "claim_file", "claim_folder",
           "refuse_inside_bundle", "bundle_containing", "is_bundle", "ensure_writable_folder",
           "read_ledger"]

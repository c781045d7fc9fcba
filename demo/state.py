"""The demo's progress record, ``out/demo_state.json`` (written atomically on every change).

The report reads it for the status line of each section (pending / running / done /
skipped / failed / not run) and each room's bundle source; ``lightloop report``
works without it (then a section is "done" when its runs are on disk).
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any

from ..bundle import atomic_write_text

STATE_FILE = "demo_state.json"
STATUSES = ("pending", "running", "done", "skipped", "failed", "not run")


def now() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def load_state(out: Path) -> dict[str, Any]:
    p = Path(out) / STATE_FILE
    if not p.exists():
        return {}
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        return {}


class State:
    """Mutable demo state; every setter writes the file."""

    def __init__(self, out: Path, sections: tuple[str, ...], all_sections: tuple[str, ...],
                 quality: str):
        self.out = Path(out)
        old = load_state(self.out)
        old_sections = old.get("sections", {})
        self.data: dict[str, Any] = {
            "started": now(), "finished": None, "quality": quality, "only": list(sections),
            "rooms": old.get("rooms", {}), "sections": {},
        }
        for s in all_sections:
            if s in sections:
                self.data["sections"][s] = {"status": "pending", "message": ""}
            else:  # keep what an earlier run recorded, marked as not rerun
                prev = dict(old_sections.get(s, {}))
                if prev.get("status") == "done":
                    prev["message"] = (prev.get("message", "") + " (from an earlier run)").strip()
                    self.data["sections"][s] = prev
                else:
                    self.data["sections"][s] = {"status": "not run",
                                                "message": "not selected by --only"}
        self.save()

    def save(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out / STATE_FILE, json.dumps(self.data, indent=1))

    def section(self, name: str, status: str, message: str = "", **extra: Any) -> None:
        assert status in STATUSES, status
        d = self.data["sections"].setdefault(name, {})
        d.update({"status": status, "message": message, "updated": now()}, **extra)
        self.save()

    def room(self, name: str, **fields: Any) -> None:
        self.data["rooms"].setdefault(name, {}).update(fields)
        self.save()

    def finish(self) -> None:
        self.data["finished"] = now()
        self.save()

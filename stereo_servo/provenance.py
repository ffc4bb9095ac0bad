"""Where a recorded result came from: the command, the commit, the machine, the date and the
package versions (the ``provenance`` block of every JSON under ``docs/results/``)."""

from __future__ import annotations

import datetime as _dt
from importlib import metadata
from typing import Any

__all__ = ["provenance", "check_provenance", "PROVENANCE_KEYS", "PACKAGES"]

#: The keys every ``provenance`` block holds.
PROVENANCE_KEYS = ("command", "commit", "modified", "machine", "date", "packages")
#: The packages whose versions a result records (those that move the numbers).
PACKAGES = ("stereo_servo", "mujoco", "numpy", "scipy", "opencv-python-headless", "pin", "example-robot-data")


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def provenance(command: str) -> dict[str, Any]:
    """The provenance block of a result produced by ``command`` (as a user would type it)."""
    from .bench import _git_state, machine_info

    info = machine_info()
    git = info.pop("git", None) or _git_state() or {}
    return {
        "command": command,
        "commit": git.get("commit"),
        "modified": git.get("modified", []),
        "machine": {"cpu": info.get("cpu"), "cores": info.get("cores"), "memory_gib": info.get("memory_gib"),
                    "platform": info.get("platform"), "python": info.get("python"),
                    "load_average": info.get("load_average")},
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "packages": {p: _version(p) for p in PACKAGES},
    }


def check_provenance(data: dict[str, Any], source: str) -> dict[str, Any]:
    """``data``'s provenance block, or ValueError naming ``source`` and the missing keys."""
    prov = data.get("provenance") if isinstance(data, dict) else None
    if not isinstance(prov, dict):
        raise ValueError(f"{source}: no 'provenance' block; a recorded result must say its command, commit, "
                         f"machine, date and packages ({', '.join(PROVENANCE_KEYS)})")
    missing = [k for k in PROVENANCE_KEYS if k not in prov]
    if missing:
        raise ValueError(f"{source}: provenance lacks {', '.join(missing)}")
    return prov

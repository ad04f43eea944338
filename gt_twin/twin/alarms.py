"""Active alarms and their history (``twin/alarms``, docs/monitoring.md "Warnings that say
what to do next")."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from gt_twin.twin.monitoring import LEVEL_NAMES, OK


@dataclass
class Alarm:
    """One active alarm (a channel, or ``unit`` for the MEWMA)."""

    source: str  # channel or "unit"
    level: int
    since_s: float  # s from the monitor's first residual
    method: str
    size: float = 0.0  # engineering units, beyond the reference
    unit: str = ""
    channels: tuple[str, ...] = ()

    def text(self) -> str:
        lv = LEVEL_NAMES[self.level]
        if self.source == "unit":
            return (f"{lv} unit (MEWMA) since {self.since_s:.0f} s, mostly "
                    f"{', '.join(self.channels)}")
        return (f"{lv} {self.source} {self.size:+.3g} {self.unit} beyond the reference "
                f"since {self.since_s:.0f} s ({self.method})")

    def as_dict(self) -> dict[str, Any]:
        return {"source": self.source, "level": LEVEL_NAMES[self.level],
                "since_s": round(self.since_s, 3), "method": self.method,
                "size": self.size, "unit": self.unit, "channels": list(self.channels),
                "text": self.text()}


class AlarmBook:
    """Active alarms and their history (raised, escalated, cleared) for ``twin/alarms``."""

    def __init__(self, keep: int = 100) -> None:
        self.active: dict[str, Alarm] = {}
        self.history: deque[dict[str, Any]] = deque(maxlen=keep)
        self.version = 0  # bumped at every change (the node publishes on change)

    def set(self, source: str, level: int, t_s: float, method: str, size: float = 0.0,
            unit: str = "", channels: tuple[str, ...] = ()) -> None:
        a = self.active.get(source)
        if level <= OK:
            if a is not None:
                del self.active[source]
                self.history.append({"event": "cleared", "t_s": round(t_s, 3),
                                     **a.as_dict()})
                self.version += 1
            return
        if a is None or level != a.level:
            since = t_s if a is None else a.since_s
            new = Alarm(source, level, since, method, size, unit, channels)
            self.active[source] = new
            self.history.append({"event": "raised" if a is None else "changed",
                                 "t_s": round(t_s, 3), **new.as_dict()})
            self.version += 1
        else:
            if channels != a.channels:  # the MEWMA names another channel: publish it
                self.version += 1
            a.size, a.channels = size, channels

    def in_alarm(self) -> bool:
        return bool(self.active)

    def as_dict(self) -> dict[str, Any]:
        return {"active": [a.as_dict() for a in self.active.values()],
                "history": list(self.history)}

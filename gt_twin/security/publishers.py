"""Who feeds the twin, and what it refused: the twin's ``security`` diagnostic (ROS-free).

:class:`PublisherWatch` is given the publisher node names of each plant topic (the node
asks the ROS graph, ``get_publishers_info_by_topic``, at every /diagnostics tick) and says

* ERROR when a publisher is not in the allow-list (``allowed_publishers``; empty: none);
* WARN when a topic has more than one publisher, or for ``hold_s`` after its publisher set
  changed (a second source on ``plant/inputs`` is a configuration error or an intrusion);
* OK otherwise.

The first non-empty set of a topic is its baseline; a topic whose publishers are gone
(0 publishers) keeps its last set, so a plant bridge that restarts under its own name is
no change, one that comes back under another name is. :class:`SecurityLog` keeps the
refused writes (factor parameters under the production profile, records that fail the
checks): ERROR for ``hold_s`` after a refusal, WARN afterwards, the last reason always in
the message. Node names are what a peer claims: without SROS2 they can be spoofed
(docs/security.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from gt_twin.twin.health import Diagnostic
from gt_twin.twin.monitoring import ERROR, OK, WARN

HOLD_S = 60.0  # s a change of a publisher set (WARN) or a refusal (ERROR) stays raised


@dataclass
class _Topic:
    baseline: tuple[str, ...] = ()
    current: tuple[str, ...] = ()
    changes: int = 0
    changed_s: float | None = None
    last_change: str = ""


class PublisherWatch:
    """Publisher sets of the plant topics (names fully qualified: ``/unit1/plant``)."""

    def __init__(self, topics: Sequence[str], allowed: Iterable[str] = (),
                 hold_s: float = HOLD_S) -> None:
        self.topics = {t: _Topic() for t in topics}
        self.allowed = {a for a in (str(x).strip() for x in allowed) if a}
        self.hold_s = float(hold_s)

    def update(self, topic: str, publishers: Iterable[str], now_s: float) -> None:
        """The publishers of ``topic`` seen at ``now_s`` (monotonic s)."""
        st = self.topics.setdefault(topic, _Topic())
        names = tuple(sorted(publishers))
        st.current = names
        if not names:
            return
        if not st.baseline:
            st.baseline = names
            return
        if names != st.baseline:
            st.changes += 1
            st.changed_s = now_s
            st.last_change = f"{', '.join(st.baseline)} -> {', '.join(names)}"
            st.baseline = names

    def status(self, now_s: float) -> tuple[int, list[str], dict[str, str]]:
        """(level, problems, values) over all topics."""
        level, problems, values = OK, [], {}
        for topic, st in self.topics.items():
            values[f"publishers {topic}"] = ", ".join(st.current) or "none"
            values[f"publisher_changes {topic}"] = str(st.changes)
            if st.last_change:
                values[f"last_change {topic}"] = st.last_change
            foreign = [n for n in st.current if self.allowed and n not in self.allowed]
            if foreign:
                level = max(level, ERROR)
                problems.append(f"{topic}: publisher(s) {', '.join(foreign)} not in "
                                f"allowed_publishers [{', '.join(sorted(self.allowed))}]")
            if len(st.current) > 1:
                level = max(level, WARN)
                problems.append(f"{topic}: {len(st.current)} publishers "
                                f"({', '.join(st.current)}); expected one plant source")
            if st.changed_s is not None and now_s - st.changed_s < self.hold_s:
                level = max(level, WARN)
                problems.append(f"{topic}: publisher set changed {now_s - st.changed_s:.0f} s "
                                f"ago ({st.last_change})")
        return level, problems, values


@dataclass
class SecurityLog:
    """Refused and accepted writes of factors (what /diagnostics reports)."""

    hold_s: float = HOLD_S
    refusals: int = 0
    last_refusal: str = ""
    refused_s: float | None = None
    records_applied: int = 0
    last_applied: str = ""
    notes: list[str] = field(default_factory=list)  # standing configuration problems (ERROR)

    def refuse(self, reason: str, now_s: float) -> None:
        self.refusals += 1
        self.last_refusal = reason
        self.refused_s = now_s

    def applied(self, what: str) -> None:
        self.records_applied += 1
        self.last_applied = what

    def status(self, now_s: float) -> tuple[int, list[str], dict[str, str]]:
        level, problems = OK, list(self.notes)
        if self.notes:
            level = ERROR
        if self.refused_s is not None:
            age = now_s - self.refused_s
            level = max(level, ERROR if age < self.hold_s else WARN)
            problems.append(f"refused {age:.0f} s ago: {self.last_refusal}")
        values = {"refusals": str(self.refusals), "last_refusal": self.last_refusal,
                  "records_applied": str(self.records_applied),
                  "last_record_applied": self.last_applied}
        return level, problems, values


def security_status(name: str, hardware_id: str, profile: dict[str, str],
                    log: SecurityLog, watch: PublisherWatch | None, now_s: float
                    ) -> Diagnostic:
    """One ``<node>: security`` status: the profile, the refusals and the publisher sets."""
    level, problems, values = log.status(now_s)
    if watch is not None:
        lw, pw, vw = watch.status(now_s)
        level, problems, values = max(level, lw), problems + pw, {**values, **vw}
    msg = "; ".join(problems) if problems else (
        f"factor_source {profile.get('factor_source', '?')}; one publisher per plant topic, "
        "no refused write")
    return Diagnostic(name=name, level=level, message=msg, hardware_id=hardware_id,
                      values={**profile, **values})

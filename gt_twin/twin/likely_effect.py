"""The likely effect behind the twin's active residual warnings (issue 15; ROS-free).

The calibrator publishes its diagnosis of the newest logged window against the last
accepted reference on ``calibrator/diagnosis`` (JSON, docs/calibrator.md "Diagnosis").
:class:`LikelyEffect` keeps the last one that named a library effect and attaches it to the
twin's active alarms whose time overlaps the diagnosed window: the /diagnostics message of
the channel (and of ``residual unit``) and the ``likely_effect`` field of each alarm in
``twin/alarms``. A later diagnosis that names no effect (``none``, ``model_form``,
``unexplained``) or that could not run replaces it: then nothing is attached.
Times: plant time, UTC epoch s (the alarms' ``since_s`` count from the monitor's origin).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import replace
from datetime import datetime, timezone
from typing import Any

from gt_twin.twin.health import Diagnostic

NOT_AN_EFFECT = ("none", "model_form", "unexplained")


def _hm(t: float) -> str:
    return datetime.fromtimestamp(t, timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


class LikelyEffect:
    """The calibrator's last diagnosis as the twin uses it (``update`` per message)."""

    def __init__(self) -> None:
        self.diagnosis: dict[str, Any] | None = None  # the last message naming an effect
        self.version = 0  # bumped at every change (the node republishes twin/alarms)

    def update(self, text: str) -> str:
        """Take one ``calibrator/diagnosis`` message; '' or why it was ignored (one line)."""
        try:
            msg = json.loads(text)
        except ValueError:
            return "calibrator/diagnosis ignored: not JSON"
        if not isinstance(msg, dict):
            return "calibrator/diagnosis ignored: not a JSON object"
        verdict = msg.get("verdict")
        if msg.get("code") != "diagnosed" or not verdict or verdict in NOT_AN_EFFECT:
            new = None  # skipped, failed, or nothing named: nothing to attach
        else:
            try:
                start, end = (float(msg["window"]["start"]), float(msg["window"]["end"]))
            except (KeyError, TypeError, ValueError):
                return "calibrator/diagnosis ignored: an effect without its window"
            if not (math.isfinite(start) and math.isfinite(end) and end >= start):
                return "calibrator/diagnosis ignored: window not finite"
            new = {**msg, "window": {"start": start, "end": end}}
        if new != self.diagnosis:
            self.diagnosis = new
            self.version += 1
        return ""

    def text(self) -> str:
        """'likely effect: ...' in engineering units ('' when none)."""
        from gt_twin.units import effect_param, shrinkage_text

        d = self.diagnosis
        if d is None:
            return ""
        params = ", ".join(effect_param(k, v) for k, v in (d.get("params") or {}).items()
                           if isinstance(v, (int, float)))
        w = d["window"]
        return (f"likely effect: {d.get('effect') or d.get('verdict')} (calibrator diagnosis "
                f"of {_hm(w['start'])} - {_hm(w['end'])}"
                + (f": {params}" if params else "")
                + f"; {shrinkage_text(d.get('shrinkage'))} of the change explained)")

    def overlaps(self, since_abs_s: float | None) -> bool:
        """An alarm active since ``since_abs_s`` (plant time s; it lasts until now) overlaps
        the diagnosed window when it began before the window's end."""
        d = self.diagnosis
        return (d is not None and since_abs_s is not None and math.isfinite(since_abs_s)
                and since_abs_s <= d["window"]["end"])

    def field(self) -> dict[str, Any]:
        """The ``likely_effect`` JSON of an overlapping alarm."""
        d = self.diagnosis or {}
        return {"effect": d.get("effect") or d.get("verdict"), "params": d.get("params"),
                "shrinkage": d.get("shrinkage"), "window": d.get("window"),
                "reference": d.get("reference"), "diagnosed_at": d.get("time"),
                "text": self.text()}

    # ------------------------------------------------------------------ attaching
    def annotate(self, diagnostics: Sequence[Diagnostic], monitor: Any, name: str
                 ) -> list[Diagnostic]:
        """``diagnostics`` with the likely effect added to ``<name>: residual <ch>`` (and
        ``residual unit``) whose active alarm overlaps the diagnosed window."""
        out = list(diagnostics)
        if self.diagnosis is None or monitor is None or monitor.origin_s is None:
            return out
        active = monitor.alarms.active
        prefix = f"{name}: residual "
        for i, d in enumerate(out):
            src = d.name.removeprefix(prefix) if d.name.startswith(prefix) else None
            a = active.get(src) if src is not None else None
            if a is not None and self.overlaps(monitor.origin_s + a.since_s):
                out[i] = replace(d, message=f"{d.message}; {self.text()}",
                                 values={**d.values, "likely_effect":
                                         str(self.field()["effect"])})
        return out

    def alarms_json(self, text: str, monitor: Any) -> str:
        """``twin/alarms`` JSON with ``likely_effect`` on every active alarm (null unless it
        overlaps the diagnosed window)."""
        body = json.loads(text)
        origin = getattr(monitor, "origin_s", None)
        for a in body.get("active", []):
            since = origin + float(a["since_s"]) if origin is not None else None
            a["likely_effect"] = self.field() if self.overlaps(since) else None
        return json.dumps(body, allow_nan=False, default=float)

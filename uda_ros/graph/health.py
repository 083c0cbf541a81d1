"""One node's health as /diagnostics reports it (diagnostic_msgs/DiagnosticStatus): counters, last error, level.

ROS-free, so the rule is tested without a graph: ERROR while the node reports a stall (faults.StallWatch) or
after an error in the last RECENT_S, WARN after a warning or a newly dropped frame in that time, else OK.
The nodes feed it from what they count already: their warnings and errors (nodes/runtime.WarnOnce), their
stall watch (inputs, outputs) and their progress fields (report_progress).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
#: Seconds a warning, an error or a drop keeps the level raised: a camera's one bad frame is not a lasting fault.
RECENT_S = 10.0
#: Progress fields that count a node's frames out (the first present), frames in, frames given up, queue depth.
OUT_FIELDS = ("played", "segmented", "integrated", "rendered", "refined")
IN_FIELDS = ("received",)
DROP_FIELDS = ("dropped", "lost")
QUEUE_FIELDS = ("queue",)


def _first(fields: Mapping[str, Any], names: tuple[str, ...]) -> int | None:
    return next((int(fields[n]) for n in names if isinstance(fields.get(n), int | float)), None)


class NodeHealth:
    """Counters and the last problem of one node; thread-safe (workers warn, timers read)."""

    def __init__(self, name: str, clock: Callable[[], float] = time.monotonic) -> None:
        self.name, self._clock = name, clock
        self.frames_in = self.frames_out = self.dropped = self.queue = 0
        self.warnings = self.errors = 0
        self.stall: str | None = None
        self.last_error = ""
        self._error_at = self._warning_at = self._dropped_at = None
        self._last_warning = ""
        self._watched = False  # a stall watch's counts stand for frames in/out over the progress fields'
        self._lock = threading.Lock()

    def warned(self, text: str) -> None:
        with self._lock:
            self.warnings += 1
            self._last_warning, self._warning_at = text, self._clock()

    def failed(self, text: str) -> None:
        with self._lock:
            self.errors += 1
            self.last_error, self._error_at = text, self._clock()

    def counts(self, inputs: int, outputs: int, stall: str | None) -> None:
        """A stall watch's check: its inputs and outputs are the frames in and out, its reason the stall."""
        with self._lock:
            self._watched = True
            self.frames_in, self.frames_out, self.stall = inputs, outputs, stall

    def progress(self, fields: Mapping[str, Any]) -> None:
        """The node's progress fields (report_progress): the counters among them that a stall watch does not give
        (every node that reports a stall has a watch)."""
        with self._lock:
            if not self._watched:
                self.frames_out = _first(fields, OUT_FIELDS) or self.frames_out
                self.frames_in = _first(fields, IN_FIELDS) or self.frames_in
            dropped = _first(fields, DROP_FIELDS)
            if dropped is not None and dropped > self.dropped:
                self.dropped, self._dropped_at = dropped, self._clock()
            self.queue = _first(fields, QUEUE_FIELDS) or 0

    def _recent(self, at: float | None, now: float) -> bool:
        return at is not None and now - at < RECENT_S

    def level(self) -> int:
        now = self._clock()
        with self._lock:
            if self.stall or self._recent(self._error_at, now):
                return ERROR
            if self._recent(self._warning_at, now) or self._recent(self._dropped_at, now):
                return WARN
            return OK

    def message(self) -> str:
        """The DiagnosticStatus message: why the level is what it is."""
        level, now = self.level(), self._clock()
        with self._lock:
            if level == ERROR:
                return f"stalled: {self.stall}" if self.stall else self.last_error
            if level == WARN:
                return self._last_warning if self._recent(self._warning_at, now) else f"{self.dropped} frames dropped"
            return "running"

    def values(self) -> dict[str, str]:
        """The DiagnosticStatus key-values (docs/ROBOT.md, Diagnostics)."""
        now = self._clock()
        with self._lock:
            age = f"{now - self._error_at:.0f}" if self._error_at is not None else ""
            return {"frames in": str(self.frames_in), "frames out": str(self.frames_out),
                    "dropped": str(self.dropped), "queue": str(self.queue), "warnings": str(self.warnings),
                    "errors": str(self.errors), "last error": self.last_error, "last error age s": age}

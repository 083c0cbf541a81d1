"""What the graph's nodes do about faults of their input: time jumps (the clock goes back) and stalls.

ROS-free, so the nodes and a launcher share one home of the settings (FaultConfig, declared by the
player, mapping, render, refine and trainer nodes) and of the stall rule (StallWatch).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

TIME_JUMP_ACTIONS = ("keep_map", "reset_map")


@dataclass(frozen=True)
class FaultConfig:
    #: After a backward time jump (a new walk, a bag played again, a reset clock): keep_map goes on filling the
    #: map and keeps the keyframes; reset_map starts an empty map and drops the keyframes kept before it.
    on_time_jump: str = "keep_map"
    #: Seconds of input without output after which a stage says it is stalled, and why.
    stall_s: float = 30.0

    def __post_init__(self) -> None:
        if self.on_time_jump not in TIME_JUMP_ACTIONS:
            raise ValueError(f"on_time_jump must be one of {', '.join(TIME_JUMP_ACTIONS)}, got {self.on_time_jump!r}")
        if self.stall_s <= 0:
            raise ValueError(f"stall_s must be positive, got {self.stall_s}")

    @property
    def reset_map(self) -> bool:
        return self.on_time_jump == "reset_map"


#: FaultConfig's fields as node parameters, with their descriptions.
PARAMETERS = {
    "on_time_jump": "after the clock goes back (a bag played again, a new walk, a reset clock: every synced topic "
                    "behind the frames matched): keep_map (go on with the map and keyframes) or reset_map (an empty "
                    "map; earlier keyframes dropped); the same in every node (docs/ROBOT.md \"Faults and restarts\")",
    "stall_s": "seconds of input without output after which the node logs that it is stalled, and why",
}


class StallWatch:
    """A stage is stalled when its input goes on arriving but it has put nothing out for stall_s.

    check() is called periodically with running counts; `stalled` holds the current reason (None when not).
    """

    def __init__(self, stage: str, stall_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.stage, self.stall_s, self._clock = stage, stall_s, clock
        self._outputs: int | None = None
        self._inputs_then = 0
        self._since = clock()
        self.stalled: str | None = None

    def check(self, inputs: int, outputs: int, why: str) -> str | None:
        """Returns a line to log when a stall starts or ends, else None."""
        now = self._clock()
        if outputs != self._outputs:
            ended = self.stalled is not None and self._outputs is not None
            self._outputs, self._inputs_then, self._since, self.stalled = outputs, inputs, now, None
            return f"{self.stage}: frames come out again ({outputs} so far)" if ended else None
        idle, arrived = now - self._since, inputs - self._inputs_then
        if idle < self.stall_s or arrived <= 0:
            return None
        started = self.stalled is None
        self.stalled = f"{self.stage}: 0 frames in {idle:.0f} s while {arrived} messages arrived ({why})"
        return f"stalled: {self.stalled}" if started else None

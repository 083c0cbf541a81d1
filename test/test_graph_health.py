"""NodeHealth without ROS: the level rule of /diagnostics and where its counters come from."""

from __future__ import annotations

from uda_ros.graph import health as h
from uda_ros.graph.faults import StallWatch


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_idle_node_is_ok_with_every_key():
    state = h.NodeHealth("mapping_node", Clock())
    assert state.level() == h.OK and state.message() == "running"
    assert state.values() == {"frames in": "0", "frames out": "0", "dropped": "0", "queue": "0", "warnings": "0",
                              "errors": "0", "last error": "", "last error age s": ""}


def test_warnings_and_drops_warn_errors_and_stalls_are_errors_while_recent():
    clock = Clock()
    state = h.NodeHealth("segmentation_node", clock)
    state.warned("/camera/color/image_raw: bad frame")
    assert state.level() == h.WARN and "bad frame" in state.message()
    clock.now += h.RECENT_S
    assert state.level() == h.OK
    state.progress({"segmented": 5, "received": 9, "dropped": 4})
    assert state.level() == h.WARN and state.message() == "4 frames dropped"
    assert (state.frames_in, state.frames_out, state.dropped) == (9, 5, 4)
    clock.now += h.RECENT_S
    state.progress({"segmented": 6, "received": 10, "dropped": 4})  # no new drop: the level falls back
    assert state.level() == h.OK
    state.failed("callback: callback skipped after an unexpected error (KeyError: 'x')")
    assert state.level() == h.ERROR and "KeyError" in state.message()
    clock.now += 3.0
    assert state.values()["last error age s"] == "3" and state.values()["errors"] == "1"
    clock.now += h.RECENT_S
    assert state.level() == h.OK and "KeyError" in state.values()["last error"]  # kept, but no longer an error


def test_a_stall_watch_gives_frames_and_the_stall_over_the_progress_fields():
    clock = Clock()
    state = h.NodeHealth("mapping_node", clock)
    watch = StallWatch("mapping", 5.0, clock)
    for inputs in (0, 10):
        watch.check(inputs, 0, "sync waits for depth")
        state.counts(inputs, 0, watch.stalled)
        clock.now += 6.0
    watch.check(20, 0, "sync waits for depth")
    state.counts(20, 0, watch.stalled)
    state.progress({"integrated": 99, "stall": None, "queue": 3})
    assert (state.frames_in, state.frames_out, state.queue) == (20, 0, 3)
    assert state.level() == h.ERROR and state.message().startswith("stalled: mapping: 0 frames")
    watch.check(21, 1, "")
    state.counts(21, 1, watch.stalled)
    assert state.level() == h.OK


def test_progress_counts_frames_and_lost_frames_of_a_node_without_a_watch():
    state = h.NodeHealth("bag_player_node", Clock())
    state.progress({"played": 7, "frames": 10, "lost": 1})
    assert (state.frames_in, state.frames_out, state.dropped, state.level()) == (0, 7, 1, h.WARN)

"""The bag player's clock and acknowledgements without ROS (uda_ros.graph.playback)."""

from __future__ import annotations

import threading

from uda_ros.graph.playback import Acks, RateClock


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_frames_are_due_at_the_rate_and_the_clock_restarts_where_the_rate_changes():
    clock = Clock()
    rates = RateClock(2.0, 0.0, clock)
    assert rates.delay(0, test=False) == 0.0  # the first frame starts the clock
    assert rates.delay(3_000_000_000, test=False) == 1.5  # 3 s of bag at 2x
    clock.now += 1.0
    assert rates.delay(4_000_000_000, test=False) == 1.0
    assert rates.delay(5_000_000_000, test=True) == 0.0 and rates.rate == 0.0  # test frames as fast as acknowledged
    assert rates.delay(6_000_000_000, test=False) == 0.0 and rates.rate == 2.0  # back at 2x from here
    assert rates.delay(8_000_000_000, test=False) == 1.0
    rates.restart()  # after a pause
    assert rates.delay(9_000_000_000, test=False) == 0.0


def test_a_negative_test_rate_plays_the_test_frames_at_the_rate():
    rates = RateClock(1.0, -1.0, Clock())
    rates.delay(0, test=False)
    assert rates.delay(2_000_000_000, test=True) == 2.0 and rates.rate == 1.0


def test_acks_wait_for_every_topic_and_forget_older_stamps():
    acks, stopping = Acks(), threading.Event()
    acks.watch("a")
    acks.watch("b")
    acks.add("a", 5)
    acks.add("b", 5)
    acks.add("a", 7)
    assert acks.wait(5, ["a", "b"], 0.01, stopping) == []
    assert acks.wait(5, ["a"], 0.01, stopping) == ["a"]  # stamps up to the one waited for are forgotten
    assert acks.wait(7, ["a", "b"], 0.01, stopping) == ["b"]
    later = threading.Timer(0.05, acks.add, ("b", 9))
    later.start()
    assert acks.wait(9, ["b"], 5.0, stopping) == []
    stopping.set()
    assert acks.wait(11, ["a"], 5.0, stopping) == []  # a closing node waits no more

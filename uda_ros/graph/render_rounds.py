"""The render node's side of the adaptation rounds, ROS-free: its adapt frames, its keyframes on disk and what
the trainer's /uda/round/status tells it.

FrameInput pairs camera_info and pose into adapt frames and notices the clock going back; KeyframeBook keeps the keyframes (pose, intrinsics) in RUN_DIR/render/keyframes, selects them
(rounds.KeyframeSelector), schedules the rounds over them (rounds.RoundScheduler) and saves that state after every
change, so a restarted render node resumes.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.pose_match import Offer, PoseMatcher
from uda_ros.graph.rounds import KeyframeConfig, KeyframeSelector, Round, RoundConfig, RoundScheduler
from uda_ros.graph.sync import ExactStampSync, StampRejected, TimeJump
from uda_ros.io.atomic import write_json

OVER = ("done", "failed")


class FrameInput:
    """A frame is camera_info + pose at one stamp (PoseMatcher); a sync over the two topics only notices the clock
    going back, after which the matching starts again. Each method returns the time jump (None: none) and the adapt
    frames it completes, made lazily (PoseMatcher)."""

    def __init__(self, info_topic: str, pose_topic: str) -> None:
        self.info_topic, self.pose_topic = info_topic, pose_topic
        self.poses = PoseMatcher()
        self.jumps = ExactStampSync([info_topic, pose_topic])
        self.camera: CameraIntrinsics | None = None  # the latest intrinsics, which the frames get
        self.frames_in = 0  # posed adapt frames heard: the stall check's input count

    def camera_info(self, stamp: int, camera: CameraIntrinsics, test: bool) -> tuple[TimeJump | None, Iterator[Offer]]:
        self.camera = camera
        jump = self._clock(self.info_topic, stamp)
        return jump, self.poses.camera_info(stamp, test=test)

    def pose(self, stamp: int, pose: np.ndarray, test: bool) -> tuple[TimeJump | None, Iterator[Offer]]:
        jump = self._clock(self.pose_topic, stamp)
        if test:
            return jump, iter(())
        self.frames_in += 1
        return jump, self.poses.pose(stamp, pose)

    def _clock(self, topic: str, stamp: int) -> TimeJump | None:
        try:
            match = self.jumps.add(topic, stamp, None)
        except StampRejected:
            return None  # a repeated or stray stamp: the keyframe checks judge the frame itself
        if match is None or match.jump is None:
            return None
        self.poses = PoseMatcher()
        return match.jump


@dataclass(frozen=True)
class Taken:
    """What one offered frame changed, for the node to announce."""

    keyframe: int | None = None  # the keyframe to announce (None: the frame is none)
    dropped: tuple[int, ...] = ()  # keyframes the cap dropped for it
    cap_reached: bool = False  # the first keyframes the cap dropped


class KeyframeBook:
    """Keyframes and rounds of one run directory's render state (RUN_DIR/render)."""

    def __init__(self, state_dir: Path, rounds: RoundConfig, keyframes: KeyframeConfig) -> None:
        self.state_path = Path(state_dir) / "state.json"
        self.store = FrameStore(Path(state_dir) / "keyframes")
        state = json.loads(self.state_path.read_text()) if self.state_path.exists() else {}
        self.resumed = bool(state)
        self.scheduler = RoundScheduler(rounds, state.get("scheduler"))
        self.selector = KeyframeSelector(keyframes, state.get("selector"))
        self.offers = 0  # adapt frames offered to the selector: the stall check's output count

    def offer(self, stamp: int, pose: np.ndarray | None, camera: CameraIntrinsics, room: int | None) -> Taken:
        """An adapt frame (pose None: one that never got a pose) for the selector; a keyframe is stored."""
        if stamp <= self.scheduler.last_stamp:
            raise InputError(f"frame at {stamp} ns is not newer than the last keyframe; skipped")
        self.offers += 1
        if not self.selector.offer(pose):
            return Taken()
        self.store.put_many(stamp, {"camera": camera.to_array(), **({} if pose is None else {"pose": pose})})
        if stamp in self.scheduler.keyframes:  # taken again after a time jump (keep_map): announced again only
            return Taken(stamp)
        dropped = tuple(self.scheduler.add_keyframe(stamp, room))
        for old in dropped:
            self.store.drop(old)
        self.save()
        return Taken(stamp, dropped, bool(dropped) and self.scheduler.dropped == len(dropped))

    def time_jump(self, reset_map: bool) -> list[int]:
        """The selection starts again; with reset_map the keyframes kept so far are dropped (returned)."""
        self.selector = KeyframeSelector(self.selector.cfg)
        dropped = self.scheduler.time_jump(drop=reset_map)
        for old in dropped:
            self.store.drop(old)
        self.save()
        return dropped

    def start_round(self, final: bool) -> Round:
        """The next round (rounds.RoundScheduler.start_round), its keyframes without pose marked unposed."""
        rnd = self.scheduler.start_round(final=final)
        self.save()
        return dataclasses.replace(rnd, unposed=tuple(s for s in rnd.keyframes if not self.store.has(s, "pose")))

    def view(self, stamp: int) -> tuple[CameraIntrinsics, np.ndarray | None]:
        """A keyframe's intrinsics and pose (None: never posed)."""
        pose = self.store.get(stamp, "pose") if self.store.has(stamp, "pose") else None
        return CameraIntrinsics.from_array(self.store.get(stamp, "camera")), pose

    def save(self) -> None:
        write_json(self.state_path, {"scheduler": self.scheduler.to_dict(), "selector": self.selector.to_dict()})


@dataclass
class RoundGate:
    """When the render node starts a round: one is due (or the final one was asked for on /uda/adapt) and the
    trainer has finished the round before, or gave no news of it for wait_s. Counts what the progress reports."""

    wait_s: float
    final_requested: bool = False
    final_round: int | None = None  # index of the final round, once started
    coalesced: int = 0  # due rounds folded into later ones while the trainer was busy
    started_at: float = -float("inf")  # monotonic time the last round started

    def wanted(self, due: bool) -> bool | None:
        """None: no round now; else whether the round to start is the final one."""
        return True if self.final_requested else (False if due else None)

    def trainer_idle(self, status: Mapping[str, Any], rounds_started: int, now: float) -> tuple[bool, str | None]:
        """(whether the next round may start, the warning to log when it starts without the trainer's news)."""
        if finished(status, rounds_started):
            return True, None
        if now - self.started_at > self.wait_s:
            return True, f"trainer has not finished round {rounds_started - 1} in {self.wait_s:.0f} s; starting the next"
        return False, None

    def started(self, rnd: Round, now: float) -> str:
        """Books the round just started; returns its log line's tail (the due rounds folded into it)."""
        if rnd.final:
            self.final_requested, self.final_round = False, rnd.index
        self.started_at = now
        self.coalesced += rnd.coalesced
        return f", {rnd.coalesced} due round(s) coalesced into it (the trainer was busy)" if rnd.coalesced else ""


def releases(status: Mapping[str, Any], rounds_started: int) -> bool:
    """The trainer took the last round started (its keyframes may be dropped by the cap again)."""
    return status.get("round") == rounds_started - 1 and status.get("state") in ("training", *OVER)


def finished(status: Mapping[str, Any], rounds_started: int) -> bool:
    """The trainer has finished the last round started, or never got one."""
    last = rounds_started - 1
    return last < 0 or (status.get("round") == last and status.get("state") in OVER)


def collecting(status: Mapping[str, Any], rnd: Round) -> bool:
    """The trainer is collecting (or past collecting) the round."""
    return status.get("round") == rnd.index and status.get("state") != "idle"

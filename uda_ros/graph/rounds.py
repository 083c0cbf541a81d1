"""Adaptation rounds of the node graph: which frames are keyframes and when a round runs (what the
trainer does in one: graph/trainer_round.py).

Modes (RoundConfig.mode):
* "end_of_sequence" (the paper's protocol): one round after the mapping run, when the player
  reaches the end of its bag or someone calls the /uda/adapt service. It renders Y^MC for every
  keyframe from the finished map.
* "every_n_keyframes" (online): a round each time `every_n` new keyframes have been selected,
  rendered from the map built so far while mapping goes on with the newest model; a final round
  still runs at the end of the sequence. RoundConfig.continual says what a round trains on:
  "previous" (continual) fine-tunes each strategy's model of the round before on the new keyframes
  plus a replay memory of earlier ones (graph/replay.py: `replay` keyframes, balanced over the rooms
  seen); "cumulative" fine-tunes the source model on every keyframe kept so far. A round that falls
  due while the trainer still trains the one before is coalesced into the next (Round.coalesced).
  With keyframe_cap, at most that many keyframes are kept: the oldest not in the replay memory are
  dropped first (their stamps go out on /uda/keyframe/drop, so every node's store forgets them).

Keyframes are adapt frames taken every `stride` frames and, when a motion threshold is set, only
after the camera moved at least min_translation_m or turned at least min_rotation_deg since the
last keyframe (then frames without a valid pose never are: their motion is unknown). The defaults
(stride 1, no thresholds) take every adapt frame, as `uda-ros adapt` does; a frame without a pose
has no view of the map and gets an all-unlabeled Y^MC, as there.

The sequence description (SequenceInfo) is what the bag player announces: which stamps are test
frames (the last 20% of the bag, as in `uda-ros adapt`), and whether ground truth comes along.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from uda_ros.graph.replay import ReplayBuffer

def json_object(text: str, fields: Mapping[str, type | tuple[type, ...]], *,
                required: Sequence[str] = ()) -> dict[str, Any]:
    """`text` parsed as a JSON object whose keys in `fields` (when present and not null) have those types.

    ValueError, one line, for anything else: the graph's JSON state topics are checked where they arrive.
    bool is not accepted for int (JSON true is no round index).
    """
    try:
        data = json.loads(text)
    except ValueError:
        raise ValueError(f"not JSON: {text[:60]!r}") from None
    if not isinstance(data, dict):
        raise ValueError(f"expected a JSON object, got {text[:60]!r}")
    for key in required:
        if key not in data:
            raise ValueError(f"no {key!r} in {text[:60]!r}")
    for key, kind in fields.items():
        kinds = kind if isinstance(kind, tuple) else (kind,)
        value = data.get(key)
        if value is None:
            continue
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            names = " or ".join(k.__name__ for k in kinds)
            raise ValueError(f"{key} is {json.dumps(value)[:40]}, expected {names}")
    return data


#: States of a round on /uda/round/status (the trainer's), in order.
ROUND_STATES = ("idle", "collecting", "training", "done", "failed")


def parse_round_status(text: str) -> dict[str, Any]:
    """The trainer's /uda/round/status message, checked; ValueError for anything else (e.g. "[1, 2]")."""
    data = json_object(text, {"round": int, "state": str, "keyframes": int, "checkpoint": str, "report": str,
                              "sha256": str, "error": str}, required=("round", "state"))
    if data["round"] < 0 or data["state"] not in ROUND_STATES:
        raise ValueError(f"round {data['round']} state {data['state']!r}: expected round >= 0 and a state of "
                         f"{', '.join(ROUND_STATES)}")
    return data


RoundMode = Literal["end_of_sequence", "every_n_keyframes"]
Continual = Literal["previous", "cumulative"]
CONTINUAL_MODES: tuple[str, ...] = ("previous", "cumulative")
#: Label-store name of the render node's per-keyframe hit mask (1 = the Y^MC pixel came from a real map hit).
MC_HIT = "mc_hit"
#: Label-store name of the render node's per-keyframe confidence image (RenderResult.confidence, 0..255).
MC_CONFIDENCE = "mc_confidence"
#: Label-store name of the pixels a 3D instance painted in a keyframe's Y^IR3D (graph/instance_round.py).
INSTANCE_HIT = "instance_hit"
ROUND_MODES: tuple[str, ...] = ("end_of_sequence", "every_n_keyframes")


@dataclass(frozen=True)
class SequenceInfo:
    """What the graph knows about the sequence being played; a live robot has the default (all adapt)."""

    source: str = "live"
    frames: int | None = None
    adapt_frames: int | None = None
    #: Frames stamped at or after this are test frames: segmented and evaluated, never mapped or trained on.
    test_start_ns: int | None = None
    has_semantic_gt: bool = False
    has_instance_gt: bool = False
    #: (first stamp, room index) in stamp order, adapt then test frames: from this stamp on the frames show
    #: that room of a simulated building (sim.json "rooms"); empty when the bag does not say.
    rooms: tuple[tuple[int, int], ...] = ()

    def is_test(self, stamp_ns: int) -> bool:
        return self.test_start_ns is not None and stamp_ns >= self.test_start_ns

    def room_of(self, stamp_ns: int) -> int | None:
        """The room a frame shows, None when unknown."""
        i = bisect.bisect_right([first for first, _ in self.rooms], stamp_ns) - 1
        return self.rooms[i][1] if i >= 0 else None

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "rooms": [list(r) for r in self.rooms]})

    @classmethod
    def from_json(cls, text: str) -> "SequenceInfo":
        """Raises ValueError for text that is not a sequence description (types checked: e.g. "[1, 2]" is none)."""
        try:
            # The player always writes every field: an object without them (e.g. {"round": -1}) is no description,
            # and taken as one it would turn every node's test split off.
            data = json_object(text, {"source": str, "frames": int, "adapt_frames": int, "test_start_ns": int,
                                      "has_semantic_gt": bool, "has_instance_gt": bool, "rooms": list},
                               required=("source", "frames", "adapt_frames"))
            rooms = data.get("rooms") or []
            if not all(isinstance(r, list) and len(r) == 2 and all(_is_count(v) for v in r) for r in rooms):
                raise ValueError("rooms must be [first stamp, room] pairs of integers >= 0")
            if any(b[0] < a[0] for a, b in zip(rooms, rooms[1:], strict=False)):
                raise ValueError("rooms must be in stamp order")
        except ValueError as exc:
            raise ValueError(f"not a sequence description: {exc}") from None
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data and k != "rooms"},
                   rooms=tuple((int(a), int(b)) for a, b in rooms))


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


# --- keyframes ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KeyframeConfig:
    stride: int = 1  # every stride-th posed adapt frame is a candidate
    min_translation_m: float = 0.0  # 0 = no translation threshold
    min_rotation_deg: float = 0.0  # 0 = no rotation threshold

    def __post_init__(self) -> None:
        if self.stride < 1 or self.min_translation_m < 0 or self.min_rotation_deg < 0:
            raise ValueError(f"KeyframeConfig needs stride >= 1 and thresholds >= 0, got {self}")


def rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of the relative rotation between two poses, in degrees."""
    r = np.asarray(a)[:3, :3].T @ np.asarray(b)[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


class KeyframeSelector:
    """Decides per posed adapt frame whether it is a keyframe; its state survives a restart via to_dict()."""

    def __init__(self, cfg: KeyframeConfig = KeyframeConfig(), state: Mapping[str, Any] | None = None) -> None:
        self.cfg = cfg
        state = state or {}
        self._since = int(state.get("since", cfg.stride - 1))  # candidates start with the first frame
        last = state.get("last_pose")
        self._last_pose = None if last is None else np.asarray(last, dtype=np.float64)

    def offer(self, pose: np.ndarray | None) -> bool:
        """pose None: a frame without a valid pose. It is a keyframe only by stride (its motion is unknown),
        as `uda-ros adapt` trains on every adapt frame; its Y^MC is all unlabeled."""
        self._since += 1
        if self._since < self.cfg.stride:
            return False
        thresholds = self.cfg.min_translation_m > 0 or self.cfg.min_rotation_deg > 0
        if pose is None:
            if thresholds:
                return False
            self._since = 0
            return True
        if self._last_pose is not None and thresholds:
            moved = self.cfg.min_translation_m > 0 and (
                np.linalg.norm(pose[:3, 3] - self._last_pose[:3, 3]) >= self.cfg.min_translation_m)
            turned = self.cfg.min_rotation_deg > 0 and rotation_deg(self._last_pose, pose) >= self.cfg.min_rotation_deg
            if not (moved or turned):
                return False
        self._since = 0
        self._last_pose = np.asarray(pose, dtype=np.float64).copy()
        return True

    def to_dict(self) -> dict[str, Any]:
        return {"since": self._since, "last_pose": None if self._last_pose is None else self._last_pose.tolist()}


# --- round scheduling -----------------------------------------------------------------------------


@dataclass(frozen=True)
class RoundConfig:
    mode: RoundMode = "end_of_sequence"
    every_n: int = 50  # every_n_keyframes: new keyframes per round
    continual: Continual = "previous"
    replay: int = 100  # previous: earlier keyframes replayed per round (0: none)
    keyframe_cap: int = 0  # keyframes kept at most (0: all)

    def __post_init__(self) -> None:
        if self.mode not in ROUND_MODES:
            raise ValueError(f"round mode must be one of {', '.join(ROUND_MODES)}, got {self.mode!r}")
        if self.continual not in CONTINUAL_MODES:
            raise ValueError(f"continual must be one of {', '.join(CONTINUAL_MODES)}, got {self.continual!r}")
        if self.every_n < 1:
            raise ValueError(f"every_n must be >= 1, got {self.every_n}")
        if self.replay < 0 or self.keyframe_cap < 0:
            raise ValueError(f"replay and keyframe_cap must be >= 0, got {self.replay} and {self.keyframe_cap}")
        if 0 < self.keyframe_cap <= self.replay + self.every_n:
            raise ValueError(f"keyframe_cap {self.keyframe_cap} must exceed replay + every_n ({self.replay} + "
                             f"{self.every_n}): a round's new keyframes and the memory have to fit")


@dataclass(frozen=True)
class Round:
    """One adaptation round: the keyframes whose Y^MC it renders and trains on, and whether it is final."""

    index: int
    keyframes: tuple[int, ...]
    final: bool
    #: The map the round's Y^MC is rendered from (filled in by the render node).
    map_snapshot: str = ""
    map_frames_integrated: int = 0
    voxel_size: float | None = None
    #: Keyframes without a valid pose (filled in by the render node): no Y^MC, so neither trained on nor scored.
    unposed: tuple[int, ...] = ()
    #: "previous": each strategy's model of the last finished round is fine-tuned; "cumulative": the source model.
    continual: str = "cumulative"
    #: Keyframes of earlier rounds among `keyframes` (the replay memory; continual "previous").
    replay: tuple[int, ...] = ()
    #: Due rounds that never started because the trainer was busy, folded into this one.
    coalesced: int = 0

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "keyframes": list(self.keyframes), "unposed": list(self.unposed),
                           "replay": list(self.replay)})

    @classmethod
    def from_json(cls, text: str) -> "Round":
        """Raises ValueError for text that is not a round announcement (types and keyframe order checked)."""
        try:
            data = json_object(text, {"index": int, "keyframes": list, "final": bool, "map_snapshot": str,
                                      "map_frames_integrated": int, "voxel_size": (int, float), "unposed": list,
                                      "continual": str, "replay": list, "coalesced": int},
                               required=("index", "keyframes", "final"))
            keyframes, unposed, replay = data["keyframes"], data.get("unposed") or [], data.get("replay") or []
            if not all(_is_count(s) for s in (*keyframes, *unposed, *replay)):
                raise ValueError("keyframes, unposed and replay must be stamps (integers >= 0)")
            if data.get("continual", "cumulative") not in CONTINUAL_MODES or (data.get("coalesced") or 0) < 0:
                raise ValueError(f"continual must be one of {', '.join(CONTINUAL_MODES)} and coalesced >= 0")
            if any(b <= a for a, b in zip(keyframes, keyframes[1:], strict=False)):
                raise ValueError("keyframe stamps must increase")
            if data["index"] < 0 or (data.get("voxel_size") is not None and not data["voxel_size"] > 0):
                raise ValueError("index must be >= 0 and voxel_size > 0")
        except ValueError as exc:
            raise ValueError(f"not a round announcement: {exc}") from None
        return cls(data["index"], tuple(keyframes), data["final"], data.get("map_snapshot") or "",
                   data.get("map_frames_integrated") or 0, data.get("voxel_size"), tuple(unposed),
                   data.get("continual") or "cumulative", tuple(replay), data.get("coalesced") or 0)


class RoundScheduler:
    """The keyframes kept, the replay memory and the rounds started; to_dict()/from state for restarts.

    A keyframe's group (what the replay memory balances over) is its room when the sequence says,
    else the round it first belongs to.
    """

    def __init__(self, cfg: RoundConfig = RoundConfig(), state: Mapping[str, Any] | None = None) -> None:
        self.cfg = cfg
        state = state or {}
        self.trained: list[int] = [int(s) for s in state.get("trained", [])]  # kept, in some round already
        self.pending: list[int] = [int(s) for s in state.get("pending", [])]  # kept, in no round yet
        self.groups: dict[int, int] = {int(k): int(v) for k, v in state.get("groups", {}).items()}
        self.replay = ReplayBuffer(cfg.replay, state.get("replay", []))
        self.rounds_started = int(state.get("rounds_started", 0))
        self.dropped = int(state.get("dropped", 0))
        self._since_round = int(state.get("since_round", 0))  # keyframes selected since the last round started
        self._last = int(state.get("last", -1))
        # The newest round's keyframes, until the trainer has read them (release_round).
        self._in_round: set[int] = {int(s) for s in state.get("in_round", [])}

    @property
    def keyframes(self) -> list[int]:
        """Every keyframe kept, in stamp order."""
        return self.trained + self.pending

    @property
    def last_stamp(self) -> int:
        """The newest keyframe's stamp, kept or not (-1 before the first)."""
        return self._last

    def add_keyframe(self, stamp_ns: int, group: int | None = None) -> list[int]:
        """Keeps a new keyframe; returns the keyframes dropped to stay within keyframe_cap (oldest first)."""
        if stamp_ns <= self._last:
            raise ValueError(f"keyframe {stamp_ns} ns is not newer than the last one {self._last} ns")
        self._last = int(stamp_ns)
        self.pending.append(int(stamp_ns))
        self.groups[int(stamp_ns)] = self.rounds_started if group is None else int(group)
        self._since_round += 1
        dropped = []
        cap = self.cfg.keyframe_cap
        while cap and len(self.trained) + len(self.pending) > cap:
            # The oldest keyframe that neither the replay memory nor the round the trainer has yet to read needs;
            # then the oldest new one; a keyframe of that round only when nothing else is left.
            keep = set(self.replay.members) | self._in_round
            old = next((s for s in self.trained if s not in keep), None)
            if old is None and self.pending:
                old = self.pending[0]
            old = self.trained[0] if old is None else old
            (self.pending if old in self.pending else self.trained).remove(old)
            self.groups.pop(old, None)
            dropped.append(old)
        self.dropped += len(dropped)
        return dropped

    def time_jump(self, *, drop: bool) -> list[int]:
        """The clock went back: keyframes older than the last one are taken again (a stamp already kept is not
        kept twice). drop: every keyframe kept is dropped too (the map they were rendered from is gone);
        returns those dropped."""
        self._last = -1
        if not drop:
            return []
        dropped = self.keyframes
        self.trained, self.pending, self.groups = [], [], {}
        self.replay = ReplayBuffer(self.cfg.replay, [])
        self._since_round, self._in_round = 0, set()
        self.dropped += len(dropped)
        return dropped

    def release_round(self) -> None:
        """The trainer has read the newest round's keyframes (it trains, or is done): the cap may drop them."""
        self._in_round = set()

    def due(self) -> bool:
        """An online round is due: every_n new keyframes since the last round started."""
        return self.cfg.mode == "every_n_keyframes" and self._since_round >= self.cfg.every_n

    def start_round(self, *, final: bool) -> Round:
        """The next round (raises ValueError when there is no keyframe): previous: the new keyframes and the
        rebalanced replay memory; cumulative: every keyframe kept."""
        if not self.keyframes:
            raise ValueError("no keyframes yet: nothing to adapt on")
        online = self.cfg.mode == "every_n_keyframes"
        # Rounds that fell due while the trainer was busy; a final round also covers the one due now.
        coalesced = max(0, self._since_round // self.cfg.every_n - (0 if final else 1)) if online else 0
        # An online round takes whole multiples of every_n new keyframes: those selected while the mapper writes
        # its snapshot wait for the next round, so how many a round gets does not depend on timing.
        left = min(len(self.pending), self._since_round % self.cfg.every_n) if online and not final else 0
        taken, self.pending = self.pending[:len(self.pending) - left], self.pending[len(self.pending) - left:]
        previous = self.cfg.continual == "previous" and online
        if previous:
            # The memory was chosen when its keyframes were trained (below), so the cap never dropped it.
            replay = tuple(self.replay.members)
            # A final round with no new keyframe (the walk ended on a round) still gives the report its round:
            # over the memory, or without one the newest keyframes again.
            new = taken or ([] if replay else self.trained[-self.cfg.every_n:])
            keyframes = tuple(sorted({*new, *replay}))
        else:
            replay, keyframes = (), tuple(self.trained + taken)
        r = Round(self.rounds_started, keyframes, final, continual="previous" if previous else "cumulative",
                  replay=replay, coalesced=coalesced)
        self.rounds_started += 1
        self.trained += taken
        self._since_round = left
        self._in_round = set(keyframes)
        if previous:
            by_group: dict[int, list[int]] = {}
            for s in self.trained:
                by_group.setdefault(self.groups.get(s, 0), []).append(s)
            self.replay.update(by_group)
        return r

    def to_dict(self) -> dict[str, Any]:
        return {"trained": self.trained, "pending": self.pending, "groups": {str(k): v for k, v in self.groups.items()},
                "replay": self.replay.members, "rounds_started": self.rounds_started, "dropped": self.dropped,
                "since_round": self._since_round, "last": self._last, "in_round": sorted(self._in_round)}

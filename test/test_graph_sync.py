"""Node-graph core without ROS: exact-stamp sync, keep-latest slot, keyframes and rounds, frame store."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from uda_ros.frames import CameraIntrinsics
from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.keep_latest import KeepLatest
from uda_ros.errors import InputError
from uda_ros.graph.rounds import (INSTANCE_HIT, MC_CONFIDENCE, MC_HIT, KeyframeConfig, KeyframeSelector, Round,
                                  RoundConfig, RoundScheduler, SequenceInfo, rotation_deg)
from uda_ros.graph.trainer_round import RoundRecord, complete_keyframes, gather_round, round_sets
from uda_ros.pipeline.config import AdaptConfig
from uda_ros.graph.sync import (REJECT_AHEAD, REJECT_DUPLICATE, REJECT_LATE, REJECT_UNSTAMPED, ExactStampSync,
                                StampRejected)

A, B, C = "/a", "/b", "/c"


# --- ExactStampSync -------------------------------------------------------------------------------


def test_sync_emits_when_every_required_topic_has_the_stamp():
    sync = ExactStampSync([A, B], optional=[C])
    assert sync.add(A, 10, "a10") is None
    assert sync.add(C, 10, "c10") is None
    match = sync.add(B, 10, "b10")
    assert match is not None and match.stamp_ns == 10
    assert match.items == {A: "a10", B: "b10", C: "c10"}
    assert sync.stats.matched == 1 and sync.pending() == {A: 0, B: 0, C: 0}


def test_sync_optional_topic_is_not_waited_for():
    sync = ExactStampSync([A], optional=[B])
    match = sync.add(A, 5, 1)
    assert match is not None and match.items == {A: 1}


def test_sync_interleaved_frames_match_in_any_arrival_order():
    sync = ExactStampSync([A, B])
    order = [(A, 1), (A, 2), (B, 1), (A, 3), (B, 2), (B, 3)]
    matched = [m.stamp_ns for t, s in order if (m := sync.add(t, s, (t, s))) is not None]
    assert matched == [1, 2, 3]


def test_sync_incomplete_older_stamps_are_superseded_not_kept():
    sync = ExactStampSync([A, B])
    sync.add(A, 1, "a1")  # frame 1 never gets B (e.g. no pose for it)
    sync.add(A, 2, "a2")
    assert sync.add(B, 2, "b2").stamp_ns == 2
    assert sync.stats.superseded == 1
    assert sync.pending() == {A: 0, B: 0}


def test_sync_bounded_buffers_drop_oldest_and_count():
    sync = ExactStampSync([A, B], capacity=3)
    for s in range(1, 8):  # B lags: A runs ahead
        assert sync.add(A, s, s) is None
    assert sync.pending()[A] == 3
    assert sync.stats.dropped == 4
    assert sync.add(B, 2, "late B") is None  # its A part was dropped: can never match
    match = sync.add(B, 5, "b5")
    assert match is not None and match.items[A] == 5


def test_sync_capacity_is_per_topic_and_drops_whole_stamps():
    sync = ExactStampSync([A, B], capacity=2)
    sync.add(B, 1, "b1")
    sync.add(A, 2, "a2")
    sync.add(A, 3, "a3")
    sync.add(A, 4, "a4")  # A holds 3 > 2: its oldest stamp (2) goes, on every topic
    assert sync.stats.dropped == 1 and sync.pending() == {A: 2, B: 1}
    assert sync.add(B, 2, "b2") is None  # frame 2 lost its A part
    match = sync.add(B, 3, "b3")  # B now holds 3 > 2 and evicts stamp 1; frame 3 completes
    assert match.items == {A: "a3", B: "b3"}
    assert sync.stats.dropped == 2 and sync.stats.superseded == 1  # b2
    assert sync.pending() == {A: 1, B: 0}


def test_sync_rejects_a_repeated_stamp_per_topic():
    sync = ExactStampSync([A, B])
    sync.add(A, 10, "first")
    with pytest.raises(StampRejected) as err:
        sync.add(A, 10, "again")
    assert err.value.reason == REJECT_DUPLICATE and A in str(err.value)
    assert sync.stats.rejected[REJECT_DUPLICATE] == 1
    assert sync.add(B, 10, "b").items[A] == "first"  # the rejected message changed nothing
    with pytest.raises(StampRejected) as err:
        sync.add(B, 10, "b again")  # a resent frame, after its match
    assert err.value.reason == REJECT_DUPLICATE


def test_sync_an_older_stamp_on_a_topic_still_matches_while_no_frame_passed_it():
    sync = ExactStampSync([A, B])
    sync.add(A, 10, "a10")
    assert sync.add(A, 9, "a9") is None  # a stray newer stamp came first on A: 9 is not "old"
    assert sync.add(B, 9, "b9").items == {A: "a9", B: "b9"}
    assert sync.add(B, 10, "b10").items == {A: "a10", B: "b10"}


def test_sync_stamp_zero_is_unset():
    sync = ExactStampSync([A, B])
    with pytest.raises(StampRejected) as err:
        sync.add(A, 0, "a0")
    assert err.value.reason == REJECT_UNSTAMPED and "unset" in str(err.value)


S = 1_700_000_000 * 10**9  # a real-looking start of a walk
FRAME = 100_000_000  # 10 Hz
FAR = {"future": S + 10 * 365 * 86400 * 10**9, "ahead": S + 60 * 10**9, "past": 10**9}


def _walk(sync, topics, frames, start=S, bogus=None):
    """Feeds `frames` real frames (parts in topic order) and returns the stamps matched; bogus (topic, stamp)
    pairs go in between the first frames' parts."""
    matched = []
    for k in range(frames):
        stamp = start + k * FRAME
        for t in topics:
            if bogus and k < len(bogus):
                try:
                    if (m := sync.add(*bogus[k], "bogus")) is not None:
                        matched.append(m.stamp_ns)
                except StampRejected:
                    pass
            if (m := sync.add(t, stamp, (t, k))) is not None:
                matched.append(m.stamp_ns)
    return matched


@pytest.mark.parametrize("where", sorted(FAR))
@pytest.mark.parametrize("topic", [A, B, C])
def test_sync_a_bad_stamp_on_any_required_topic_does_not_stop_real_frames(topic, where):
    """The issue's case: one message stamped years ahead (or far back) on one topic; every real frame after it
    must still match, before and after a few frames have matched."""
    for before in (0, 3):
        sync = ExactStampSync([A, B, C], capacity=5)
        expected = [S + k * FRAME for k in range(40)]
        matched = _walk(sync, [A, B, C], before)
        try:
            assert sync.add(topic, FAR[where], "bogus") is None
        except StampRejected as exc:
            assert exc.reason == REJECT_LATE  # far back, after frames matched
        matched += _walk(sync, [A, B, C], 40 - before, start=S + before * FRAME)
        assert matched == expected, (topic, where, before)


def test_sync_a_far_future_stamp_is_dropped_with_one_warning_after_capacity_matches():
    sync = ExactStampSync([A, B], capacity=4)
    _walk(sync, [A, B], 2)
    sync.add(A, FAR["future"], "bogus")
    warnings = []
    for k in range(2, 12):
        sync.add(A, S + k * FRAME, k)
        warnings += sync.add(B, S + k * FRAME, k).warnings
    assert len(warnings) == 1 and warnings[0][0] == A and warnings[0][1].startswith(f"{A}: stamp {FAR['future']} ns")
    assert sync.stats.rejected[REJECT_AHEAD] == 1 and sync.pending() == {A: 0, B: 0}


def test_sync_stray_stamps_before_the_first_frame_do_not_push_it_out():
    sync = ExactStampSync([A, B], capacity=5)
    for k in range(20):  # a fuzzer (or a broken driver) before the walk starts: nothing to judge them by yet
        sync.add(A, FAR["future"] + k, "bogus")
    assert _walk(sync, [A, B], 10) == [S + k * FRAME for k in range(10)]


def test_sync_many_bad_stamps_stay_bounded_and_real_frames_match():
    sync = ExactStampSync([A, B], capacity=5)
    bogus = [(t, FAR["future"] + k) for k in range(50) for t in (A, B) if k % 2 == (t == B)]
    matched = _walk(sync, [A, B], 60, bogus=bogus)
    assert matched == [S + k * FRAME for k in range(60)]
    assert max(sync.pending().values()) <= 2 * sync.capacity


def test_sync_stamps_held_ahead_stay_bounded_while_no_frame_matches():
    sync = ExactStampSync([A, B], capacity=5)
    _walk(sync, [A, B], 2)
    for k in range(50):  # after the walk: only stray stamps arrive
        sync.add(A, FAR["future"] + k, "bogus")
    assert sync.pending()[A] == 5 and sync.stats.rejected[REJECT_AHEAD] == 45


def test_sync_a_stamp_far_ahead_that_completes_is_a_frame():
    """A clock stepped forward: the frame far ahead completes and the frames go on from there."""
    sync = ExactStampSync([A, B])
    _walk(sync, [A, B], 3)
    later = S + 3600 * 10**9
    assert _walk(sync, [A, B], 5, start=later) == [later + k * FRAME for k in range(5)]


def test_sync_every_topic_going_back_together_is_a_time_jump():
    sync = ExactStampSync([A, B], optional=[C])
    assert len(_walk(sync, [C, A, B], 10)) == 10
    with pytest.raises(StampRejected) as err:
        sync.add(A, S, "replayed a")  # one topic back alone: a repeated frame, not yet a jump
    assert err.value.reason == REJECT_DUPLICATE
    match = sync.add(B, S, "replayed b")
    assert match is not None and match.jump is not None
    assert (match.jump.previous_ns, match.jump.stamp_ns) == (S + 9 * FRAME, S)
    assert match.items == {A: "replayed a", B: "replayed b"} and "time jump" in match.jump.describe()
    with pytest.raises(StampRejected) as err:
        sync.add(B, S, "resent b")  # the player sending the frame again is no second jump
    assert err.value.reason == REJECT_DUPLICATE
    # The second pass goes on as a new timeline: its frames match, no more jumps.
    assert _walk(sync, [A, B], 10, start=S + FRAME)[:9] == [S + k * FRAME for k in range(1, 10)]
    assert sync.stats.jumps == 1


def test_sync_the_last_frame_sent_again_is_no_time_jump():
    sync = ExactStampSync([A, B])
    _walk(sync, [A, B], 3)
    for t in (A, B):
        with pytest.raises(StampRejected) as err:
            sync.add(t, S + 2 * FRAME, "resent")
        assert err.value.reason == REJECT_DUPLICATE
    assert sync.stats.jumps == 0


def test_sync_rejects_stamps_at_or_before_the_last_match():
    sync = ExactStampSync([A, B], optional=[C])
    sync.add(A, 10, 1)
    sync.add(B, 10, 2)
    with pytest.raises(StampRejected) as err:
        sync.add(C, 10, 3)  # C's own order is fine, but frame 10 was already emitted without it
    assert err.value.reason == REJECT_LATE
    assert sync.stats.rejected[REJECT_LATE] == 1


def test_sync_unknown_topic_and_bad_config():
    sync = ExactStampSync([A])
    with pytest.raises(KeyError):
        sync.add("/nope", 1, None)
    with pytest.raises(ValueError):
        ExactStampSync([])
    with pytest.raises(ValueError):
        ExactStampSync([A], optional=[A])
    with pytest.raises(ValueError):
        ExactStampSync([A], capacity=0)


# --- KeepLatest -----------------------------------------------------------------------------------


def test_keep_latest_newest_wins_and_counts_drops():
    slot: KeepLatest[int] = KeepLatest()
    assert slot.put(1) is False
    assert slot.put(2) is True
    assert slot.put(3) is True
    assert slot.get(timeout=0) == 3
    assert slot.get(timeout=0) is None
    assert (slot.received, slot.dropped) == (3, 2)
    assert slot.drop_rate() == pytest.approx(2 / 3)


def test_keep_latest_blocks_until_put_or_close():
    slot: KeepLatest[str] = KeepLatest()
    got = []
    worker = threading.Thread(target=lambda: got.append(slot.get(timeout=5)))
    worker.start()
    time.sleep(0.05)
    slot.put("x")
    worker.join(2)
    assert got == ["x"]
    waiter = threading.Thread(target=lambda: got.append(slot.get(timeout=5)))
    waiter.start()
    t0 = time.monotonic()
    slot.close()
    waiter.join(2)
    assert got == ["x", None] and time.monotonic() - t0 < 1.0 and slot.closed


def test_keep_latest_slow_consumer_sees_only_newest_items():
    slot: KeepLatest[int] = KeepLatest()
    seen = []

    def consume():
        while (item := slot.get(timeout=1.0)) is not None:
            seen.append(item)
            time.sleep(0.01)  # slower than the producer

    worker = threading.Thread(target=consume)
    worker.start()
    for i in range(200):
        slot.put(i)
        time.sleep(0.0005)
    worker.join(5)
    assert seen == sorted(seen) and seen[-1] == 199
    assert slot.dropped == 200 - len(seen) > 0


# --- keyframes and rounds -------------------------------------------------------------------------


def pose(x: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]  # about the optical y axis
    T[0, 3] = x
    return T


def test_keyframes_default_takes_every_frame():
    sel = KeyframeSelector()
    assert all(sel.offer(pose(0.0)) for _ in range(5))


def test_keyframes_stride():
    sel = KeyframeSelector(KeyframeConfig(stride=3))
    assert [sel.offer(pose()) for _ in range(7)] == [True, False, False, True, False, False, True]


def test_keyframes_motion_thresholds():
    sel = KeyframeSelector(KeyframeConfig(min_translation_m=0.5, min_rotation_deg=20))
    assert sel.offer(pose(0.0))  # the first posed frame always
    assert not sel.offer(pose(0.3))
    assert sel.offer(pose(0.6))  # moved 0.6 m from the last keyframe
    assert not sel.offer(pose(0.6, 10))
    assert sel.offer(pose(0.6, 25))  # turned 25 degrees
    assert rotation_deg(pose(0, 0), pose(0, 25)) == pytest.approx(25)


def test_keyframes_without_pose_count_by_stride_only():
    assert [KeyframeSelector().offer(None) for _ in range(3)] == [True, True, True]  # like uda-ros adapt
    sel = KeyframeSelector(KeyframeConfig(stride=2))
    assert [sel.offer(p) for p in (pose(), None, None, pose())] == [True, False, True, False]
    moving = KeyframeSelector(KeyframeConfig(min_translation_m=0.1))
    assert [moving.offer(p) for p in (pose(0.0), None, pose(0.05), pose(0.2))] == [True, False, False, True]


def test_keyframe_selector_state_survives_restart():
    cfg = KeyframeConfig(stride=2, min_translation_m=0.1)
    a = KeyframeSelector(cfg)
    decisions = [a.offer(pose(0.05 * i)) for i in range(5)]
    b = KeyframeSelector(cfg, a.to_dict())
    fresh = KeyframeSelector(cfg)
    for i in range(5):
        fresh.offer(pose(0.05 * i))
    assert [b.offer(pose(0.05 * i)) for i in range(5, 12)] == [fresh.offer(pose(0.05 * i)) for i in range(5, 12)]
    assert decisions[0]


def test_scheduler_end_of_sequence_never_due_until_asked():
    sch = RoundScheduler(RoundConfig("end_of_sequence"))
    for s in range(100):
        sch.add_keyframe(s)
    assert not sch.due()
    rnd = sch.start_round(final=True)
    assert rnd.index == 0 and rnd.final and rnd.keyframes == tuple(range(100))


def test_scheduler_every_n_rounds_use_all_keyframes_so_far():
    sch = RoundScheduler(RoundConfig("every_n_keyframes", every_n=3))
    rounds = []
    for s in range(1, 8):
        sch.add_keyframe(s * 10)
        if sch.due():
            rounds.append(sch.start_round(final=False))
    assert [r.keyframes for r in rounds] == [(10, 20, 30), (10, 20, 30, 40, 50, 60)]
    assert [r.index for r in rounds] == [0, 1]
    final = sch.start_round(final=True)
    assert final.index == 2 and final.keyframes[-1] == 70
    restored = RoundScheduler(sch.cfg, sch.to_dict())
    assert restored.keyframes == sch.keyframes and restored.rounds_started == 3 and not restored.due()


def test_scheduler_rejects_old_keyframes_and_empty_rounds():
    sch = RoundScheduler()
    with pytest.raises(ValueError):
        sch.start_round(final=True)
    sch.add_keyframe(5)
    with pytest.raises(ValueError):
        sch.add_keyframe(5)
    with pytest.raises(ValueError):
        RoundConfig("sometimes")


def test_round_and_sequence_json_round_trip():
    rnd = Round(3, (1, 2, 3), True, "/x/map.npz", 17, 0.05, unposed=(2,))
    assert Round.from_json(rnd.to_json()) == rnd
    assert Round.from_json('{"index": 0, "keyframes": [5], "final": false}').unposed == ()
    seq = SequenceInfo("bag", 10, 8, 800, True, False)
    assert SequenceInfo.from_json(seq.to_json()) == seq
    assert seq.is_test(800) and not seq.is_test(799) and not SequenceInfo().is_test(10**18)
    for bad in ("{", "[]", '{"index": 1}'):
        with pytest.raises(ValueError):
            Round.from_json(bad)
    with pytest.raises(ValueError):
        SequenceInfo.from_json("not json")


def test_round_strategies_and_label_sets():
    cfg = AdaptConfig(strategy="ir_g", strategies=("pt", "mc", "ir_gi"))
    assert cfg.round_strategies() == ("pt", "mc", "ir_gi", "ir_g")
    assert cfg.label_sets() == ["mc", "ir_g", "ir_i"]
    assert AdaptConfig(strategy="ir_g3d", strategies=("pt",)).label_sets() == ["mc", "ir_g", "ir_3d"]
    with pytest.raises(InputError, match="cannot be deployed"):
        AdaptConfig(strategy="pt")
    with pytest.raises(InputError, match="unknown"):
        AdaptConfig(strategies=("best",))


# --- FrameStore -----------------------------------------------------------------------------------


def test_frame_store_round_trips_every_dtype_losslessly(tmp_path):
    store = FrameStore(tmp_path / "s")
    rng = np.random.default_rng(0)
    arrays = {
        "rgb": rng.integers(0, 256, (6, 8, 3), dtype=np.uint8),
        "labels": rng.integers(0, 41, (6, 8), dtype=np.uint8),
        "instance": rng.integers(0, 65536, (6, 8), dtype=np.uint16),
        "depth": rng.random((6, 8), dtype=np.float32),
        "pose": rng.random((4, 4)),
    }
    store.put_many(123, arrays)
    for name, a in arrays.items():
        got = store.get(123, name)
        assert got.dtype == a.dtype and got.shape == a.shape
        np.testing.assert_array_equal(got, a)
    assert (tmp_path / "s" / f"{123:020d}" / "rgb.png").is_file()
    assert (tmp_path / "s" / f"{123:020d}" / "depth.npy").is_file()


def test_frame_store_keeps_a_camera_as_the_nodes_always_wrote_it(tmp_path):
    k = CameraIntrinsics(160, 120, 144.0, 143.5, 79.5, 59.25)
    store = FrameStore(tmp_path)
    store.put(7, "camera", k.to_array())
    # The layout render and refine nodes wrote before to_array (a restarted node reads their keyframes).
    np.save(tmp_path / "before.npy", np.array([k.width, k.height, k.fx, k.fy, k.cx, k.cy]), allow_pickle=False)
    assert (tmp_path / f"{7:020d}" / "camera.npy").read_bytes() == (tmp_path / "before.npy").read_bytes()
    back = CameraIntrinsics.from_array(store.get(7, "camera"))
    assert back == k and type(back.width) is int and type(back.fx) is float


def test_frame_store_samples_complete_per_name_set_and_survive_reopen(tmp_path):
    store = FrameStore(tmp_path)
    img = np.zeros((2, 2), np.uint8)
    store.put(3, "rgb", img)
    store.put(1, "rgb", img)
    store.put(1, "mc", img)
    store.put(2, "mc", img)
    reopened = FrameStore(tmp_path)
    assert reopened.stamps() == [1, 2, 3] and len(reopened) == 3
    assert reopened.stamps("rgb") == [1, 3]
    assert reopened.stamps("rgb", "mc") == [1]
    assert reopened.has(1, "rgb", "mc") and not reopened.has(2, "rgb")
    with pytest.raises(KeyError):
        reopened.get(2, "rgb")
    assert FrameStore(tmp_path / "none").stamps() == []


def test_frame_store_replacing_an_array_with_another_dtype_leaves_one_file(tmp_path):
    store = FrameStore(tmp_path)
    store.put(1, "x", np.zeros((2, 2), np.uint8))
    store.put(1, "x", np.ones((2, 2), np.float32))
    assert sorted(p.name for p in (tmp_path / f"{1:020d}").iterdir()) == ["x.npy"]
    assert store.get(1, "x").dtype == np.float32


def test_frame_store_ignores_partial_writes_of_a_killed_process(tmp_path):
    store = FrameStore(tmp_path)
    store.put(1, "rgb", np.zeros((2, 2, 3), np.uint8))
    sample = tmp_path / f"{1:020d}"
    (sample / ".mc.png.abc.partial").mkdir()  # what atomic_path leaves when killed mid-write
    (sample / ".mc.png.abc.partial" / "mc.png").write_bytes(b"\x89PNG truncated")
    (tmp_path / ".tmp.partial").mkdir()
    assert store.stamps() == [1] and not store.has(1, "mc") and store.stamps("mc") == []


def test_frame_store_rejects_bad_names(tmp_path):
    with pytest.raises(ValueError):
        FrameStore(tmp_path).put(1, "../escape", np.zeros(2))
    with pytest.raises(ValueError):
        FrameStore(tmp_path).put(-1, "x", np.zeros(2))


def test_complete_keyframes_needs_colour_prediction_and_every_label_set(tmp_path):
    frames, labels = FrameStore(tmp_path / "f"), FrameStore(tmp_path / "l")
    img = np.zeros((2, 2), np.uint8)
    for s in (1, 2, 3):
        frames.put_many(s, {"rgb": np.zeros((2, 2, 3), np.uint8), "pt": img})
        labels.put(s, "mc", img)
    labels.put(1, "ir_g", img)
    frames.put(4, "rgb", np.zeros((2, 2, 3), np.uint8))  # no Y*
    rnd = Round(0, (1, 2, 3, 4), True)
    assert complete_keyframes(rnd, frames, labels, ["mc"]) == [1, 2, 3]
    assert complete_keyframes(rnd, frames, labels, ["mc", "ir_g"]) == [1]


def test_round_record_keeps_rounds_and_their_outcome_across_restarts(tmp_path):
    record = RoundRecord(tmp_path / "trainer")
    assert record.unfinished() is None and record.last_done() is None and record.state(0) is None
    record.announce(Round(0, (1, 2), False))
    record.announce(Round(1, (1, 2, 3), True, unposed=(3,)))
    assert record.unfinished() == Round(1, (1, 2, 3), True, unposed=(3,))  # the newest not over
    record.mark_done(0, tmp_path / "round_000" / "ir_gi.pt", {"ir_gi": tmp_path / "ir_gi.pt"}, tmp_path / "r.json")
    again = RoundRecord(tmp_path / "trainer")  # a restarted trainer reads the same record
    assert again.state(0) == "done" and again.last_done()["round"] == 0
    assert again.last_done()["checkpoints"] == {"ir_gi": str(tmp_path / "ir_gi.pt")}
    again.mark_failed(1, "no keyframes")
    assert again.state(1) == "failed" and again.unfinished() is None
    assert again.labels(1).root == tmp_path / "trainer" / "round_001" / "labels"


def three_keyframes(tmp_path):
    """A frame store and round 0's labels holding keyframes 1, 2, 3 (2x2 images, Y^MC all 1)."""
    frames, record = FrameStore(tmp_path / "f"), RoundRecord(tmp_path / "trainer")
    labels = record.labels(0)
    img, rgb = np.ones((2, 2), np.uint8), np.zeros((2, 2, 3), np.uint8)
    for s in (1, 2, 3):
        frames.put_many(s, {"rgb": rgb, "pt": img, "gt": img})
        labels.put(s, "mc", img)
    return frames, labels


def test_gather_round_reads_confidence_when_weighting_by_it_and_needs_it_of_every_keyframe(tmp_path):
    frames, labels = three_keyframes(tmp_path)
    labels.put(1, MC_CONFIDENCE, np.array([[255, 0], [128, 40]], np.uint8))  # values past 40 are no label ids
    labels.put(2, MC_CONFIDENCE, np.zeros((3, 3), np.uint8))  # wrong size: the keyframe is left out
    cfg = AdaptConfig(strategy="mc", strategies=("pt", "mc"), pseudo_weight="confidence")
    rnd = Round(0, (1, 2, 3), False)
    assert complete_keyframes(rnd, frames, labels, round_sets(cfg)) == [1, 2]  # 3 has none yet
    unweighted = AdaptConfig(strategy="mc", strategies=("pt", "mc"))
    assert complete_keyframes(rnd, frames, labels, round_sets(unweighted)) == [1, 2, 3]
    stamps, data = gather_round(rnd, frames, labels, cfg, log=lambda s: None)
    assert stamps == [1] and list(data.label_sets) == ["pt", "mc"]
    assert data.confidence[0].tolist() == [[255, 0], [128, 40]]
    assert round_sets(AdaptConfig(strategy="ir_3d", strategies=("pt",))) == ["mc", "ir_3d"]  # Y^IR3D from the render node
    assert round_sets(AdaptConfig(strategy="mc", strategies=("pt", "ir_g3d"))) == ["mc", "ir_g", "ir_3d"]


def test_gather_round_reads_y_ir3d_and_the_pixels_instances_painted(tmp_path):
    frames, labels = FrameStore(tmp_path / "frames"), FrameStore(tmp_path / "labels")
    for stamp in (1, 2):
        frames.put_many(stamp, {"rgb": np.zeros((2, 2, 3), np.uint8), "pt": np.ones((2, 2), np.uint8)})
        labels.put_many(stamp, {"mc": np.full((2, 2), 3, np.uint8), "ir_3d": np.full((2, 2), 5, np.uint8),
                                INSTANCE_HIT: np.array([[1, 0], [0, 0]], np.uint8)})
    cfg = AdaptConfig(strategy="ir_3d", strategies=("pt", "ir_3d"))
    stamps, data = gather_round(Round(0, (1, 2), False), frames, labels, cfg, log=lambda s: None)
    assert stamps == [1, 2] and list(data.label_sets) == ["pt", "mc", "ir_3d"]
    assert data.label_sets["ir_3d"][0].tolist() == [[5, 5], [5, 5]]
    assert [h.tolist() for h in data.instance_hits] == [[[True, False], [False, False]]] * 2
    assert data.instances == []  # no instance ground truth stored: no purity
    for stamp in (1, 2):
        frames.put(stamp, "instance", np.array([[1, 1], [2, 2]], np.uint16))
    _, data = gather_round(Round(0, (1, 2), False), frames, labels, cfg, log=lambda s: None)
    assert [x.tolist() for x in data.instances] == [[[1, 1], [2, 2]]] * 2
    labels.drop(2)
    labels.put_many(2, {"mc": np.full((2, 2), 3, np.uint8), "ir_3d": np.full((2, 2), 5, np.uint8)})
    _, data = gather_round(Round(0, (1, 2), False), frames, labels, cfg, log=lambda s: None)
    assert data.instance_hits == []  # one keyframe without its painted pixels: no coverage.ir_3d rather than a wrong one


def test_gather_round_leaves_out_unposed_keyframes_and_reads_hit_masks(tmp_path):
    frames, labels = three_keyframes(tmp_path)
    labels.put(1, MC_HIT, np.array([[1, 0], [0, 0]], np.uint8))
    labels.put(2, MC_HIT, np.zeros((3, 3), np.uint8))  # wrong size: left out of coverage only
    stamps, data = gather_round(Round(0, (1, 2, 3), False, unposed=(3,)), frames, labels,
                                AdaptConfig(strategy="mc", strategies=("pt", "mc")), log=lambda s: None)
    assert stamps == [1, 2] and len(data.images) == 2 and data.scored
    assert data.hits[0].tolist() == [[True, False], [False, False]] and data.hits[1] is None
    assert list(data.label_sets) == ["pt", "mc"]

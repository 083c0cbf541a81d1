"""Continual rounds without ROS: the replay memory, the scheduler's rounds and cap, rooms of a walk, and what
a round reports (graph/replay.py, graph/rounds.py, graph/trainer_round.py, io/sim_rooms.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uda_ros.graph.frame_store import FrameStore
from uda_ros.graph.replay import ReplayBuffer, evenly, quotas
from uda_ros.graph.rounds import Round, RoundConfig, RoundScheduler, SequenceInfo
from uda_ros.errors import InputError
from uda_ros.graph.trainer_round import RoundRecord, bag_test_frames, publishes, rooms_seen
from uda_ros.io.sim_rooms import played_rooms, room_starts
from uda_ros.pipeline.stages import evaluate_models


def test_evenly_spreads_and_quotas_share_the_capacity():
    assert evenly(list(range(10)), 3) == [1, 5, 8] and evenly([4, 5], 5) == [4, 5] and evenly([1, 2], 0) == []
    assert quotas({0: 50, 1: 50}, 10) == {0: 5, 1: 5}
    assert quotas({0: 2, 1: 50, 2: 50}, 12) == {0: 2, 1: 5, 2: 5}  # a small room gives the rest to the others
    assert quotas({0: 3, 1: 2}, 10) == {0: 3, 1: 2}  # fewer keyframes than the capacity: all of them
    assert quotas({0: 10, 1: 10, 2: 10}, 4) == {0: 2, 1: 1, 2: 1}


def test_replay_memory_stays_balanced_and_keeps_members_when_a_room_joins():
    room0, room1 = list(range(0, 40)), list(range(100, 140))
    buffer = ReplayBuffer(10)
    first = buffer.update({0: room0})
    assert len(first) == 10 and set(first) <= set(room0)
    second = buffer.update({0: room0, 1: room1})
    assert len(second) == 10 and sum(s in room1 for s in second) == 5
    assert set(second) & set(room0) <= set(first)  # room 0 is thinned, not redrawn
    # A member that left the store (dropped) is replaced from its room.
    third = buffer.update({0: [s for s in room0 if s != second[0]], 1: room1})
    assert second[0] not in third and sum(s in room0 for s in third) == 5
    assert ReplayBuffer(0).update({0: room0}) == []
    with pytest.raises(ValueError):
        ReplayBuffer(-1)


def online(**kw) -> RoundScheduler:
    return RoundScheduler(RoundConfig(mode="every_n_keyframes", every_n=4, **kw))


def test_previous_rounds_train_the_new_keyframes_and_the_replay_memory():
    s = online(replay=3)
    for k in range(4):
        s.add_keyframe(10 + k, group=0)
    assert s.due()
    r0 = s.start_round(final=False)
    assert r0.keyframes == (10, 11, 12, 13) and r0.replay == () and r0.continual == "previous"
    for k in range(4):
        s.add_keyframe(20 + k, group=1)
    r1 = s.start_round(final=False)
    assert len(r1.replay) == 3 and set(r1.replay) <= {10, 11, 12, 13}
    assert r1.keyframes == tuple(sorted({20, 21, 22, 23, *r1.replay}))
    for k in range(4):
        s.add_keyframe(30 + k, group=2)
    r2 = s.start_round(final=True)
    assert sorted(s.groups[k] for k in r2.replay) == [0, 0, 1]  # both rooms kept, the first one the larger share
    members = list(s.replay.members)
    assert set(s.start_round(final=True).keyframes) == set(members)  # nothing new: the memory again
    bare = online(replay=0)
    for k in range(4):
        bare.add_keyframe(k)
    bare.start_round(final=False)
    assert bare.start_round(final=True).keyframes == (0, 1, 2, 3)
    # The state survives a restart.
    again = RoundScheduler(s.cfg, json.loads(json.dumps(s.to_dict())))
    assert again.to_dict() == s.to_dict() and again.replay.members == s.replay.members


def test_cumulative_rounds_train_every_keyframe_from_the_source_model():
    s = online(continual="cumulative")
    for k in range(8):
        s.add_keyframe(k)
    r0 = s.start_round(final=False)
    assert r0.continual == "cumulative" and r0.keyframes == tuple(range(8)) and r0.replay == ()
    # The paper's one round at the end of the sequence is over every keyframe whatever `continual` says.
    end = RoundScheduler(RoundConfig(continual="previous"))
    for k in range(5):
        end.add_keyframe(k)
    assert end.start_round(final=True).keyframes == tuple(range(5))


def test_due_rounds_that_waited_for_the_trainer_are_coalesced():
    s = online()
    for k in range(13):  # three rounds' worth (and one more) arrived while the trainer was busy
        s.add_keyframe(k)
    r0 = s.start_round(final=False)
    # Whole rounds' worth: keyframe 12 arrived while the mapper wrote the snapshot and waits for the next round.
    assert r0.coalesced == 2 and r0.keyframes == tuple(range(12)) and s.pending == [12]
    for k in range(13, 17):
        s.add_keyframe(k)
    r1 = s.start_round(final=False)
    assert r1.coalesced == 0 and set(r1.keyframes) - set(r1.replay) == {12, 13, 14, 15} and s.pending == [16]
    for k in range(17, 25):
        s.add_keyframe(k)
    r2 = s.start_round(final=True)
    assert r2.coalesced == 2 and set(r2.keyframes) - set(r2.replay) == set(range(16, 25))  # the final takes all


def test_keyframe_cap_drops_the_oldest_keyframes_not_in_the_replay_memory():
    s = online(replay=2, keyframe_cap=7)
    for k in range(4):
        assert s.add_keyframe(k, group=0) == []
    s.start_round(final=False)
    assert s.replay.members == [1, 3]  # chosen as round 0's keyframes are trained, so the cap keeps them
    s.release_round()  # the trainer has read round 0
    for k in (4, 5, 6):
        assert s.add_keyframe(k, group=1) == []
    assert s.add_keyframe(7, group=1) == [0] and s.dropped == 1  # the oldest not in the memory
    r1 = s.start_round(final=False)
    assert r1.replay == (1, 3) and s.replay.members == [3, 6]
    # Until the trainer has read round 1, its keyframes stay: first the others, then the newest go.
    assert s.add_keyframe(8, group=2) == [2]
    assert s.add_keyframe(9, group=2) == [8]
    s.release_round()
    assert s.add_keyframe(10, group=2) == [1]
    assert len(s.keyframes) == 7 and {3, 6} <= set(s.keyframes) and s.dropped == 4
    with pytest.raises(ValueError, match="keyframe_cap"):
        RoundConfig(replay=5, every_n=5, keyframe_cap=10)
    with pytest.raises(ValueError, match="continual"):
        RoundConfig(continual="forever")


def test_round_and_sequence_json_carry_the_continual_fields():
    rnd = Round(2, (5, 7, 9), False, continual="previous", replay=(5,), coalesced=1)
    assert Round.from_json(rnd.to_json()) == rnd
    with pytest.raises(ValueError, match="continual"):
        Round.from_json('{"index": 0, "keyframes": [1], "final": false, "continual": "sometimes"}')
    seq = SequenceInfo(frames=6, test_start_ns=40, rooms=((10, 0), (20, 1), (40, 0), (50, 1)))
    assert SequenceInfo.from_json(seq.to_json()) == seq
    assert [seq.room_of(s) for s in (5, 10, 19, 25, 45, 55)] == [None, 0, 0, 1, 0, 1]
    for bad in ('{"rooms": [[1]]}', '{"rooms": [[20, 0], [10, 1]]}', '{"rooms": [[1, -2]]}'):
        with pytest.raises(ValueError, match="sequence"):
            SequenceInfo.from_json(bad)
    # The rooms entered by round time: the adapt frames' rooms up to the newest keyframe (never the test walk's).
    assert rooms_seen(Round(0, (12, 15), False), seq) == [0]
    assert rooms_seen(Round(1, (12, 25), False), seq) == [0, 1]


def test_played_rooms_of_a_building_walk_and_its_second_walk(tmp_path):
    from uda_ros.io.bag_reader import BagReader
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag

    assert room_starts([1, 2, 3, 4], [0, 0, 1, 1]) == [(1, 0), (3, 1)]
    walk, second = tmp_path / "walk", tmp_path / "second"
    write_sim_bag(SimConfig(domain="target", seed=210, frames=20, width=80, height=60, rooms=2), walk)
    write_sim_bag(SimConfig(domain="target", seed=210, frames=20, width=80, height=60, rooms=2, sequence=1), second)
    a, b = BagReader(walk).stamps(), BagReader(second).stamps()
    shifted = [s + a[-1] + 1 for s in b]
    rooms = played_rooms([(walk, a), (second, shifted)])
    assert [r for _, r in rooms] == [0, 1, 0, 1] and rooms[0][0] == a[0] and rooms[2][0] == shifted[0]
    not_sim = tmp_path / "plain"
    not_sim.mkdir()
    assert played_rooms([(walk, a), (not_sim, [1])]) == ()  # a bag that does not say: no rooms at all
    # Scoring a round on the second walk read from disk: each frame in the group of its room.
    frames, n = bag_test_frames(second, lambda room: "seen" if room == 0 else "unseen")
    groups = [g for _, _, g in frames]
    assert n == 20 and groups == sorted(groups) and set(groups) == {"seen", "unseen"}


class _Constant:
    def __init__(self, value: int) -> None:
        self.value = value

    def predict(self, rgb: np.ndarray) -> np.ndarray:
        return np.full(rgb.shape[:2], self.value, np.uint8)


def test_evaluate_models_scores_each_group_of_frames():
    rgb = np.zeros((2, 2, 3), np.uint8)
    frames = [(rgb, np.full((2, 2), 3, np.uint8), "seen"), (rgb, np.full((2, 2), 5, np.uint8), "unseen"),
              (rgb, np.full((2, 2), 3, np.uint8), None)]
    ev = evaluate_models({"a": _Constant(3)}, frames, figure_rows=0)
    assert ev.groups == {"seen": {"a": 100.0}, "unseen": {"a": 0.0}} and ev.miou["a"] == 33.33 and ev.frames == 3
    assert evaluate_models({"a": _Constant(3)}, [(rgb, np.full((2, 2), 3, np.uint8))]).groups == {}


def test_round_record_lists_entries_and_prunes_old_checkpoints(tmp_path):
    record = RoundRecord(tmp_path)
    for i in range(3):
        record.dir(i).mkdir(parents=True)
        (record.dir(i) / "mc.pt").write_bytes(b"x")
        record.mark_done(i, record.dir(i) / "mc.pt", {"mc": record.dir(i) / "mc.pt"}, tmp_path / "r.json",
                         {"round": i, "miou": {}} if i != 1 else None)
    assert [e["round"] for e in record.entries()] == [0, 2]
    assert record.prune_checkpoints(before=2) == 2
    assert not (record.dir(1) / "mc.pt").exists() and (record.dir(2) / "mc.pt").exists()
    assert (record.dir(0) / "done.json").exists()  # the reports stay


def test_frame_store_forgets_a_dropped_keyframe(tmp_path):
    store = FrameStore(tmp_path)
    store.put_many(7, {"rgb": np.zeros((2, 2, 3), np.uint8), "pt": np.zeros((2, 2), np.uint8)})
    assert store.drop(7) and store.stamps() == [] and not store.drop(7)


def test_round_curves_and_the_rounds_table(tmp_path):
    from uda_ros.eval.figures import round_curves
    from uda_ros.eval.report import render_markdown

    rounds = [{"round": r, "keyframes": 10, "rooms_seen": [0, r], "train_s": 3.0,
               "miou": {"seen": {"pt": 30.0, "mc": 31.0 + r}, "unseen": {"pt": 20.0, "mc": 21.0} if r == 0 else {},
                        "source": {"pt": 50.0, "mc": 49.0 - r}}} for r in range(2)]
    assert round_curves(rounds, tmp_path / "rounds.png").stat().st_size > 1000
    text = render_markdown({"rounds": rounds}, ["rounds.png"])
    assert "| round | keyframes | rooms seen |" in text and "| 1 | 10 | 0, 1 | 3 | 30.0 | 32.0 |  |  | 50.0 | 48.0 |" in text


def test_finetuning_starts_each_strategy_from_its_own_model():
    """The continual rounds' start models reach the fine-tuning: at a vanishing learning rate, each strategy's
    result stays its start model, not the source model."""
    import torch

    from uda_ros.models.registry import DEFAULT_MODEL, build_model
    from uda_ros.pipeline.config import AdaptConfig
    from uda_ros.pipeline.parallel_finetune import Hooks, finetune_strategies
    from uda_ros.pipeline.stages import FinetuneData

    torch.manual_seed(0)
    source = build_model(DEFAULT_MODEL, pretrained_backbone=False)
    torch.manual_seed(1)
    carried = build_model(DEFAULT_MODEL, pretrained_backbone=False)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (60, 80, 3), dtype=np.uint8) for _ in range(4)]
    labels = {"mc": [rng.integers(1, 41, (60, 80), dtype=np.uint8) for _ in range(4)]}
    cfg = AdaptConfig(epochs=1, lr=1e-12, strategies=("pt", "mc"), strategy="mc")
    out = finetune_strategies(source, FinetuneData(images, labels), ["mc"], cfg, workers=1,
                              hooks=Hooks(log=lambda _: None, progress=False), start_models={"mc": carried})
    got, want, other = (m.state_dict() for m in (out["mc"], carried, source))
    key = next(k for k, v in want.items() if v.dtype.is_floating_point and v.numel() > 100)
    assert torch.allclose(got[key], want[key], atol=1e-6) and not torch.allclose(got[key], other[key], atol=1e-3)


def test_deploy_modes_say_which_rounds_hand_their_model_to_the_segmentation_node():
    assert [publishes("every_round", final) for final in (False, True)] == [True, True]
    assert [publishes("final", final) for final in (False, True)] == [False, True]
    assert [publishes("never", final) for final in (False, True)] == [False, False]
    with pytest.raises(InputError, match=r"^deploy must be one of every_round, final, never, got 'true'$"):
        publishes("true", final=True)  # the boolean of earlier versions, passed as text

"""Continual rounds through scripts/run_graph.sh: a tiny two-room building, three rounds, report.json "rounds"."""

from __future__ import annotations

import json

import pytest

from graph_helpers import recorded, run_graph_sh

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def building(tmp_path_factory):
    """A 2-room building of the development set: the robot's 20-frame walk and a second walk to test on."""
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import write_sim_bag
    from uda_ros.sim.seeds import BUILDING_DEV_SEEDS

    root = tmp_path_factory.mktemp("building")
    for sequence in (0, 1):
        write_sim_bag(SimConfig(domain="target", seed=BUILDING_DEV_SEEDS[0], frames=20, width=160, height=120, rooms=2,
                                sequence=sequence), root / f"seq{sequence}")
    return root / "seq0", root / "seq1"


def test_three_continual_rounds_over_a_two_room_building(tmp_path, building, briefly_trained_model):
    walk, second = building
    # Keyframes 0-6 are in room 0 (10 frames a room): round 0 has seen one room, rounds 1 and 2 both. The player
    # pauses while a round trains (the experiment's lockstep), at 1/5 of real time so that a round is announced
    # well before the next frame; the second walk, only evaluated, as fast as the graph takes it.
    params = [f"trainer_node:model:={briefly_trained_model}", f"segmentation_node:model:={briefly_trained_model}",
              "trainer_node:epochs:=1", "trainer_node:strategy:=mc", "trainer_node:strategies:=[pt,mc]",
              "trainer_node:train_workers:=1", "refine_node:label_sets:=[ir_g]", "bag_player_node:rate:=0.2",
              "bag_player_node:test_rate:=0.0", "bag_player_node:pause_for_rounds:=true"]
    run, rec, out = run_graph_sh(tmp_path, walk, params, timeout=900,
                                 options=("--test-bag", str(second), "--rounds-every", "7", "--replay", "4",
                                          "--source-replay", "5"))

    report = json.loads((run / "report.json").read_text())
    rounds = report["rounds"]
    assert [r["round"] for r in rounds] == [0, 1, 2] and [r["coalesced"] for r in rounds] == [0, 0, 0], rounds
    # An online round takes 7 new keyframes however many arrived while the snapshot was written; the final the rest.
    assert [r["replayed"] for r in rounds] == [0, 4, 4], rounds
    assert [r["keyframes"] - r["replayed"] for r in rounds] == [7, 7, 6], rounds  # each keyframe once as a new one
    assert [r["rooms_seen"] for r in rounds] == [[0], [0, 1], [0, 1]]
    assert all(r["continual"] == "previous" and r["train_s"] > 0 for r in rounds)
    for r in rounds:
        assert set(r["miou"]["seen"]) == set(r["miou"]["source"]) == {"pt", "mc"}
    assert set(rounds[0]["miou"]["unseen"]) == {"pt", "mc"} and rounds[1]["miou"]["unseen"] == {}
    # The source model on the same frames every round: the same scores; the adapted one changes.
    assert len({r["miou"]["source"]["pt"] for r in rounds}) == 1 and len({r["miou"]["seen"]["pt"] for r in rounds}) == 2
    assert len({r["miou"]["source"]["mc"] for r in rounds}) > 1
    # The last round's seen-rooms score is the report's adapted mIoU (every test frame is in a room seen by then).
    assert rounds[-1]["miou"]["seen"] == report["adapted"]
    assert report["config"]["source_replay"] == 5  # one frame of each of 5 source training rooms, every round
    assert (run / "rounds.png").is_file() and "## Rounds" in (run / "report.md").read_text()

    trainer_log = (run / "logs" / "trainer_node.log").read_text()
    assert "round 1: continual, fine-tuning round 0's models of mc" in trainer_log
    assert "round 2: continual, fine-tuning round 1's models of mc" in trainer_log
    assert "every round also fine-tunes on 5 labelled source-domain frames of 5 bags" in trainer_log
    # Forgetting is scored on the 5 held-out source rooms, 20 frames spread over each.
    assert "every round is also scored on 100 source-domain frames of 5 bags (source_test_bags)" in trainer_log
    assert not (run / "trainer" / "round_000" / "mc.pt").exists()  # pruned once round 2 was done
    assert (run / "trainer" / "round_001" / "mc.pt").exists()
    # deploy final (the default): the map takes the source model's Y* all along; the final round's model goes out.
    updates = [m.data for m in recorded(rec)["/uda/model/update"]]
    assert [u.split("/")[-2] for u in updates] == ["round_002"], updates
    assert (run / "trainer" / "round_002" / "mc.onnx").is_file()  # beside the deployed checkpoint (CONTRACT section 4)
    assert trainer_log.count("kept here (deploy final)") == 2 and report["config"]["deploy"] == "final"
    assert "round 2 done" in out
    assert (run / "logs" / "bag_player_node.log").read_text().count("pausing for round") >= 2

"""Bad input of any kind: one line naming the file or topic, exit 2, nothing written, before the work.

(An --out that is an existing file, for sim, sim --sequences 2, adapt and table: test_outputs.py.)
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from uda_ros.cli.main import main
from uda_ros.constants import TOPIC_SEMANTIC_GT
from uda_ros.io.bag_writer import BagWriter
from uda_ros.sim.config import SimConfig
from uda_ros.sim.generate import iter_frames, write_sim_bag


def _one_line(capsys, command: str, *words: str) -> str:
    text = capsys.readouterr().err
    assert "Traceback" not in text and "Warning" not in text, text
    # Progress bars (tqdm, carriage returns) may precede the error; the error itself is one line.
    err = [line for line in text.replace("\r", "\n").splitlines() if line.startswith("uda-ros ")]
    assert len(err) == 1, text
    assert err[0].startswith(f"uda-ros {command}: error: "), err[0]
    for w in words:
        assert w in err[0], err[0]
    return err[0]


@pytest.fixture(scope="module")
def frames():
    return list(iter_frames(SimConfig(domain="target", seed=7, frames=10, width=64, height=48)))


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "target"
    write_sim_bag(SimConfig(domain="target", seed=7, frames=6, width=64, height=48), path)
    return path


def _write(path: Path, frames) -> Path:
    with BagWriter(path) as writer:
        for f in frames:
            writer.write_frame(f)
    return path


# --- checkpoints --------------------------------------------------------------------------------------


def _our_checkpoint(path: Path) -> Path:
    from uda_ros.models.checkpoint import save_checkpoint
    from uda_ros.models.registry import DEFAULT_MODEL, build_model

    return save_checkpoint(build_model(DEFAULT_MODEL, pretrained_backbone=False), path, model_name=DEFAULT_MODEL,
                           meta={})


def test_checkpoint_meta_input_size_7_is_one_line(tmp_path, bag, capsys):
    path = _our_checkpoint(tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    payload["meta"]["input_size"] = 7
    torch.save(payload, path)
    assert main(["adapt", str(bag), "--model", str(path), "--out", str(tmp_path / "run")]) == 2
    _one_line(capsys, "adapt", "m.pt", "input_size is 7", "[width, height]")
    assert not (tmp_path / "run").exists()


class _Payload:
    """What a malicious checkpoint pickles: a call that runs when the pickle is loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("how", ["pickle", "torch.save"])
def test_pickled_payload_as_model_says_it_holds_code_and_is_refused_for_safety(tmp_path, bag, capsys, how):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    if how == "pickle":
        path.write_bytes(pickle.dumps({"state_dict": _Payload(marker)}))
    else:
        torch.save({"state_dict": {}, "x": _Payload(marker)}, path)
    assert main(["adapt", str(bag), "--model", str(path), "--out", str(tmp_path / "run")]) == 2
    line = _one_line(capsys, "adapt", "evil.pt", "code or objects", "refused for safety")
    assert "corrupt" not in line
    assert not marker.exists() and not (tmp_path / "run").exists()


def test_plain_pickles_are_told_apart_from_damaged_files(tmp_path):
    import argparse

    from uda_ros.errors import InputError
    from uda_ros.models.checkpoint import read_checkpoint

    for protocol in (2, 5):
        (tmp_path / "p.pkl").write_bytes(pickle.dumps({"args": argparse.Namespace(lr=1)}, protocol=protocol))
        with pytest.raises(InputError, match=r"code or objects \(argparse.Namespace\), refused for safety"):
            read_checkpoint(tmp_path / "p.pkl")
    (tmp_path / "junk.pt").write_bytes(np.random.default_rng(0).bytes(1000))
    with pytest.raises(InputError, match="not a readable PyTorch checkpoint"):
        read_checkpoint(tmp_path / "junk.pt")


# --- adapt --labels-topic -------------------------------------------------------------------------------


def test_labels_topic_on_only_some_frames_is_refused_up_front(tmp_path, frames, capsys, monkeypatch):
    topic = "/segmenter/labels"
    partial = [f if i >= 3 else dataclasses.replace(f, labels={topic: f.semantic_gt}) for i, f in enumerate(frames)]
    path = _write(tmp_path / "bag", partial)
    monkeypatch.setattr("uda_ros.models.checkpoint.load_checkpoint", lambda *a, **k: pytest.fail("work began"))
    assert main(["adapt", str(path), "--labels-topic", topic, "--out", str(tmp_path / "run")]) == 2
    _one_line(capsys, "adapt", topic, "3 messages for 8 adapt frames", "every frame")
    assert not (tmp_path / "run").exists()


# --- ground truth ids ------------------------------------------------------------------------------------


def test_pretrain_ground_truth_id_255_is_named_with_topic_and_frame_before_training(tmp_path, frames, capsys,
                                                                                    monkeypatch):
    bad = list(frames[:4])
    gt = bad[2].semantic_gt.copy()
    gt[5:9, 5:9] = 255
    bad[2] = dataclasses.replace(bad[2], semantic_gt=gt)
    path = _write(tmp_path / "gt255", bad)
    monkeypatch.setattr("uda_ros.train.pretrain.train", lambda *a, **k: pytest.fail("training began"))
    out = tmp_path / "m.pt"
    assert main(["pretrain", "--sim-seeds", "none", "--bag", str(path), "--epochs", "1", "--out", str(out)]) == 2
    _one_line(capsys, "pretrain", "gt255", TOPIC_SEMANTIC_GT, f"frame at {bad[2].stamp_ns} ns", "label id 255",
              "0..40")
    assert not out.exists()


# --- uda-ros table ------------------------------------------------------------------------------------------


def _run(tmp_path: Path, name: str, report) -> Path:
    d = tmp_path / name
    d.mkdir()
    (d / "report.json").write_text(json.dumps(report))
    return d


GOOD = {"pseudo_labels": {"pt": 40.0, "mc": 45.0}, "adapted": {"pt": 41.0, "mc": 44.0}, "config": {"seed": 0}}


@pytest.mark.parametrize("report, words", [
    ({**GOOD, "adapted": {"pt": "41.0", "mc": 44.0}}, ["adapted.pt is \"41.0\"", "expected a number"]),
    ({**GOOD, "pseudo_labels": [40, 45]}, ["pseudo_labels is", "expected an object"]),
    ({**GOOD, "config": None}, ["config is null", "expected an object"]),
    ({**GOOD, "config": {"seed": "0"}}, ["config.seed", "integer"]),
    ([1, 2], ["holds a JSON list"]),
])
def test_table_report_with_wrong_types_is_one_line_and_writes_nothing(tmp_path, capsys, report, words):
    good = _run(tmp_path, "a", GOOD)
    bad = _run(tmp_path, "b", report)
    out = tmp_path / "table"
    assert main(["table", str(good), str(bad), "--out", str(out)]) == 2
    _one_line(capsys, "table", str(bad / "report.json"), *words)
    assert not out.exists()


def test_table_directory_named_report_json_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    (run / "report.json").mkdir(parents=True)
    for arg in (run, run / "report.json"):
        assert main(["table", str(arg), "--out", str(tmp_path / "table")]) == 2
        _one_line(capsys, "table", "report.json: is a directory")
    assert not (tmp_path / "table").exists()


@pytest.mark.parametrize("damage", ["garbage", "truncated", "bad array"])
def test_table_corrupt_figure_rows_is_one_line_before_any_plot(tmp_path, capsys, damage):
    from uda_ros.eval.figure_rows import save_figure_rows

    run = _run(tmp_path, "scene", GOOD)
    rows = {"adapted": [{"rgb": np.zeros((8, 8, 3), np.uint8), "PT": np.ones((8, 8), np.uint8)}]}
    path = save_figure_rows(run / "figure_rows.npz", rows)
    if damage == "garbage":
        path.write_bytes(b"PK\x03\x04 not really a zip")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        np.savez(path, **{"adapted:panels": np.array(["rgb", "PT"]), "adapted:0:rgb": np.zeros((8, 8, 3), np.uint8),
                          "adapted:0:PT": np.zeros((4, 4), np.float64)})
    out = tmp_path / "table"
    assert main(["table", str(run), "--out", str(out)]) == 2
    _one_line(capsys, "table", "figure_rows.npz")
    assert not out.exists()  # in particular no adapted.png without table.md

"""ONNX export of checkpoints (uda_ros/models/onnx_export.py; docs/CONTRACT.md section 4: every deployed checkpoint
X.pt of the node graph has X.onnx beside it): the same network under ONNX Runtime, written atomically."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from uda_ros.cli.main import main
from uda_ros.graph.trainer_round import RoundRecord, deployed_checkpoint
from uda_ros.io.outputs import is_onnx_export
from uda_ros.models.checkpoint import load_checkpoint, save_checkpoint
from uda_ros.models.onnx_export import INPUT_NAME, OPSET, OUTPUT_NAME, export_beside, onnx_path
from uda_ros.models.registry import DEFAULT_MODEL, INPUT_MEAN, build_model, normalize_images

WIDTH, HEIGHT = 80, 64  # small: the export traces the network once whatever its size, the comparison runs it


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A randomly initialised default-architecture checkpoint trained (so to speak) at WIDTHxHEIGHT."""
    torch.manual_seed(0)
    model = build_model(DEFAULT_MODEL, pretrained_backbone=False)
    model.input_size = (WIDTH, HEIGHT)
    path = tmp_path_factory.mktemp("models") / "x.pt"
    save_checkpoint(model, path, model_name=DEFAULT_MODEL, meta={})
    return path


@pytest.fixture(scope="module")
def exported(checkpoint) -> Path:
    """`uda-ros export-onnx X.pt`: X.onnx beside it."""
    assert main(["export-onnx", str(checkpoint)]) == 0
    return onnx_path(checkpoint)


def _runtime(path: Path):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def test_the_export_lies_beside_the_checkpoint_with_its_names_size_and_metadata(checkpoint, exported):
    import onnx

    assert exported == checkpoint.with_name("x.onnx") and exported.is_file()
    assert sorted(p.name for p in checkpoint.parent.iterdir()) == ["x.onnx", "x.pt"]  # no partial file left
    runtime = _runtime(exported)
    [inp], [out] = runtime.get_inputs(), runtime.get_outputs()
    assert (inp.name, inp.shape, inp.type) == (INPUT_NAME, [1, 3, HEIGHT, WIDTH], "tensor(float)")
    assert (out.name, out.shape) == (OUTPUT_NAME, [1, 41, HEIGHT, WIDTH])
    model = onnx.load(exported)
    assert [o.version for o in model.opset_import if o.domain == ""] == [OPSET]
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["written_by"] == "uda_ros" and meta["model_name"] == DEFAULT_MODEL and meta["num_classes"] == "41"
    assert meta["input_norm"] == "imagenet" and json.loads(meta["input_mean"]) == list(INPUT_MEAN)
    assert meta["input_size"] == f"{WIDTH}x{HEIGHT}" and is_onnx_export(exported)


def test_onnx_runtime_gives_torchs_logits_and_labels(checkpoint, exported):
    model, _ = load_checkpoint(checkpoint)
    rgb = np.random.default_rng(1).integers(0, 256, (1, 3, HEIGHT, WIDTH), dtype=np.uint8)
    x = normalize_images(torch.from_numpy(rgb), model.input_norm)
    with torch.no_grad():
        want = model(x).numpy()
    [got] = _runtime(exported).run([OUTPUT_NAME], {INPUT_NAME: x.numpy()})
    scale = max(1.0, float(np.abs(want).max()))
    assert np.abs(got - want).max() <= 1e-4 * scale, (np.abs(got - want).max(), scale)
    assert (got.argmax(1) == want.argmax(1)).mean() > 0.999


def test_a_failed_export_is_one_warning_and_leaves_no_onnx_file(tmp_path, checkpoint, monkeypatch):
    ckpt = tmp_path / "mc.pt"
    ckpt.write_bytes(checkpoint.read_bytes())
    onnx_path(ckpt).write_bytes(b"an export of the network before")  # of another network: must go too

    def fail(*args, **kwargs):
        raise RuntimeError("unsupported operator aten::foo\n  (a long traceback of the exporter)")

    monkeypatch.setattr(torch.onnx, "export", fail)
    warnings: list[str] = []
    assert deployed_checkpoint({"mc": ckpt}, "mc", warnings.append) == ckpt.resolve()
    assert len(warnings) == 1 and "\n" not in warnings[0], warnings
    assert str(ckpt) in warnings[0] and "RuntimeError: unsupported operator aten::foo" in warnings[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mc.pt"]  # no X.onnx, no partial directory
    assert export_beside(tmp_path / "missing.pt", warnings.append) is None and "missing.pt" in warnings[-1]


def test_export_onnx_refuses_to_replace_a_file_it_did_not_write(tmp_path, checkpoint, capsys, monkeypatch):
    out = tmp_path / "model.onnx"
    out.write_text("a user's file")
    monkeypatch.setattr(torch.onnx, "export", lambda *a, **k: pytest.fail("work began before the check"))
    assert main(["export-onnx", str(checkpoint), "--out", str(out)]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("uda-ros export-onnx: error: ") and str(out) in line and "--force" in line
    assert out.read_text() == "a user's file" and not is_onnx_export(out)


def test_pruned_rounds_lose_their_onnx_exports_with_their_checkpoints(tmp_path):
    record = RoundRecord(tmp_path)
    for i in range(2):
        record.dir(i).mkdir()
        for name in ("mc.pt", "mc.onnx"):
            (record.dir(i) / name).write_bytes(b"x")
    assert record.prune_checkpoints(before=1) == 1
    assert sorted(p.name for p in record.dir(0).iterdir()) == [] and len(list(record.dir(1).iterdir())) == 2

"""The paper's DeepLabV3-ResNet101 checkpoint: loaded as published, fine-tuned in its own class
layout, written back in its format and reloaded the way the paper's code loads it.

The reference format, from the paper's code (aislabunimi/domain.adaptation.3D, Finetune/): a PyTorch
Lightning checkpoint whose "state_dict" keys are prefixed "_model._model." (LightningModule ->
wrapper -> torchvision deeplabv3_resnet101(num_classes=40)), aux_classifier keys present and dropped
on loading; channel k is NYU40 id k + 1; input RGB in [0, 1] without mean/std, 320x240.
The network is randomly initialised here (nothing is downloaded) and run on tiny images.
"""

from __future__ import annotations

import argparse
import copy
import json

import numpy as np
import pytest
import torch
from torchvision.models.segmentation import deeplabv3_resnet101

from uda_ros.cli.main import main
from uda_ros.errors import InputError
from uda_ros.eval.metrics import ConfusionMatrix
from uda_ros.io.bag_reader import BagReader
from uda_ros.io.split import adapt_count
from uda_ros.models.checkpoint import (
    is_reference_checkpoint,
    load_checkpoint,
    save_checkpoint,
    save_model,
)
from uda_ros.models.predictor import Predictor
from uda_ros.models.registry import build_model, class_logits, ignore_index, normalize_images, training_targets
from uda_ros.pipeline.config import AdaptConfig
from uda_ros.pipeline.stages import FinetuneData, finetune
from uda_ros.sim.config import SimConfig
from uda_ros.sim.generate import write_sim_bag
from uda_ros.train.trainer import loss_function

PREFIX = "_model._model."
WINNER = 6  # channel 6 = NYU40 id 7 (table)


def _reference_state() -> dict[str, torch.Tensor]:
    """A random deeplabv3_resnet101(num_classes=40, aux_loss=True) whose classifier votes channel WINNER
    everywhere (last conv weight 0, bias +10 for WINNER and -10 for the rest)."""
    torch.manual_seed(18)
    net = deeplabv3_resnet101(weights=None, weights_backbone=None, num_classes=40, aux_loss=True)
    state = net.state_dict()
    assert any(k.startswith("aux_classifier.") for k in state)
    state["classifier.4.weight"] = torch.zeros_like(state["classifier.4.weight"])
    bias = torch.full((40,), -10.0)
    bias[WINNER] = 10.0
    state["classifier.4.bias"] = bias
    return state


@pytest.fixture(scope="module")
def reference_ckpt(tmp_path_factory):
    """The checkpoint file exactly in the Lightning layout the paper's code writes."""
    path = tmp_path_factory.mktemp("ref") / "best-epoch143-step175536.ckpt"
    state = _reference_state()
    torch.save({"state_dict": {PREFIX + k: v for k, v in state.items()}, "epoch": 143, "global_step": 175536,
                "pytorch-lightning_version": "1.9.0"}, path)
    return path, state


def _load_like_the_paper(path) -> torch.nn.Module:
    """Plain torch + torchvision, as the paper's code loads a checkpoint (Finetune/finetune/*.py)."""
    checkpoint = torch.load(path, map_location="cpu")["state_dict"]
    for key in [k for k in checkpoint if k.startswith("_model._model.aux_classifier")]:
        del checkpoint[key]
    state = {k[len(PREFIX):]: v for k, v in checkpoint.items()}
    net = deeplabv3_resnet101(weights=None, weights_backbone=None, num_classes=40, aux_loss=None)
    net.load_state_dict(state, strict=True)
    return net.eval()


def test_targets_and_predictions_of_both_class_layouts():
    labels = torch.tensor([0, 1, 7, 40])
    assert training_targets(labels, 40).tolist() == [-1, 0, 6, 39] and ignore_index(40) == -1
    assert training_targets(labels, 41).tolist() == [0, 1, 7, 40] and ignore_index(41) == 0
    for channels in (40, 41):
        logits = torch.zeros(1, channels, 1, 1)
        logits[0, WINNER] = 1.0
        assert int(class_logits(logits).argmax(1)) + 1 == WINNER + (1 if channels == 40 else 0)


def test_softmax_ce_is_cross_entropy_of_probabilities():
    torch.manual_seed(0)
    logits = torch.randn(2, 40, 3, 4, requires_grad=True)
    target = torch.randint(0, 40, (2, 3, 4))
    target[0, 0] = -1
    got = loss_function("softmax_ce", -1)(logits, target)
    want = torch.nn.functional.cross_entropy(torch.softmax(logits, 1), target, ignore_index=-1)
    assert torch.allclose(got, want)
    # Bounded: the "logits" it sees are probabilities, so log(sum_j exp(p_j)) - p_target lies in
    # [log(39 + e) - 1, log(39 + e)] whatever the network outputs.
    bound = np.log(39 + np.e)
    assert bound - 1 <= float(got.detach()) <= bound
    assert torch.allclose(loss_function("ce", -1)(logits, target),
                          torch.nn.functional.cross_entropy(logits, target, ignore_index=-1))
    with pytest.raises(InputError, match="unknown loss 'l1'"):
        loss_function("l1", -1)


def test_reference_checkpoint_loads_predicts_finetunes_and_round_trips(reference_ckpt, tmp_path):
    path, original = reference_ckpt
    model, meta = load_checkpoint(path)  # the loader behind `uda-ros adapt --model`, the graph's model parameter
    assert meta == {}
    assert (model.model_name, model.num_classes, model.input_norm) == ("deeplabv3_resnet101", 40, "unit")
    assert model.input_size == (320, 240) and model.checkpoint_format == "reference"
    assert torch.equal(model.state_dict()["classifier.4.bias"], original["classifier.4.bias"])

    # Channel k is NYU40 id k + 1: channel 6 wins everywhere -> id 7.
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    predictor = Predictor(model, input_size=(64, 48))
    labels, probs = predictor.predict(rgb, probabilities=True)
    assert np.all(labels == WINNER + 1)
    assert probs.shape == (41, 48, 64) and np.all(probs[0] == 0) and np.all(probs[WINNER + 1] > 0.99)

    # Unit normalisation: the network sees RGB / 255, nothing else.
    probe = copy.deepcopy(model)
    torch.manual_seed(1)
    torch.nn.init.normal_(probe.classifier[4].weight)  # an input-dependent output
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None]
    with torch.inference_mode():
        got = Predictor(probe, input_size=(64, 48)).logits(rgb[None])
        unit = probe(x.float() / 255.0)
        imagenet = probe(normalize_images(x, "imagenet"))
    assert torch.allclose(got, unit, rtol=1e-3, atol=1e-2) and not torch.allclose(got, imagenet, rtol=0.1, atol=1.0)

    # One fine-tuning step on labels 3 (id 3 = channel 2) with unlabeled pixels: the bias of channel 2
    # goes up, channel 6's down (Adam's first step moves each weight by ~lr). Cross-entropy of the
    # logits: the reference loss barely moves a network this confident (its gradient goes through a
    # saturated softmax), see test_softmax_ce_is_cross_entropy_of_probabilities.
    model.input_size = (64, 48)  # tiny images: a ResNet-101 step at 320x240 takes long on a small CPU
    label = np.full((48, 64), 3, np.uint8)
    label[:10] = 0
    cfg = AdaptConfig(epochs=1, lr=1e-3, batch_size=2, loss="ce")
    tuned = finetune(model, FinetuneData([rgb, rgb[::-1].copy()], {"mc": [label, label]}), "mc", cfg, progress=False,
                     log=lambda _: None)
    bias = tuned.state_dict()["classifier.4.bias"]
    assert bias[2] > original["classifier.4.bias"][2] + 5e-4
    assert bias[WINNER] < original["classifier.4.bias"][WINNER] - 5e-4
    assert tuned.num_classes == 40 and tuned.input_norm == "unit"  # the layout is kept

    # --save-format reference, reloaded by plain torchvision code as the paper's code does.
    out = save_model(tuned, tmp_path / "mc.ckpt", model_name=tuned.model_name, meta={"strategy": "mc"},
                     save_format="reference")
    raw = torch.load(out, map_location="cpu", weights_only=True)
    assert is_reference_checkpoint(raw) and all(k.startswith(PREFIX) for k in raw["state_dict"])
    net = _load_like_the_paper(out)
    mine = tuned.state_dict()
    theirs = net.state_dict()
    assert theirs.keys() == mine.keys()
    assert all(torch.equal(theirs[k], mine[k].float()) for k in mine)
    assert not torch.equal(theirs["classifier.4.bias"], original["classifier.4.bias"])
    with torch.inference_mode():
        out_theirs = net(x.float() / 255.0)["out"]
    assert torch.all(out_theirs.argmax(1) + 1 == torch.from_numpy(Predictor(tuned, input_size=(64, 48)).predict(rgb)))

    # ... and by ours, with its meta.
    again, meta = load_checkpoint(out)
    assert meta["strategy"] == "mc" and meta["input_norm"] == "unit" and meta["num_classes"] == 40
    assert again.input_size == (64, 48) and again.checkpoint_format == "reference"


def test_input_norm_defaults_overrides_and_conflicts(reference_ckpt, tmp_path):
    path, _ = reference_ckpt
    model, _ = load_checkpoint(path, input_norm="imagenet")  # a reference file stores no normalisation
    assert model.input_norm == "imagenet"
    lite = build_model("deeplabv3_efficientnet_lite0", pretrained_backbone=False, input_norm="unit")
    ours = save_checkpoint(lite, tmp_path / "lite.pt", model_name=lite.model_name, meta={})
    assert load_checkpoint(ours)[0].input_norm == "unit"
    with pytest.raises(InputError, match="'unit'-normalised input .*--input-norm imagenet"):
        load_checkpoint(ours, input_norm="imagenet")
    torch.save(lite.state_dict(), tmp_path / "plain.pt")  # a foreign state dict: the flag decides
    assert load_checkpoint(tmp_path / "plain.pt")[0].input_norm == "imagenet"
    assert load_checkpoint(tmp_path / "plain.pt", input_norm="unit")[0].input_norm == "unit"
    # Only the paper's network can be written in its format.
    with pytest.raises(InputError, match="needs the paper's network .*deeplabv3_efficientnet_lite0 with 41 classes"):
        save_model(lite, tmp_path / "x.ckpt", model_name=lite.model_name, meta={}, save_format="reference")
    assert not (tmp_path / "x.ckpt").exists()


def test_lightning_checkpoint_with_pickled_objects_is_one_clear_line(tmp_path):
    state = {PREFIX + "classifier.4.bias": torch.zeros(40)}
    torch.save({"state_dict": state, "hyper_parameters": argparse.Namespace(lr=1e-5)}, tmp_path / "hp.ckpt")
    with pytest.raises(InputError) as info:
        load_checkpoint(tmp_path / "hp.ckpt")
    text = str(info.value)
    assert "\n" not in text and "weights_only=True" in text and "Namespace" in text and "state_dict" in text


@pytest.mark.slow  # about 90 s on 2 loaded cores: the ResNet-101 runs at its 320x240 input
def test_adapt_accepts_the_reference_checkpoint_and_saves_reference_models(reference_ckpt, tmp_path):
    path, _ = reference_ckpt
    bag, run = tmp_path / "bag", tmp_path / "run"
    assert main(["sim", "--domain", "target", "--seed", "6", "--frames", "4", "--size", "64x48",  # a table in view
                 "--out", str(bag)]) == 0
    assert main(["adapt", str(bag), "--model", str(path), "--strategies", "pt,mc", "--epochs", "1",
                 "--loss", "softmax_ce", "--save-format", "reference", "--out", str(run)]) == 0
    report = json.loads((run / "report.json").read_text())
    config = report["config"]
    assert config["loss"] == "softmax_ce" and config["input_norm"] == "unit" and config["num_classes"] == 40
    assert config["model_name"] == "deeplabv3_resnet101" and config["checkpoint_format"] == "reference"
    assert config["save_format"] == "reference" and config["save_models"] is True
    # Y* is id 7 everywhere: its mIoU is class 7's share of the adapt frames' labelled pixels over the classes
    # they show, exactly as scored offline.
    frames = list(BagReader(bag))
    expected = ConfusionMatrix()
    for f in frames[:adapt_count(len(frames), 0.8)]:
        expected.update(np.full_like(f.semantic_gt, 7), f.semantic_gt)
    assert report["pseudo_labels"]["pt"] == round(expected.miou(), 2) > 0
    assert report["per_class"]["pseudo_labels"]["pt"] == expected.per_class() and expected.per_class()["table"] > 0
    saved = run / "models" / "mc.pt"
    assert is_reference_checkpoint(torch.load(saved, map_location="cpu", weights_only=True))
    assert not (run / "models" / "pt.pt").exists()
    _load_like_the_paper(saved)


def test_adapt_refuses_reference_format_for_another_network_before_any_work(tmp_path, capsys):
    bag = tmp_path / "bag"
    write_sim_bag(SimConfig(domain="target", seed=5, frames=4, width=64, height=48), bag)
    lite = build_model("deeplabv3_efficientnet_lite0", pretrained_backbone=False)
    ckpt = save_checkpoint(lite, tmp_path / "lite.pt", model_name=lite.model_name, meta={})
    run = tmp_path / "run"
    assert main(["adapt", str(bag), "--model", str(ckpt), "--save-format", "reference", "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs the paper's network" in err[0]
    assert not run.exists()


@pytest.mark.slow  # about 35 s on 2 loaded cores: one ResNet-101 training step plus rendering
def test_pretrain_writes_the_paper_format(tmp_path, capsys):
    out = tmp_path / "sim_source.ckpt"
    assert main(["pretrain", "--save-format", "reference", "--out", str(out)]) == 2  # the default network is not it
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs the paper's network" in err[0] and not out.exists()
    assert main(["pretrain", "--model", "deeplabv3_resnet101", "--save-format", "reference", "--loss", "softmax_ce",
                 "--sim-seeds", "0", "--frames-per-scene", "2", "--size", "64x48", "--batch-size", "2",
                 "--epochs", "1", "--eval-source-seeds", "none", "--eval-target-seeds", "none",
                 "--out", str(out)]) == 0
    net = _load_like_the_paper(out)
    model, meta = load_checkpoint(out)
    assert (model.num_classes, model.input_norm, model.input_size) == (40, "unit", (64, 48))
    assert meta["config"]["train"]["loss"] == "softmax_ce" and meta["config"]["save_format"] == "reference"
    mine = model.state_dict()
    assert all(torch.equal(v, mine[k]) for k, v in net.state_dict().items())

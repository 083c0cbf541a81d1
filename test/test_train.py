"""Transforms, data sets, the training loop (loss, resume, determinism) and pre-training end to end."""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np
import pytest
import torch

from uda_ros.cli.pretrain import format_seeds, parse_seeds, parse_size
from uda_ros.constants import NUM_CLASSES
from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.models.checkpoint import load_checkpoint
from uda_ros.models.registry import DEFAULT_MODEL, INPUT_MEAN, INPUT_STD, build_model
from uda_ros.pipeline.parallel_finetune import Hooks, auto_workers, finetune_strategies
from uda_ros.pipeline.config import AdaptConfig, epochs_for, label_sets_needed, needs_instances
from uda_ros.pipeline.stages import FinetuneData, strategy_dataset
from uda_ros.train import pretrain as pretrain_module
from uda_ros.train.datasets import LabeledImages, labeled_arrays
from uda_ros.train.trainer import TrainCheckpoint, TrainConfig, train
from uda_ros.train.transforms import (
    ColorJitter,
    RandomCrop,
    RandomHorizontalFlip,
    ToTensor,
    eval_transform,
    train_transform,
)

H, W = 48, 64


def _toy_pair(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two coloured rectangles on a grey background; the label follows the colour (learnable)."""
    rgb = np.full((H, W, 3), 120, np.uint8)
    label = np.full((H, W), 1, np.uint8)  # "wall"
    for colour, cls in (((220, 30, 30), 5), ((30, 30, 220), 7)):
        y, x = rng.integers(0, H - 16), rng.integers(0, W - 20)
        rgb[y : y + 16, x : x + 20] = colour
        label[y : y + 16, x : x + 20] = cls
    label[:2] = 0  # some unlabeled pixels, as in real ground truth
    return rgb, label


def _toy_set(n: int = 8, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    pairs = [_toy_pair(rng) for _ in range(n)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def _frames(n: int, seed: int = 0, with_gt: bool = True) -> list[Frame]:
    intr = CameraIntrinsics(W, H, 50.0, 50.0, (W - 1) / 2, (H - 1) / 2)
    images, labels = _toy_set(n, seed)
    return [
        Frame(i, img, np.zeros((H, W), np.float32), intr, semantic_gt=lbl if with_gt else None)
        for i, (img, lbl) in enumerate(zip(images, labels, strict=True))
    ]


# --- transforms ---------------------------------------------------------------------------------


def test_flip_moves_image_and_labels_together():
    rgb, label = _toy_set(1)[0][0], _toy_set(1)[1][0]
    img, lbl = ToTensor()(rgb, label)
    torch.manual_seed(0)
    flip = RandomHorizontalFlip(p=1.0)
    f_img, f_lbl = flip(img, lbl)
    assert torch.equal(f_img, img.flip(-1)) and torch.equal(f_lbl, lbl.flip(-1))


def test_crop_pads_labels_with_ignore_and_jitter_keeps_labels():
    img, lbl = ToTensor()(*[x[0] for x in _toy_set(1)])
    c_img, c_lbl = RandomCrop((W + 10, H + 6))(img, lbl)
    assert c_img.shape == (3, H + 6, W + 10) and c_lbl.shape == (H + 6, W + 10)
    assert torch.all(c_lbl[H:] == 0) and torch.all(c_lbl[:, W:] == 0)
    j_img, j_lbl = ColorJitter(0.5, 0.5, 0.5, 0.1)(img, lbl)
    assert torch.equal(j_lbl, lbl) and j_img.dtype == torch.uint8 and not torch.equal(j_img, img)


def test_train_and_eval_transforms_give_network_inputs():
    rgb, label = (x[0] for x in _toy_set(1))
    x, y = eval_transform()(rgb, label)
    assert x.dtype == torch.float32 and x.shape == (3, H, W) and y.dtype == torch.int64
    expected = (rgb[5, 7, 0] / 255.0 - INPUT_MEAN[0]) / INPUT_STD[0]
    assert x[0, 5, 7].item() == pytest.approx(expected, abs=1e-5)
    assert torch.equal(y, torch.from_numpy(label.astype(np.int64)))
    x, y = train_transform(crop=(32, 24), scale=(0.5, 1.5))(rgb, label)
    assert x.shape == (3, 24, 32) and y.shape == (24, 32)
    assert set(torch.unique(y).tolist()) <= {0, 1, 5, 7}  # nearest resampling: no blended ids
    with pytest.raises(ValueError, match="crop"):
        train_transform(scale=(0.5, 1.5))


# --- data sets ----------------------------------------------------------------------------------


def test_labeled_images_validate_and_concat_label_sets():
    images, labels = _toy_set(3)
    ds = LabeledImages(images, labels)
    assert len(ds) == 3 and ds[1][0].shape == (3, H, W)
    with pytest.raises(ValueError, match="3 images but 2"):
        LabeledImages(images, labels[:2])
    with pytest.raises(ValueError, match="labels 0"):
        LabeledImages(images, [lbl.astype(np.int32) for lbl in labels])
    other = [np.full_like(lbl, 9) for lbl in labels]
    both = strategy_dataset(images, {"ir_g": labels, "ir_i": other}, "ir_gi")
    assert len(both) == 6
    both.transform = LabeledImages(images, labels).transform  # deterministic, to compare images
    assert torch.equal(both[4][0], both[5][0])  # the same image, once per label set
    assert torch.all(both[5][1] == 9) and not torch.all(both[4][1] == 9)


def test_rehearsal_pairs_join_every_strategy_as_often_as_a_keyframe():
    images, labels = _toy_set(3)
    source = [(np.zeros((H * 2, W * 2, 3), np.uint8), np.full((H * 2, W * 2), 11, np.uint8))]
    mc = strategy_dataset(images, {"mc": labels}, "mc", rehearsal=source)
    both = strategy_dataset(images, {"ir_g": labels, "ir_i": labels}, "ir_gi", rehearsal=source)
    assert len(mc) == 4 and len(both) == 8  # IR_GI: each keyframe twice, so the source frame twice too
    mc.transform = LabeledImages(images, labels).transform
    image, label = mc[3]
    assert image.shape == (3, H, W) and torch.all(label == 11)  # resized to the keyframes' size, its own labels


def test_labeled_arrays_skip_frames_without_ground_truth_and_resize():
    frames = _frames(3) + _frames(2, with_gt=False)
    images, labels = labeled_arrays(frames, size=(32, 24))
    assert len(images) == 3 and images[0].shape == (24, 32, 3) and labels[0].shape == (24, 32)
    assert set(np.unique(np.concatenate([lbl.ravel() for lbl in labels]))) <= {0, 1, 5, 7}
    with pytest.raises(InputError, match="bag.mcap: no frames with semantic ground truth"):
        labeled_arrays(_frames(2, with_gt=False), source="bag.mcap")
    ds = LabeledImages.from_frames(frames)
    assert len(ds) == 3


# --- training loop ------------------------------------------------------------------------------


def _fresh_model(seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return build_model(DEFAULT_MODEL, pretrained_backbone=False)


def test_training_loss_decreases(tmp_path):
    ds = LabeledImages(*_toy_set(8), transform=train_transform(jitter=None))
    result = train(_fresh_model(), ds, TrainConfig(lr=1e-3, epochs=6, batch_size=4), progress=False, log=lambda s: None)
    assert len(result.losses) == 6 and np.isfinite(result.losses).all()
    assert result.losses[-1] < 0.7 * result.losses[0]
    assert result.images_per_s > 0 and result.start_epoch == 0


def test_resume_continues_from_the_saved_epoch_exactly(tmp_path):
    ds = LabeledImages(*_toy_set(8), transform=train_transform())
    cfg = TrainConfig(lr=5e-4, epochs=3, batch_size=4, seed=3)
    quiet = {"progress": False, "log": lambda s: None}

    whole = _fresh_model()
    full = train(whole, ds, cfg, checkpoint=TrainCheckpoint(tmp_path / "full.pt"), **quiet)

    interrupted = dataclasses.replace(cfg, epochs=2)
    train(_fresh_model(), ds, interrupted, checkpoint=TrainCheckpoint(tmp_path / "part.pt"), **quiet)
    messages: list[str] = []
    resumed_model = _fresh_model()
    resumed = train(resumed_model, ds, cfg, checkpoint=TrainCheckpoint(tmp_path / "part.pt"), progress=False,
                    log=messages.append)
    assert resumed.start_epoch == 2 and len(resumed.losses) == 3
    assert any("resuming after epoch 2" in m for m in messages)
    assert resumed.losses == pytest.approx(full.losses, rel=1e-5)
    for key, value in whole.state_dict().items():
        assert torch.allclose(value.float(), resumed_model.state_dict()[key].float(), atol=1e-5), key

    # The checkpoint is a model checkpoint as well: the segmentation node can load it directly.
    model, meta = load_checkpoint(tmp_path / "part.pt")
    assert meta["train"]["epoch"] == 3 and model.model_name == DEFAULT_MODEL
    # A finished run resumes to nothing left to do.
    again = train(_fresh_model(), ds, cfg, checkpoint=TrainCheckpoint(tmp_path / "part.pt"), **quiet)
    assert again.start_epoch == 3 and again.losses == pytest.approx(resumed.losses)


def test_batches_without_labelled_pixels_are_skipped():
    images, labels = _toy_set(4)
    ds = LabeledImages(images, [np.zeros_like(lbl) for lbl in labels])
    result = train(_fresh_model(), ds, TrainConfig(lr=1e-5, epochs=1, batch_size=2), progress=False,
                   log=lambda s: None)
    assert result.skipped_batches == 2 and np.isnan(result.losses[0])
    with pytest.raises(InputError, match="at least 2"):
        train(_fresh_model(), LabeledImages(images[:1], labels[:1]), TrainConfig(lr=1e-5, batch_size=4, epochs=1),
              progress=False)


def _batchnorm_stats(model: torch.nn.Module) -> list[torch.Tensor]:
    return [m.running_mean.clone() for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]


@pytest.mark.parametrize("freeze", [True, False])
def test_frozen_batchnorm_keeps_running_statistics_but_learns(freeze):
    ds = LabeledImages(*_toy_set(4), transform=train_transform(jitter=None))
    model = _fresh_model()
    before_stats = _batchnorm_stats(model)
    before_weights = [p.detach().clone() for p in model.parameters()]
    cfg = TrainConfig(lr=1e-3, epochs=1, batch_size=2, freeze_batchnorm=freeze)
    train(model, ds, cfg, progress=False, log=lambda s: None)
    unchanged = [torch.equal(a, b) for a, b in zip(before_stats, _batchnorm_stats(model), strict=True)]
    assert all(unchanged) if freeze else not any(unchanged)
    assert any(not torch.equal(a, b) for a, b in zip(before_weights, model.parameters(), strict=True))
    assert not model.training


def test_paper_finetuning_settings():
    cfg = AdaptConfig()
    assert (cfg.lr, cfg.batch_size, cfg.epochs, cfg.loss) == (1e-5, 4, 10, "ce")
    assert epochs_for("ir_gi", cfg.epochs) == 5
    assert epochs_for("mc", 2) == 2
    assert epochs_for("ir_g3d", cfg.epochs) == 5 and epochs_for("ir_3d", cfg.epochs) == 10  # two sets: half
    assert label_sets_needed(["ir_g3d"]) == ["ir_g"] and needs_instances(["pt", "ir_g3d"])
    assert not needs_instances(["pt", "mc", "ir_gi"])
    train_cfg = TrainConfig(lr=cfg.lr, batch_size=cfg.batch_size, epochs=cfg.epochs)
    assert cfg.freeze_batchnorm and not train_cfg.freeze_batchnorm and train_cfg.schedule == "constant"  # fine-tuning only
    with pytest.raises(InputError, match="schedule"):
        TrainConfig(lr=1e-5, batch_size=4, epochs=1, schedule="cosine")


def test_strategies_trained_in_worker_processes_match_training_in_process():
    images, labels = _toy_set(8)
    rng = np.random.default_rng(1)
    sets = {"mc": labels, "ir_g": [rng.integers(0, NUM_CLASSES, lab.shape, dtype=np.uint8) for lab in labels]}
    sets["ir_i"] = sets["ir_g"][::-1]
    source = _fresh_model().eval()
    cfg = AdaptConfig(epochs=2, lr=1e-3)
    here = finetune_strategies(source, FinetuneData(images, sets), ("pt", "mc", "ir_gi"), cfg, workers=1)
    apart = finetune_strategies(source, FinetuneData(images, sets), ("pt", "mc", "ir_gi"), cfg, workers=2,
                                hooks=Hooks(log=lambda s: None))
    assert list(here) == list(apart) == ["mc", "ir_gi"]
    for strategy in here:
        a, b = here[strategy].state_dict(), apart[strategy].state_dict()
        moved = max(float((a[k] - v).abs().max()) for k, v in source.state_dict().items() if v.is_floating_point())
        diff = max(float((a[k] - b[k]).abs().max()) for k in a if a[k].is_floating_point())
        assert moved > 1e-3 and diff < 1e-2 * moved  # same run; thread count only reorders float sums
        assert not apart[strategy].training
    assert auto_workers(4, "cpu") == min(4, os.cpu_count()) and auto_workers(4, "cuda") == 1


def test_rehearsal_reaches_the_worker_processes():
    images, labels = _toy_set(6)
    sets = {"mc": labels, "ir_g": labels[::-1]}
    rehearsal = list(zip(*_toy_set(6, seed=5), strict=True))
    source = _fresh_model().eval()
    cfg = AdaptConfig(epochs=1, lr=1e-3)
    run = lambda workers, strategies, pairs: finetune_strategies(  # noqa: E731
        source, FinetuneData(images, sets, pairs), strategies, cfg, workers=workers,
        hooks=Hooks(log=lambda s: None, progress=False))["mc"].state_dict()
    here, apart, without = run(1, ("mc",), rehearsal), run(2, ("mc", "ir_g"), rehearsal), run(1, ("mc",), ())
    floats = [k for k in here if here[k].is_floating_point()]
    gap = max(float((here[k] - without[k]).abs().max()) for k in floats)
    assert gap > 1e-4 and max(float((here[k] - apart[k]).abs().max()) for k in floats) < 1e-2 * gap


# --- pre-training end to end (simulator replaced by toy frames) -----------------------------------


def test_pretrain_trains_evaluates_and_writes_the_checkpoint(tmp_path, monkeypatch):
    calls = []

    def fake_sim_frames(seeds, frames_per_scene, *, domain="source", sequences=1, period_s=None):
        calls.append((tuple(seeds), frames_per_scene, domain, period_s))
        for seed in seeds:
            yield from _frames(frames_per_scene, seed=seed + (100 if domain == "target" else 0))

    monkeypatch.setattr(pretrain_module, "sim_frames", fake_sim_frames)
    cfg = pretrain_module.PretrainConfig(
        sim_seeds=(0, 1),
        frames_per_scene=4,
        size=(W, H),
        train=TrainConfig(lr=1e-3, batch_size=4, epochs=2, schedule="poly"),
        eval_source_seeds=(50,),
        eval_target_seeds=(100,),
        eval_frames_per_scene=2,
        half=True,
    )
    out = tmp_path / "source.pt"
    lines: list[str] = []
    result = pretrain_module.pretrain(cfg, out, progress=False, log=lines.append)
    assert calls[0] == ((0, 1), 4, "source", cfg.sim_period_s)
    assert {(c[2], c[3]) for c in calls[1:]} == {("source", cfg.eval_period_s), ("target", cfg.eval_period_s)}
    assert result.images == 8 and set(result.miou) == {"source", "target"}
    assert all(0.0 <= v <= 100.0 for v in result.miou.values())
    assert any(line.startswith("mIoU target") for line in lines)
    model, meta = load_checkpoint(out)
    assert meta["miou"] == result.miou and meta["data"]["images"] == 8 and len(meta["losses"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["source.pt"]  # the .resume file is gone
    labels = pretrain_module.Predictor(model).predict(np.zeros((H, W, 3), np.uint8))
    assert labels.min() >= 1 and labels.max() < NUM_CLASSES


def test_cli_seed_and_size_parsing():
    assert parse_seeds("0-3,7") == (0, 1, 2, 3, 7) and parse_seeds("none") == ()
    assert format_seeds(range(0, 24)) == "0-23" and format_seeds((1, 5)) == "1,5"
    assert parse_size("320x240") == (320, 240)
    for bad in ("a-b", "3-1,2,2"):
        with pytest.raises(InputError, match="seeds"):
            parse_seeds(bad)
    with pytest.raises(InputError, match="WIDTHxHEIGHT"):
        parse_size("320")


def test_a_failing_strategy_stops_the_other_workers_at_once():
    images, labels = _toy_set(8)
    sets = {"mc": labels, "ir_g": [lab[:-1] for lab in labels]}  # one row short: ir_g fails on its first batch
    t0 = time.monotonic()
    with pytest.raises(ValueError, match=r"expected uint8 \(48, 64\)"):
        finetune_strategies(_fresh_model().eval(), FinetuneData(images, sets), ("mc", "ir_g"), AdaptConfig(epochs=300),
                            workers=2, hooks=Hooks(log=lambda s: None))
    # mc's 300 epochs take minutes here (about 3 min on the 2-core VM); waiting for them is the bug.
    # Start-up of the two spawned workers and the failure take seconds.
    assert time.monotonic() - t0 < 60


def test_round_runner_reports_and_reuses_the_checkpoints_of_a_round(tmp_path):
    from uda_ros.pipeline.round import EvalFrames, ReportContext, RoundCheckpoints, RoundData, run_round

    images, labels = _toy_set(4)
    data = RoundData(images, {"pt": labels, "mc": labels}, list(labels), hits=[np.ones(labels[0].shape, bool)] * 4)
    cfg = AdaptConfig(strategies=("pt", "mc"), epochs=1, lr=1e-3)
    source = _fresh_model().eval()
    lines = []

    def once():
        return run_round(data, EvalFrames(zip(images, labels, strict=True), len(images)), source, cfg,
                         context=ReportContext(frames={"adapt": 5, "integrated": 4}, config={"bag": "b"}),
                         checkpoints=RoundCheckpoints(tmp_path / "round", meta={"round": 0}),
                         hooks=Hooks(log=lines.append, progress=False))

    first = once()
    report = first.report
    assert set(report["pseudo_labels"]) == {"pt", "mc"} and set(report["adapted"]) == {"pt", "mc"}
    assert report["frames"] == {"adapt": 5, "test": 4, "integrated": 4, "scored": 4, "lost": 0}
    assert report["coverage"] == {"mc_hit": 1.0} and report["config"] == {"bag": "b", "strategies": ["pt", "mc"]}
    assert list(report["timing_s"]) == ["train", "evaluate", "total"]
    assert sorted(p.name for p in (tmp_path / "round").iterdir()) == ["mc.pt"]  # no .train.pt left behind
    second = once()  # a restarted round loads what was trained instead of training again
    assert any("mc already trained" in line for line in lines)
    assert second.report["adapted"] == report["adapted"]

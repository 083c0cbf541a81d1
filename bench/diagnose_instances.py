#!/usr/bin/env python3
"""Instance-layer rules and the map confidence on one development walk, without fine-tuning.

    .venv/bin/python bench/diagnose_instances.py BAG [RULES_JSON ...]
    e.g. bench/diagnose_instances.py bags/target_seed110 '{}' '{"merge_overlap": 0.8}'

Runs the offline pipeline's pseudo-label stages on the adapt frames as `uda-ros adapt` does (Y* from the
default model fused into the semantic TSDF at 5 cm, Y^MC rendered at each pose, the geometric
segmenter's informed masks painted into Y^IR informed), and lifts the same masks into one instance layer
per RULES_JSON (InstanceConfig fields over the defaults; none given: the defaults). Prints the mIoU,
instance purity and share of wrong instances of Y*, Y^MC, Y^IR informed and each Y^IR3D, and how well
the Y^MC confidence ranks right and wrong pixels (AUROC; accuracy of the pixels kept and dropped at
thresholds). A development tool: run it on development bags only (uda_ros/sim/seeds.py).
"""

from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uda_ros.io.bag_reader import BagReader  # noqa: E402
from uda_ros.io.split import adapt_count  # noqa: E402
from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer  # noqa: E402
from uda_ros.mapping.label_renderer import LabelRenderer  # noqa: E402
from uda_ros.mapping.semantic_tsdf import SemanticTSDF, valid_pose  # noqa: E402
from uda_ros.models.checkpoint import load_default_model  # noqa: E402
from uda_ros.models.predictor import Predictor  # noqa: E402
from uda_ros.pipeline.config import AdaptConfig  # noqa: E402
from uda_ros.pipeline.stages import (InformedMasks, build_segmenter, instance_masker, instance_purity,  # noqa: E402
                                     pseudo_label_quality)
from uda_ros.refine.refine import refine_labels  # noqa: E402

THRESHOLDS = (0.25, 0.5, 0.75, 0.9)


def auroc(score: np.ndarray, positive: np.ndarray) -> float:
    """Probability that a random right pixel scores above a random wrong one (ties by rank order)."""
    ranks = np.empty(score.size)
    ranks[np.argsort(score, kind="stable")] = np.arange(1, score.size + 1)
    pos = int(positive.sum())
    neg = score.size - pos
    return float((ranks[positive].sum() - pos * (pos + 1) / 2) / (pos * neg)) if pos and neg else float("nan")


def main() -> int:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    bag, rules = Path(sys.argv[1]), [json.loads(r) for r in sys.argv[2:]] or [{}]
    cfg = AdaptConfig()
    reader = BagReader(bag)
    adapt = range(adapt_count(len(reader), cfg.adapt_fraction))
    predictor = Predictor(load_default_model()[0])
    tsdf = SemanticTSDF()
    y_stars = []
    for frame in tqdm(itertools.islice(iter(reader), adapt.start, adapt.stop), total=len(adapt), desc="integrate"):
        y_stars.append(predictor.predict(frame.rgb))
        tsdf.integrate_frame(frame, y_stars[-1])
    masker = instance_masker(InformedMasks(build_segmenter(cfg.segmenter), cfg.refine))
    layers = [InstanceLayer(InstanceConfig(**r)) for r in rules]
    renderer = LabelRenderer(tsdf, cfg.render)
    sets: dict[str, list[np.ndarray]] = {"pt": [], "mc": [], "ir_i": []}
    gts, instances, confidence, lifted = [], [], [], []
    for i, frame in enumerate(tqdm(itertools.islice(iter(reader), adapt.start, adapt.stop), total=len(adapt),
                                   desc="render+lift")):
        if not valid_pose(frame.pose):
            continue
        rendered = renderer.render(frame.intrinsics, frame.pose)
        masks = masker(frame, rendered.labels)
        stack = masks[None] == np.arange(1, int(masks.max()) + 1)[:, None, None]
        sets["pt"].append(y_stars[i])
        sets["mc"].append(rendered.labels)
        sets["ir_i"].append(refine_labels(rendered.labels, stack, order="given"))
        gts.append(frame.semantic_gt)
        instances.append(frame.instance_gt)
        confidence.append(rendered.confidence)
        lifted.append((masks, [layer.lift(masks, rendered.depth, frame.intrinsics, frame.pose) for layer in layers]))
    for j, (layer, rule) in enumerate(zip(layers, rules, strict=True)):
        classes = layer.instance_classes(tsdf)
        name = "ir_3d " + json.dumps(rule)
        sets[name] = [layer.paint(masks, ids[j], classes, y)[0] for (masks, ids), y in zip(lifted, sets["mc"],
                                                                                           strict=True)]
        print(f"{name}: {layer.num_instances} instances, {layer.num_blocks} blocks")
    miou, _ = pseudo_label_quality(sets, gts)
    purity = instance_purity(sets, instances, gts)
    print(f"{'set':40s} {'mIoU':>6s} {'purity':>7s} {'wrong':>6s}")
    for name in sets:
        print(f"{name:40s} {miou[name]:6.2f} {purity[name]['purity']:7.2f} {purity[name]['wrong']:6.2f}")
    score = np.concatenate([c.ravel() for c in confidence])
    y = np.concatenate([m.ravel() for m in sets["mc"]])
    gt = np.concatenate([g.ravel() for g in gts])
    scored = (gt >= 1) & (gt <= 40)
    score, right = score[scored], y[scored] == gt[scored]
    print(f"Y^MC confidence: pixel accuracy {right.mean():.3f}, AUROC right vs wrong {auroc(score, right):.3f}")
    for t in THRESHOLDS:
        keep = score >= t * 255
        print(f"  threshold {t:.2f}: keeps {keep.mean():.3f} of the pixels, accuracy kept {right[keep].mean():.3f}, "
              f"dropped {right[~keep].mean() if (~keep).any() else float('nan'):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

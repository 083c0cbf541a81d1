"""Refinement quality on bags, with the network's own Y*: what `uda-ros adapt` measures as
pseudo-label mIoU, for several geometric-segmenter settings in one run.

For each bag: the default model labels the adapt frames (first 80 %), Y* is fused into the
semantic TSDF, Y^MC is rendered at every pose and refined with grid and informed prompts by the
geometric segmenter of every --variant (GeometricConfig or RefineConfig fields). Prints mIoU % of Y*, Y^MC and each variant's Y^IR per bag,
the average over bags, and each variant's worst classes against Y^MC. Rooms run in parallel.

    .venv/bin/python bench/bench_refine_bags.py bags/tune_seed110 bags/tune_seed111 \\
        --variant default --variant no_texture:texture_window=0

Tune on rooms you will not evaluate on: the paper tables use target rooms 100-102.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from uda_ros.refine.refine import RefineConfig
from uda_ros.refine.segmenters.geometric import GeometricConfig


def parse_variant(text: str) -> tuple[str, dict, dict]:
    """'name:key=value,key=value' -> (name, GeometricConfig overrides, RefineConfig overrides)."""
    name, _, spec = text.partition(":")
    overrides: tuple[dict, dict] = ({}, {})
    for item in filter(None, spec.split(",")):
        key, _, value = item.partition("=")
        for defaults, target in zip((GeometricConfig(), RefineConfig()), overrides, strict=True):
            if hasattr(defaults, key):
                target[key] = type(getattr(defaults, key))(value)
                break
        else:
            raise SystemExit(f"--variant {text}: neither GeometricConfig nor RefineConfig has a field {key!r}")
    return name, *overrides


def room(bag: str, variants: list[tuple[str, dict, dict]], adapt_fraction: float) -> tuple[str, dict, dict]:
    import torch

    from uda_ros.io.bag_reader import BagReader
    from uda_ros.mapping.config import MapConfig
    from uda_ros.mapping.label_renderer import LabelRenderer
    from uda_ros.mapping.semantic_tsdf import SemanticTSDF
    from uda_ros.models.checkpoint import default_checkpoint_path, load_checkpoint
    from uda_ros.models.predictor import Predictor
    from uda_ros.pipeline.stages import make_refiners, pseudo_label_quality

    torch.set_num_threads(1)
    frames = list(BagReader(bag))
    frames = frames[: int(round(len(frames) * adapt_fraction))]
    predictor = Predictor(load_checkpoint(default_checkpoint_path())[0])
    tsdf = SemanticTSDF(MapConfig())
    sets = {"Y*": [predictor.predict(f.rgb) for f in frames]}
    for f, y in zip(frames, sets["Y*"], strict=True):
        tsdf.integrate_frame(f, y)
    renderer = LabelRenderer(tsdf)
    sets["Y^MC"] = [renderer.render(f.intrinsics, f.pose).labels for f in frames]
    for name, seg_overrides, refine_overrides in variants:
        refiners = make_refiners(("ir_g", "ir_i"), "geometric", segmenter_options=seg_overrides,
                                 refine=RefineConfig(**refine_overrides))
        grid, informed = [], []
        for f, y_mc in zip(frames, sets["Y^MC"], strict=True):  # both strategies of a frame share its over-segmentation
            grid.append(refiners["ir_g"](f, y_mc))
            informed.append(refiners["ir_i"](f, y_mc))
        sets[f"{name} grid"], sets[f"{name} informed"] = grid, informed
    miou, per_class = pseudo_label_quality(sets, [f.semantic_gt for f in frames])
    return bag, miou, per_class


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bags", nargs="+")
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME[:key=value,...] of GeometricConfig (repeatable; default: the defaults)")
    ap.add_argument("--adapt-fraction", type=float, default=0.8)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    variants = [parse_variant(v) for v in (args.variant or ["default"])]
    with ProcessPoolExecutor(max_workers=min(args.workers, len(args.bags))) as pool:
        results = list(pool.map(room, args.bags, [variants] * len(args.bags), [args.adapt_fraction] * len(args.bags)))
    names = list(results[0][1])
    print("mIoU % on the adapt frames; " + "; ".join(f"{n} = {({**g, **r}) or 'defaults'}" for n, g, r in variants))
    print(f"{'bag':28s}" + "".join(f"{n:>20s}" for n in names))
    for bag, miou, _ in results:
        print(f"{os.path.basename(bag.rstrip('/')):28s}" + "".join(f"{miou[n]:20.2f}" for n in names))
    print(f"{'average':28s}" + "".join(f"{np.mean([r[1][n] for r in results]):20.2f}" for n in names))
    for n in names[2:]:
        worst = {}
        for _, _, pc in results:
            for c, v in pc[n].items():
                worst[c] = worst.get(c, 0.0) + (v - pc["Y^MC"][c]) / len(results)
        print(f"  {n}: worst classes vs Y^MC (mean IoU change) "
              + ", ".join(f"{c} {d:+.1f}" for c, d in sorted(worst.items(), key=lambda x: x[1])[:3]))


if __name__ == "__main__":
    main()

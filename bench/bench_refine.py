"""Instance-aware refinement: speed per 320x240 frame and Y^IR quality on simulated scans.

Prints
1. geometric segmenter: ms per frame and strategy (grid, informed), cold (the frame's
   over-segmentation included) and warm (over-segmentation cached, prompts only);
2. sam: a randomly initialised SAM2-tiny built in-process (timing only: its masks are meaningless),
   image encoding and each strategy's prompts, on --device (cpu by default, cuda where lent);
3. mIoU (%) of Y^MC and of Y^IR (grid, informed) with geometric and oracle masks, on target-domain
   scans of uda_ros.sim (one room per seed). Y^MC comes from the real mapping stage (uda_ros.mapping:
   semantic TSDF + ray-cast rendering) fed with a noisy ground-truth stand-in for the network's Y*
   (see `y_star_proxy`); without uda_ros.mapping, a corrupted-ground-truth proxy of Y^MC is used.

    .venv/bin/python bench/bench_refine.py [--seeds 0,1,2,3,4] [--frames 60] [--device cuda] [--no-sam]
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from uda_ros.eval.metrics import ConfusionMatrix
from uda_ros.refine.prompts import Prompts, grid_prompts, informed_prompts
from uda_ros.refine.refine import RefineConfig, refine_grid, refine_informed
from uda_ros.refine.segmenters import make_segmenter


def load_frames(seeds: list[int], frames: int, size: tuple[int, int]):
    from uda_ros.sim.config import SimConfig
    from uda_ros.sim.generate import iter_frames

    return {s: list(iter_frames(SimConfig(domain="target", seed=s, frames=frames, width=size[0], height=size[1])))
            for s in seeds}


def boundary_band(labels: np.ndarray, width: int) -> np.ndarray:
    edge = np.zeros(labels.shape, bool)
    edge[:, 1:] |= labels[:, 1:] != labels[:, :-1]
    edge[1:, :] |= labels[1:, :] != labels[:-1, :]
    return ndimage.binary_dilation(edge, iterations=width) if width > 0 else edge


def y_star_proxy(gt: np.ndarray, inst: np.ndarray, rng: np.random.Generator, confusion: np.ndarray,
                 wrong_instances: set[int]) -> np.ndarray:
    """A stand-in for a source-trained network's per-frame labels.

    Errors: class boundaries shifted by 1-4 px in a random direction; 3 random discs (radius 8-30 px)
    of a confused class; instances in `wrong_instances` take their confused class in every frame (the
    consistent error no fusion can remove).
    """
    y = gt.copy()
    for iid in wrong_instances:
        m = inst == iid
        y[m] = confusion[gt[m]]
    shift = rng.integers(-4, 5, size=2)
    band = boundary_band(gt, int(np.abs(shift).max()))
    y[band] = np.roll(y, tuple(shift), axis=(0, 1))[band]
    h, w = gt.shape
    vv, uu = np.mgrid[:h, :w]
    for _ in range(3):
        cu, cv, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(8, 30)
        disc = (uu - cu) ** 2 + (vv - cv) ** 2 < r * r
        y[disc] = confusion[y[disc]]
    y[gt == 0] = np.where(y[gt == 0] == 0, 1, y[gt == 0])  # the network always predicts a class
    return y


def y_mc_proxy(gt: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Without a map: ground truth with every class boundary bled 3 px one way and a few holes."""
    y = gt.copy()
    band = boundary_band(gt, 3)
    y[band] = np.roll(gt, (3, 3), axis=(0, 1))[band]
    h, w = gt.shape
    vv, uu = np.mgrid[:h, :w]
    for _ in range(2):
        y[(uu - rng.uniform(0, w)) ** 2 + (vv - rng.uniform(0, h)) ** 2 < rng.uniform(5, 20) ** 2] = 0
    return y


def mapped_y_mc(frames, rng: np.random.Generator) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(Y*, Y^MC) per frame: Y* proxies fused into the semantic TSDF, Y^MC rendered at every pose."""
    from uda_ros.mapping.config import MapConfig
    from uda_ros.mapping.label_renderer import LabelRenderer
    from uda_ros.mapping.semantic_tsdf import SemanticTSDF

    confusion = rng.permutation(41).astype(np.uint8)
    confusion[0] = 0
    ids = sorted({int(i) for f in frames for i in np.unique(f.instance_gt) if i > 0})
    wrong = {i for i in ids if rng.random() < 0.15}
    tsdf = SemanticTSDF(MapConfig())
    y_stars = []
    for f in frames:
        y = y_star_proxy(f.semantic_gt, f.instance_gt, rng, confusion, wrong)
        y_stars.append(y)
        tsdf.integrate(f.depth, f.intrinsics, f.pose, y)
    renderer = LabelRenderer(tsdf)
    return y_stars, [renderer.render(f.intrinsics, f.pose).labels for f in frames]


def frame_kw(f) -> dict:
    return {"depth": f.depth, "intrinsics": f.intrinsics, "instance_gt": f.instance_gt}


def bench_geometric_speed(frames, cfg: RefineConfig) -> None:
    rng = np.random.default_rng(0)
    cold = {"grid": [], "informed": []}
    warm = {"grid": [], "informed": []}
    overseg = []
    fns = {"grid": refine_grid, "informed": refine_informed}
    for f in frames:
        y_mc = y_mc_proxy(f.semantic_gt, rng)
        for first, second in (("grid", "informed"), ("informed", "grid")):
            seg = make_segmenter("geometric")
            t0 = time.perf_counter()
            fns[first](f.rgb, y_mc, seg, cfg, **frame_kw(f))
            t1 = time.perf_counter()
            fns[second](f.rgb, y_mc, seg, cfg, **frame_kw(f))
            t2 = time.perf_counter()
            cold[first].append(t1 - t0)
            warm[second].append(t2 - t1)
        seg = make_segmenter("geometric")
        t0 = time.perf_counter()
        seg.regions(f.rgb, f.depth, f.intrinsics)
        overseg.append(time.perf_counter() - t0)
    h, w = frames[0].rgb.shape[:2]
    print(f"geometric segmenter, {w}x{h}, {len(frames)} frames (ms per frame, mean / max):")
    print(f"  over-segmentation        {1e3 * np.mean(overseg):7.1f} / {1e3 * np.max(overseg):7.1f}")
    for s in ("grid", "informed"):
        print(f"  {s:9s} cold (incl. over-seg) {1e3 * np.mean(cold[s]):7.1f} / {1e3 * np.max(cold[s]):7.1f}"
              f"   warm {1e3 * np.mean(warm[s]):7.1f} / {1e3 * np.max(warm[s]):7.1f}")


def bench_sam_speed(frames, cfg: RefineConfig, device: str) -> None:
    import torch
    from ultralytics.models.sam.build import build_sam2_t

    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sam2_t.pt"
        torch.save({"model": build_sam2_t(checkpoint=None).state_dict()}, path)
        t0 = time.perf_counter()
        seg = make_segmenter("sam", checkpoint=path, device=device)
        load = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    f0 = frames[0]
    seg.segment(f0.rgb[::-1].copy(), grid_prompts(*f0.rgb.shape[:2], 64))  # warm-up on another image
    enc, grid, informed, n_grid, n_inf = [], [], [], [], []
    for f in frames:
        y_mc = y_mc_proxy(f.semantic_gt, rng)
        h, w = y_mc.shape
        sync()
        t0 = time.perf_counter()
        seg.segment(f.rgb, Prompts(points=np.array([[w / 2.0, h / 2.0]])))  # image encoding + one decode
        sync()
        t1 = time.perf_counter()
        refine_grid(f.rgb, y_mc, seg, cfg)
        sync()
        t2 = time.perf_counter()
        refine_informed(f.rgb, y_mc, seg, cfg)
        sync()
        t3 = time.perf_counter()
        enc.append(t1 - t0)
        grid.append(t2 - t1)
        informed.append(t3 - t2)
        n_grid.append(len(grid_prompts(h, w, cfg.grid_spacing)))
        n_inf.append(len(informed_prompts(y_mc, cfg.min_area_frac)))
    print(f"sam (random SAM2-tiny, timing only) on {device}, {len(frames)} frames, model load {load:.1f} s:")
    print(f"  image encoding + 1 prompt {1e3 * np.mean(enc):8.1f} ms")
    print(f"  grid     ({np.mean(n_grid):4.0f} prompts)  {1e3 * np.mean(grid):8.1f} ms (image already encoded)")
    print(f"  informed ({np.mean(n_inf):4.0f} prompts)  {1e3 * np.mean(informed):8.1f} ms (image already encoded)")


def bench_quality(scans: dict, cfg: RefineConfig, every: int) -> None:
    have_map = importlib.util.find_spec("uda_ros.mapping.label_renderer") is not None
    rng = np.random.default_rng(0)
    names = ["Y*", "Y^MC"] if have_map else ["Y^MC"]
    names += [f"Y^IR {s} {m}" for m in ("geometric", "oracle") for s in ("grid", "informed")]
    total = {n: ConfusionMatrix() for n in names}
    segs = {m: make_segmenter(m) for m in ("geometric", "oracle")}
    fns = {"grid": refine_grid, "informed": refine_informed}
    evaluated = 0
    for seed, frames in scans.items():
        per = {n: ConfusionMatrix() for n in names}
        if have_map:
            y_stars, y_mcs = mapped_y_mc(frames, rng)
        else:
            y_stars, y_mcs = [None] * len(frames), [y_mc_proxy(f.semantic_gt, rng) for f in frames]
        for i in range(0, len(frames), every):
            f, y_mc = frames[i], y_mcs[i]
            results = {"Y^MC": y_mc}
            if have_map:
                results["Y*"] = y_stars[i]
            for m, seg in segs.items():
                for s, fn in fns.items():
                    results[f"Y^IR {s} {m}"] = fn(f.rgb, y_mc, seg, cfg, **frame_kw(f))
            for n, y in results.items():
                per[n].update(y, f.semantic_gt)
            evaluated += 1
        print(f"  room seed {seed}: " + "  ".join(f"{n} {per[n].miou():5.1f}" for n in names))
        for n in names:
            total[n].merge(per[n])
    source = "mapped (semantic TSDF of Y* proxies)" if have_map else "corrupted-GT proxy"
    print(f"mIoU % over {evaluated} frames, Y^MC {source}:")
    for n in names:
        print(f"  {n:22s} {total[n].miou():6.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2,3,4", help="sim rooms (seed %% 5 = room type)")
    ap.add_argument("--frames", type=int, default=60, help="frames per room (all are mapped)")
    ap.add_argument("--every", type=int, default=3, help="evaluate every n-th frame")
    ap.add_argument("--speed-frames", type=int, default=10)
    ap.add_argument("--sam-frames", type=int, default=2)
    ap.add_argument("--device", default="cpu", help="device of the sam timing (cpu, cuda)")
    ap.add_argument("--no-sam", action="store_true")
    ap.add_argument("--no-quality", action="store_true")
    args = ap.parse_args()
    cfg = RefineConfig()
    seeds = [int(s) for s in args.seeds.split(",")]
    if importlib.util.find_spec("uda_ros.sim.generate") is None:
        raise SystemExit("bench_refine: uda_ros.sim.generate is not available")
    scans = load_frames(seeds, args.frames, (320, 240))
    pool = [f for fr in scans.values() for f in fr]
    speed = pool[:: max(1, len(pool) // args.speed_frames)][: args.speed_frames]
    print(f"RefineConfig: {cfg}")
    bench_geometric_speed(speed, cfg)
    if not args.no_sam:
        bench_sam_speed(speed[: args.sam_frames], cfg, args.device)
    if not args.no_quality:
        bench_quality(scans, cfg, args.every)


if __name__ == "__main__":
    main()

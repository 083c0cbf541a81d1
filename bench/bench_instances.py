"""3D instance layer cost and memory per keyframe, beside the semantic TSDF's.

    .venv/bin/python bench/bench_instances.py [--frames 300] [--voxel-size 0.05] [--split 0.3]

Input: the synthetic box room of test/mapping_scenes.py at 320x240 (ray-cast depth, NYU40 labels and
the box each pixel sees). Every frame is integrated into the semantic TSDF (timed), Y^MC and its depth
are rendered at its pose, and the frame's masks are lifted into the instance layer through that depth
(timed): one mask per box in view, with --split of the frames cutting every box into a left and a
right mask (so matching and merging do work). After the last frame: the class vote (once), Y^IR3D by
painting each keyframe's masks and by rendering per voxel. Printed: wall milliseconds per call
(median, mean, p95), block counts and allocated memory of both layers, instances against boxes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

from uda_ros.mapping.config import MapConfig
from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer, mask_image
from uda_ros.mapping.label_renderer import LabelRenderer
from uda_ros.mapping.semantic_tsdf import SemanticTSDF


def masks_of(box: np.ndarray, split: bool) -> np.ndarray:
    """Mask image with one mask per box in view (two, left and right of the box's middle column, if split)."""
    masks = []
    for b in np.unique(box[box >= 0]):
        own = box == b
        if split:
            cols = np.nonzero(own.any(0))[0]
            middle = (cols.min() + cols.max()) // 2
            left = np.arange(box.shape[1]) <= middle
            masks += [own & left, own & ~left]
        else:
            masks.append(own)
    return mask_image(np.stack([m for m in masks if m.any()]))


def summary(ms: list[float]) -> str:
    a = np.asarray(ms)
    return f"median {np.median(a):6.1f}  mean {a.mean():6.1f}  p95 {np.percentile(a, 95):6.1f} ms  (n={a.size})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--voxel-size", type=float, default=0.05)
    ap.add_argument("--split", type=float, default=0.3, help="share of frames whose boxes are each cut in two masks")
    args = ap.parse_args()
    from mapping_scenes import DEFAULT_INTRINSICS, SyntheticRoom

    room = SyntheticRoom()
    k = DEFAULT_INTRINSICS
    tsdf = SemanticTSDF(MapConfig(voxel_size=args.voxel_size))
    layer = InstanceLayer(InstanceConfig(voxel_size=args.voxel_size))
    renderer = LabelRenderer(tsdf)
    rng = np.random.default_rng(0)
    integrate_ms, lift_ms, render_ms, kept = [], [], [], []
    poses = room.trajectory(args.frames)
    for pose in poses:
        depth, box = room.render_boxes(k, pose)
        labels = room.render(k, pose)[1]
        t0 = time.perf_counter()
        tsdf.integrate(depth, k, pose, labels)
        integrate_ms.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        rendered = renderer.render(k, pose)
        render_ms.append((time.perf_counter() - t0) * 1e3)
        masks = masks_of(box, rng.random() < args.split)
        t0 = time.perf_counter()
        ids = layer.lift(masks, rendered.depth, k, pose)
        lift_ms.append((time.perf_counter() - t0) * 1e3)
        kept.append((masks, ids, pose))
    t0 = time.perf_counter()
    classes = layer.instance_classes(tsdf)
    vote_ms = (time.perf_counter() - t0) * 1e3
    paint_ms, voxel_ms = [], []
    for masks, ids, pose in kept[:: max(1, len(kept) // 50)]:
        rendered = renderer.render(k, pose)
        t0 = time.perf_counter()
        layer.paint(masks, ids, classes, rendered.labels)
        paint_ms.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        layer.render(rendered.depth, k, pose, classes, rendered.labels)
        voxel_ms.append((time.perf_counter() - t0) * 1e3)
    voxels = layer.instance_voxels()
    large = sum(v >= 50 for v in voxels.values())
    print(f"bench_instances: synthetic room, {args.frames} frames at {k.width}x{k.height}, voxel {args.voxel_size:g} m, "
          f"{args.split:.0%} of frames split, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"semantic TSDF integrate   {summary(integrate_ms)}")
    print(f"Y^MC render (its depth)   {summary(render_ms)}")
    print(f"instance layer lift       {summary(lift_ms)}")
    print(f"class vote (once)         {vote_ms:6.1f} ms for {len(voxels)} instances")
    print(f"Y^IR3D paint (keyframe)   {summary(paint_ms)}")
    print(f"Y^IR3D render (per voxel) {summary(voxel_ms)}")
    print(f"memory: semantic TSDF {tsdf.num_blocks} blocks, {tsdf.memory_bytes / 2**20:.1f} MB allocated "
          f"({tsdf.bytes_per_block} B a block); instance layer {layer.num_blocks} blocks, "
          f"{layer.memory_bytes / 2**20:.2f} MB allocated ({layer.bytes_per_block} B a block)")
    print(f"instances: {len(voxels)} holding voxels, {large} with >= 50 voxels; the room has {len(room.boxes)} boxes")
    return 0


if __name__ == "__main__":
    sys.exit(main())

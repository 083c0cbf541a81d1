"""uda-ros info: what a contract bag holds (frames, poses, depth coverage, classes)."""

from __future__ import annotations

import argparse
from pathlib import Path

from uda_ros.constants import NUM_CLASSES, NYU40_NAMES
from uda_ros.io.bag_reader import BagReader

HELP = "summarise a contract bag: frames, poses, depth coverage and the NYU40 classes it shows"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", type=Path, help="rosbag2 directory or .mcap file")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    reader = BagReader(args.bag)
    n = posed = 0
    depth_valid = 0.0
    class_pixels = np.zeros(NUM_CLASSES, dtype=np.int64)
    instances: set[int] = set()
    size = None
    for frame in tqdm(reader, total=len(reader), desc="reading", unit="frame"):
        n += 1
        posed += frame.pose is not None
        depth_valid += float((frame.depth > 0).mean())
        size = (frame.intrinsics.width, frame.intrinsics.height)
        if frame.semantic_gt is not None:
            class_pixels += np.bincount(frame.semantic_gt.ravel(), minlength=NUM_CLASSES)[:NUM_CLASSES]
        if frame.instance_gt is not None:
            instances.update(int(i) for i in np.unique(frame.instance_gt) if i)
    print(f"bag: {args.bag}")
    print(f"frames: {n} ({size[0]}x{size[1]})" if size else "frames: 0")
    print(f"frames with a valid pose: {posed}")
    if n:
        print(f"depth coverage: {100.0 * depth_valid / n:.1f}% of pixels")
    labelled = class_pixels[1:].sum()
    if labelled:
        print(f"ground truth: {int((class_pixels[1:] > 0).sum())} NYU40 classes, {len(instances)} instances")
        for c in np.argsort(-class_pixels[1:]) + 1:
            if class_pixels[c]:
                print(f"  {c:2d} {NYU40_NAMES[c]:<16s} {100.0 * class_pixels[c] / labelled:5.1f}%")
    else:
        print("ground truth: none")
    return 0

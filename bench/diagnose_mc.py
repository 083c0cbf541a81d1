#!/usr/bin/env python3
"""Where Y^MC gains or loses against Y* on one walk: per room, per class, and whether the map's ray
hits the surface the camera saw.

    .venv/bin/python bench/diagnose_mc.py BAG [--voxel-size 0.05] [--label-band VOXELS] [--vote-weight frame]
                                             [--every 1]

Runs the offline pipeline's first two stages (Y* from the default model fused into the semantic TSDF,
Y^MC rendered at every pose, as `uda-ros adapt`) and prints, for the frames of each room of a
simulated building (sim.json "rooms"; one row for a single room): the mIoU of Y* and Y^MC, the
share of pixels Y^MC fixes and breaks against Y*, and how the rendered depth of the map hits agrees
with the frame's own depth (a hit more than 3 voxels in front of it, or behind it, is another
surface than the one the camera saw: a label from the wrong surface). Then how often Y* and Y^MC
are right by the distance the camera saw a pixel at (are close views worse, and does the map mend
them), the classes with the largest loss, and what Y* and Y^MC call the pixels of the classes lost.
A development tool: run it on development bags only (uda_ros/sim/seeds.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uda_ros.constants import NYU40_ID, NYU40_NAMES  # noqa: E402
from uda_ros.errors import InputError  # noqa: E402
from uda_ros.eval.metrics import ConfusionMatrix  # noqa: E402
from uda_ros.io.bag_reader import BagReader  # noqa: E402
from uda_ros.io.sim_rooms import room_of_frames  # noqa: E402
from uda_ros.mapping.config import VOTE_WEIGHTS, MapConfig  # noqa: E402
from uda_ros.mapping.label_renderer import LabelRenderer  # noqa: E402
from uda_ros.mapping.semantic_tsdf import SemanticTSDF, valid_pose  # noqa: E402
from uda_ros.models.checkpoint import load_default_model  # noqa: E402
from uda_ros.models.predictor import Predictor  # noqa: E402


#: Depth bins (metres) of the per-distance accuracy table.
DEPTH_BINS = (0.0, 0.75, 1.5, 2.5, 4.0, np.inf)


class _Tally:
    def __init__(self) -> None:
        self.pt, self.mc = ConfusionMatrix(), ConfusionMatrix()
        self.fixed = self.broken = self.scored = 0
        self.front = self.behind = self.hits = 0
        self.class_seen = np.zeros((3, len(NYU40_NAMES)), np.int64)  # per gt class: pixels, with depth, with a map hit
        # per depth bin and gt class: pixels, Y* right, Y^MC right, frames that see the class in the bin
        self.class_depth = np.zeros((len(DEPTH_BINS) - 1, len(NYU40_NAMES), 4), np.int64)

    def add(self, y_star: np.ndarray, y_mc: np.ndarray, gt: np.ndarray, hit_depth: np.ndarray, depth: np.ndarray,
            hit: np.ndarray, tolerance: float) -> None:
        self.pt.update(y_star, gt)
        self.mc.update(y_mc, gt)
        valid = gt > 0
        self.scored += int(valid.sum())
        self.fixed += int((valid & (y_mc == gt) & (y_star != gt)).sum())
        self.broken += int((valid & (y_mc != gt) & (y_star == gt)).sum())
        both = (hit_depth > 0) & (depth > 0)
        self.hits += int(both.sum())
        self.front += int((both & (hit_depth < depth - tolerance)).sum())
        self.behind += int((both & (hit_depth > depth + tolerance)).sum())
        sensed = valid & (depth > 0)
        for row, mask in enumerate((valid, sensed, valid & hit)):
            self.class_seen[row] += np.bincount(gt[mask], minlength=len(NYU40_NAMES))
        bins = np.digitize(depth, DEPTH_BINS) - 1
        for b in range(len(DEPTH_BINS) - 1):
            at = sensed & (bins == b)
            pixels = np.bincount(gt[at], minlength=len(NYU40_NAMES))
            self.class_depth[b, :, 0] += pixels
            self.class_depth[b, :, 1] += np.bincount(gt[at & (y_star == gt)], minlength=len(NYU40_NAMES))
            self.class_depth[b, :, 2] += np.bincount(gt[at & (y_mc == gt)], minlength=len(NYU40_NAMES))
            self.class_depth[b, :, 3] += pixels > 0

    def row(self, name: str) -> str:
        pct = lambda n, d: 100.0 * n / max(d, 1)  # noqa: E731
        return (f"{name:>8} {self.pt.miou():7.2f} {self.mc.miou():7.2f} {self.mc.miou() - self.pt.miou():+7.2f} "
                f"{pct(self.fixed, self.scored):7.2f} {pct(self.broken, self.scored):7.2f} "
                f"{pct(self.front, self.hits):7.2f} {pct(self.behind, self.hits):7.2f}")


def labelled_as(cm: ConfusionMatrix, name: str) -> str:
    """How the pixels of ground-truth class `name` were labelled: the share right and the commonest other class."""
    row = cm.counts[NYU40_ID[name]].astype(np.float64)
    total = max(row.sum(), 1.0)
    right = row[NYU40_ID[name]] / total
    row[NYU40_ID[name]] = 0
    other = int(row.argmax())
    return f"{100 * right:5.1f}% right, most often {NYU40_NAMES[other]} ({100 * row[other] / total:.1f}%)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("--voxel-size", type=float, default=MapConfig.voxel_size)
    ap.add_argument("--label-band", type=float, default=0.0,
                    help="class votes only within this many voxels of the observed depth (0: the truncation band)")
    ap.add_argument("--vote-weight", choices=VOTE_WEIGHTS, default=MapConfig.vote_weight,
                    help="how much a frame's class vote for a voxel counts (MapConfig.vote_weight)")
    ap.add_argument("--every", type=int, default=1, help="score every n-th frame (all are mapped)")
    args = ap.parse_args(argv)
    try:
        reader = BagReader(args.bag)
        try:
            rooms = room_of_frames(args.bag)
        except InputError:
            rooms = []
    except InputError as exc:
        print(f"diagnose_mc: {exc}", file=sys.stderr)
        return 2
    model, _ = load_default_model()
    predictor = Predictor(model)
    tsdf = SemanticTSDF(MapConfig(voxel_size=args.voxel_size, label_band_voxels=args.label_band,
                                vote_weight=args.vote_weight))
    y_stars = []
    for frame in tqdm(reader, total=len(reader), desc="segment+integrate"):
        y_stars.append(predictor.predict(frame.rgb))
        tsdf.integrate_frame(frame, y_stars[-1])
    renderer = LabelRenderer(tsdf)
    tolerance = 3 * args.voxel_size
    tallies: dict[str, _Tally] = {}
    total = _Tally()
    for i, frame in enumerate(tqdm(reader, total=len(reader), desc="render")):
        if i % args.every or frame.semantic_gt is None or not valid_pose(frame.pose):
            continue
        rendered = renderer.render(frame.intrinsics, frame.pose)
        name = f"room {rooms[i]}" if i < len(rooms) else "all"
        for tally in (tallies.setdefault(name, _Tally()), total):
            tally.add(y_stars[i], rendered.labels, frame.semantic_gt, rendered.depth, frame.depth, rendered.hit,
                      tolerance)
    print(f"\n{args.bag}: {len(reader)} frames, voxel {args.voxel_size:g} m, votes by {args.vote_weight}, "
          f"scored every {args.every}")
    print(f"{'frames':>8} {'Y*':>7} {'Y^MC':>7} {'diff':>7} {'fixed%':>7} {'broke%':>7} {'front%':>7} {'behind%':>7}")
    for name, tally in tallies.items():
        print(tally.row(name))
    if len(tallies) > 1:
        print(total.row("all"))
    print("\npixel accuracy by the depth the camera saw (% of scored pixels in the bin):")
    print(f"{'depth m':>10} {'pixels%':>8} {'Y*':>7} {'Y^MC':>7}")
    by_depth = total.class_depth[..., :3].sum(1)  # per bin: scored, Y* right, Y^MC right (every class)
    for b, (n, right_pt, right_mc) in enumerate(by_depth):
        lo, hi = DEPTH_BINS[b], DEPTH_BINS[b + 1]
        print(f"{lo:4.2f}-{hi:<5.2f} {100.0 * n / max(by_depth[:, 0].sum(), 1):8.1f} "
              f"{100.0 * right_pt / max(n, 1):7.1f} {100.0 * right_mc / max(n, 1):7.1f}")
    pt, mc = total.pt.per_class(), total.mc.per_class()
    losses = sorted((mc.get(c, 0.0) - pt.get(c, 0.0), c) for c in set(pt) | set(mc))
    print("\nlargest per-class changes (IoU %, Y* -> Y^MC):")
    for delta, c in losses[:8] + losses[-4:]:
        print(f"  {c:>16} {pt.get(c, 0.0):6.1f} -> {mc.get(c, 0.0):6.1f} ({delta:+.1f})")
    print("\npixels of the classes lost most, as Y* and Y^MC label them:")
    for _, c in losses[:4]:
        _, with_depth, with_hit = total.class_seen[:, NYU40_ID[c]] / max(total.class_seen[0, NYU40_ID[c]], 1)
        print(f"  {c:>16}  Y*: {labelled_as(total.pt, c)}; Y^MC: {labelled_as(total.mc, c)}; "
              f"{100 * with_depth:.0f}% with depth, {100 * with_hit:.0f}% with a map hit")
    # With --vote-weight frame the map gets one vote per view and voxel, so a class Y* gets right mostly from
    # near (where it fills many pixels but few views) can lose to the far views: pixels/frame against frames
    # per bin shows it.
    print("\nthe classes lost most by the depth the camera saw: pixels %, frames, pixels a frame, Y* right %, Y^MC right %:")
    for _, c in losses[:4]:
        cd = total.class_depth[:, NYU40_ID[c]]
        cells = [f"{DEPTH_BINS[b]:.2f}-{DEPTH_BINS[b + 1]:.2f}: {100 * n / max(cd[:, 0].sum(), 1):4.1f}% "
                 f"{f:4d}f {n / max(f, 1):6.0f}px {100 * r_pt / max(n, 1):5.1f} {100 * r_mc / max(n, 1):5.1f}"
                 for b, (n, r_pt, r_mc, f) in enumerate(cd) if n]
        print(f"  {c:>16}  " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())

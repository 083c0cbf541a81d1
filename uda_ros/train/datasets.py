"""In-memory labelled image sets for training, built from arrays, contract bags or simulated scenes."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Sequence

import cv2
import numpy as np
from torch.utils.data import Dataset

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.io.bag_reader import BagReader
from uda_ros.sim.config import SimConfig
from uda_ros.train.transforms import eval_transform


class LabeledImages(Dataset):
    """(RGB uint8 (H, W, 3), NYU40 uint8 (H, W)) pairs held in memory; item i = transform(image, label).

    Label 0 is "unlabeled" and ignored by the loss, so pseudo-labels may leave pixels undecided.
    """

    def __init__(self, images: Sequence[np.ndarray], labels: Sequence[np.ndarray], transform: Callable | None = None):
        if len(images) != len(labels):
            raise ValueError(f"{len(images)} images but {len(labels)} label images")
        for i, (img, lbl) in enumerate(zip(images, labels, strict=True)):
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValueError(f"image {i}: expected uint8 (H, W, 3), got {img.dtype} {img.shape}")
            if lbl.shape != img.shape[:2] or lbl.dtype != np.uint8:
                raise ValueError(f"labels {i}: expected uint8 {img.shape[:2]}, got {lbl.dtype} {lbl.shape}")
        self.images = list(images)
        self.labels = list(labels)
        self.transform = transform if transform is not None else eval_transform()

    @classmethod
    def from_frames(
        cls,
        frames: Iterable[Frame],
        transform: Callable | None = None,
        *,
        size: tuple[int, int] | None = None,
        source: str = "frames",
    ) -> "LabeledImages":
        """The frames with semantic ground truth (e.g. bag_frames(path) or sim_frames(...)) as a data set."""
        return cls(*labeled_arrays(frames, size=size, source=source), transform)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int):
        return self.transform(self.images[i], self.labels[i])


def resize_pair(rgb: np.ndarray, label: np.ndarray, size: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """Resample to (width, height): area-averaged colour, nearest labels (ids must not blend)."""
    if size is None or (rgb.shape[1], rgb.shape[0]) == tuple(size):
        return rgb, label
    shrink = size[0] < rgb.shape[1]
    rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return rgb, cv2.resize(label, size, interpolation=cv2.INTER_NEAREST)


def labeled_arrays(
    frames: Iterable[Frame], *, size: tuple[int, int] | None = None, source: str = "frames"
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(images, ground-truth labels) of the frames that carry semantic ground truth."""
    images, labels = [], []
    for frame in frames:
        if frame.semantic_gt is None:
            continue
        rgb, label = resize_pair(frame.rgb, frame.semantic_gt, size)
        images.append(np.ascontiguousarray(rgb))
        labels.append(np.ascontiguousarray(label, dtype=np.uint8))
    if not images:
        raise InputError(f"{source}: no frames with semantic ground truth (/camera/semantic/ground_truth)")
    return images, labels


def bag_frames(path: str | os.PathLike, *, every: int = 1) -> Iterator[Frame]:
    """Every `every`-th frame of a contract bag."""
    for i, frame in enumerate(BagReader(path)):
        if i % every == 0:
            yield frame


def sim_frames(
    seeds: Iterable[int],
    frames_per_scene: int,
    *,
    domain: str = "source",
    sequences: int = 1,
    period_s: float | None = None,
) -> Iterator[Frame]:
    """Frames of simulated rooms: `sequences` trajectories of `frames_per_scene` frames per seed.

    period_s spaces the frames in time along the same scanning path (default: the sim's 0.1 s);
    a longer period gives fewer near-duplicate frames per image budget and covers more of the room.
    """
    from uda_ros.sim.generate import iter_frames  # here: open3d, for training on simulated rooms only

    timing = {} if period_s is None else {"frame_period_s": period_s}
    for seed in seeds:
        for sequence in range(sequences):
            cfg = SimConfig(domain=domain, seed=seed, frames=frames_per_scene, sequence=sequence, **timing)
            yield from iter_frames(cfg)

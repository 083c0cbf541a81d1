"""Source-domain rehearsal: labelled frames of the rooms the source model was trained on, mixed into
every round's fine-tuning.

The replay memory of continual rounds holds target keyframes only, labelled by the model itself, so it
keeps the rooms seen but not the source domain: round after round of self-training pulls the model
away from what its source data taught it (docs/results/building). A few frames of that data, with
their true labels, trained on in every round hold it there (rehearsal, as in continual learning); a
robot carries them as a small bag beside its checkpoint.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.io.bag_reader import BagReader
from uda_ros.train.datasets import labeled_arrays


def rehearsal_frames(bags: Sequence[str | Path], count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """count (rgb, ground truth) pairs spread evenly over the frames of the bags, in bag order (every
    frame when they hold fewer); frames without ground truth are not picked."""
    if count <= 0:
        return []
    if not bags:
        raise InputError(f"source replay of {count} frames needs labelled source-domain bags, none given")
    readers = [BagReader(b) for b in bags]
    for bag, reader in zip(bags, readers, strict=True):
        if not reader.has_semantic_gt:
            raise InputError(f"{bag}: no ground truth (/camera/semantic/ground_truth) to rehearse with")
    lengths = [len(r.stamps()) for r in readers]
    total = sum(lengths)
    picks = set(np.linspace(0, total - 1, min(count, total)).round().astype(int).tolist()) if total else set()
    images, labels = labeled_arrays(_picked(readers, lengths, picks), source=", ".join(map(str, bags)))
    return list(zip(images, labels, strict=True))


def _picked(readers, lengths: Sequence[int], picks: set[int]) -> Iterator[Frame]:
    """The frames at the indices `picks` of the readers' frames taken one after another."""
    offset = 0
    for reader, length in zip(readers, lengths, strict=True):
        if any(offset <= i < offset + length for i in picks):
            yield from (f for i, f in enumerate(reader, start=offset) if i in picks)
        offset += length

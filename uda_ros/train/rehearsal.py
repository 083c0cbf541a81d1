"""Source-domain rehearsal: labelled frames of the rooms the source model was trained on, mixed into
every round's fine-tuning.

The replay memory of continual rounds holds target keyframes only, labelled by the model itself, so it
keeps the rooms seen but not the source domain: round after round of self-training pulls the model
away from what its source data taught it (docs/results/building). A few frames of that data, with
their true labels, trained on in every round hold it there (rehearsal, as in continual learning); a
robot carries them as a small bag beside its checkpoint.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError


def rehearsal_frames(bags: Sequence[str | Path], count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """count (rgb, ground truth) pairs spread evenly over the frames of the bags, in bag order (every
    frame when they hold fewer); frames without ground truth are not picked."""
    from uda_ros.io.bag_reader import BagReader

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
    pairs, offset = [], 0
    for reader, length in zip(readers, lengths, strict=True):
        wanted = {i - offset for i in picks if offset <= i < offset + length}
        if wanted:
            pairs += [(f.rgb, f.semantic_gt) for i, f in enumerate(reader) if i in wanted and f.semantic_gt is not None]
        offset += length
    if not pairs:
        raise InputError(f"{', '.join(map(str, bags))}: no frame with ground truth to rehearse with")
    return pairs

"""The seed sets of the experiments, and how a seed becomes independent random streams.

A seed is one room; its type is ``ROOM_TYPES[seed % 5]`` (bedroom, living_room, kitchen, bathroom,
office), so every run of 5 consecutive seeds covers every room type once.

* ``SOURCE_TRAIN_SEEDS`` (0..23, domain "source"): the rooms the source model is pre-trained on
  (about 5 rooms of each type; both sequences of each room may be used).
* ``SOURCE_EVAL_SEEDS`` (50..54, domain "source"): held-out source rooms, to measure the source model
  in its own domain (the upper reference of the domain gap).
* ``TARGET_EVAL_SEEDS`` (100..104, domain "target"): the target rooms adaptation is run and measured on
  (cross-sequence protocol: adapt on sequence 0, test on sequence 1 of the same room).
* ``TARGET_DEV_SEEDS`` (110..124, domain "target"): development rooms, see its docstring.

The sets are disjoint, so no room of the evaluation is seen in pre-training in any style.
"""

from __future__ import annotations

import numpy as np

SOURCE_TRAIN_SEEDS: tuple[int, ...] = tuple(range(24))
SOURCE_EVAL_SEEDS: tuple[int, ...] = tuple(range(50, 55))
TARGET_EVAL_SEEDS: tuple[int, ...] = tuple(range(100, 105))
TARGET_DEV_SEEDS: tuple[int, ...] = tuple(range(110, 125))
"""Target rooms for every design choice (tuning, defaults), disjoint from the evaluation rooms and the
pre-training rooms; session 4's geometric-segmenter tuning used 110, 111, 112, 116, 117, 121, 122 of them."""

# Stream tags: each kind of randomness draws from its own stream, so e.g. changing the frame count
# or the trajectory never changes the room, and sensor noise of frame i never depends on frame i-1.
STREAM_LAYOUT = 1
STREAM_APPEARANCE = 2
STREAM_LIGHTING = 3
STREAM_TRAJECTORY = 4
STREAM_POSE_CORRUPTION = 5
STREAM_SENSOR = 6


def stream_rng(*keys: int) -> np.random.Generator:
    """A generator determined only by the integer keys (e.g. seed, domain, stream tag, frame index)."""
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in keys]))

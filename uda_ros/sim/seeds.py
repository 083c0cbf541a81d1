"""The seed sets of the experiments, and how a seed becomes independent random streams.

A seed is one room; its type is ``ROOM_TYPES[seed % 5]`` (bedroom, living_room, kitchen, bathroom,
office), so every run of 5 consecutive seeds covers every room type once.

* ``SOURCE_TRAIN_SEEDS`` (0..23, domain "source"): the rooms the source model is pre-trained on
  (about 5 rooms of each type; both sequences of each room may be used).
* ``SOURCE_EVAL_SEEDS`` (50..54, domain "source"): held-out source rooms, to measure the source model
  in its own domain (the upper reference of the domain gap).
* ``TARGET_EVAL_SEEDS`` (100..109, domain "target"): the ten held-out target rooms adaptation is measured
  on, as the paper has ten environments (cross-sequence protocol: adapt on sequence 0, test on
  sequence 1 of the same room). Never used to choose anything.
* ``TARGET_DEV_SEEDS`` (110..124, domain "target"): development rooms for every design choice (tuning,
  defaults); the geometric segmenter was tuned on 110, 111, 112, 116, 117, 121 and 122.
  Choices the paper fixes in the source domain (e.g. the refinement rule) use ``SOURCE_EVAL_SEEDS``.

The sets are disjoint, so no room of the evaluation is seen in pre-training or tuning in any style.
"""

from __future__ import annotations

import numpy as np

SOURCE_TRAIN_SEEDS: tuple[int, ...] = tuple(range(24))
SOURCE_EVAL_SEEDS: tuple[int, ...] = tuple(range(50, 55))
TARGET_EVAL_SEEDS: tuple[int, ...] = tuple(range(100, 110))
TARGET_DEV_SEEDS: tuple[int, ...] = tuple(range(110, 125))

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

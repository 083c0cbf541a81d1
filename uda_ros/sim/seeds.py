"""The seed sets of the experiments, and how a seed becomes independent random streams.

A seed is one room; its type is ``ROOM_TYPES[seed % 5]`` (bedroom, living_room, kitchen, bathroom,
office), so every run of 5 consecutive seeds covers every room type once.

* ``SOURCE_TRAIN_SEEDS`` (0..23, domain "source"): the rooms the source model is pre-trained on
  (about 5 rooms of each type; both sequences of each room may be used).
* ``SOURCE_EVAL_SEEDS`` (50..54, domain "source"): held-out source rooms, to measure the source model
  in its own domain (the upper reference of the domain gap).
* ``TARGET_EVAL_SEEDS`` (300..309, domain "target"): the ten evaluation rooms adaptation is measured on,
  as the paper has ten environments (cross-sequence protocol: adapt on sequence 0, test on sequence 1 of
  the same room). Declared before any run on them; only the published tables run them (`uda-ros
  tables`), and nothing is chosen on them.
* ``TARGET_DEV_SEEDS`` (110..124 and 100..109, domain "target"): development rooms for every design
  choice (tuning, defaults); the geometric segmenter was tuned on 110, 111, 112, 116, 117, 121 and 122.
  100..109 were the evaluation rooms of earlier tables; choices were made on them since, so they
  evaluate nothing now. Choices the paper fixes in the source domain (e.g. the refinement rule) use
  ``SOURCE_EVAL_SEEDS``.
* ``TARGET_GAP_SEEDS`` (100..109): the ten development rooms, two of each type, on which pre-training and
  bench/eval_domain_gap.py score the source model in the target domain.

A building seed N with K rooms (``uda-ros sim --rooms K``) is K rooms in a row: room k is the room of
seed ``building_room_seeds(N, K)[k] = N + k * ROOM_SEED_STRIDE``. So room 0 is the room of seed N
(a one-room building is that room), rooms have consecutive types, and rooms 1.. have seeds above
every single-room set.

* ``BUILDING_EVAL_SEEDS`` (400..402, domain "target"): evaluation buildings for adaptation while
  mapping; walk 0 is the robot's, walk 1 the test frames. Declared before any run on them, as
  TARGET_EVAL_SEEDS.
* ``BUILDING_DEV_SEEDS`` (210..219 and 200..204, domain "target"): development buildings for every
  design choice of the building-scale runs (round interval, replay size, tuning); 200..204 were the
  evaluation buildings of earlier tables (200 was run at many code states).

The sets are disjoint, so no room of the evaluation is seen in pre-training or tuning in any style;
neither do buildings share a room with each other or with a single-room set.
"""

from __future__ import annotations

import numpy as np

SOURCE_TRAIN_SEEDS: tuple[int, ...] = tuple(range(24))
SOURCE_EVAL_SEEDS: tuple[int, ...] = tuple(range(50, 55))
TARGET_EVAL_SEEDS: tuple[int, ...] = tuple(range(300, 310))
# The first development sets first: what is picked by position (a test's building) stays what it was.
TARGET_DEV_SEEDS: tuple[int, ...] = tuple(range(110, 125)) + tuple(range(100, 110))
TARGET_GAP_SEEDS: tuple[int, ...] = tuple(range(100, 110))
BUILDING_EVAL_SEEDS: tuple[int, ...] = tuple(range(400, 403))
BUILDING_DEV_SEEDS: tuple[int, ...] = tuple(range(210, 220)) + tuple(range(200, 205))
#: Fine-tuning seeds of the published tables (`uda-ros tables`): one run per room and training seed.
TRAINING_SEEDS: tuple[int, ...] = (0, 1, 2)

# Not a multiple of 5, so that room k + 1 has the next room type; larger than any building seed, so
# that no two (building, room) pairs share a seed.
ROOM_SEED_STRIDE = 100_001

# Stream tags: each kind of randomness draws from its own stream, so e.g. changing the frame count
# or the trajectory never changes the room, and sensor noise of frame i never depends on frame i-1.
STREAM_LAYOUT = 1
STREAM_APPEARANCE = 2
STREAM_LIGHTING = 3
STREAM_TRAJECTORY = 4
STREAM_POSE_CORRUPTION = 5
STREAM_SENSOR = 6
STREAM_BUILDING = 7


def stream_rng(*keys: int) -> np.random.Generator:
    """A generator determined only by the integer keys (e.g. seed, domain, stream tag, frame index)."""
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in keys]))


def building_room_seeds(seed: int, rooms: int) -> list[int]:
    """The room seeds of building `seed`, in walking order (module doc)."""
    return [seed + k * ROOM_SEED_STRIDE for k in range(rooms)]

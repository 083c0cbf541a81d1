"""Source-domain rehearsal frames: picked evenly over labelled bags, with one-line errors for what cannot be used."""

from __future__ import annotations

import numpy as np
import pytest
from graph_helpers import small_sim_bag

from uda_ros.errors import InputError
from uda_ros.io.bag_reader import BagReader
from uda_ros.train.rehearsal import rehearsal_frames


@pytest.fixture(scope="module")
def two_rooms(tmp_path_factory):
    return [small_sim_bag(tmp_path_factory, 3, 6), small_sim_bag(tmp_path_factory, 4, 4)]


def test_frames_are_spread_evenly_over_the_bags(two_rooms):
    frames = [f for bag in two_rooms for f in BagReader(bag)]
    picked = rehearsal_frames(two_rooms, 4)
    assert len(picked) == 4
    # Of the 10 frames, 0, 3, 6 and 9: two from each room, the first and the last frame included.
    for (rgb, gt), i in zip(picked, (0, 3, 6, 9), strict=True):
        assert np.array_equal(rgb, frames[i].rgb) and np.array_equal(gt, frames[i].semantic_gt)
    assert len(rehearsal_frames(two_rooms, 50)) == 10  # every frame when there are fewer
    assert rehearsal_frames([], 0) == [] and rehearsal_frames(two_rooms, 0) == []


def test_unusable_input_is_one_line(two_rooms, tmp_path):
    with pytest.raises(InputError, match="needs labelled source-domain bags, none given"):
        rehearsal_frames([], 5)
    with pytest.raises(InputError, match="no such bag"):
        rehearsal_frames([*two_rooms, tmp_path / "missing"], 5)

"""One round's 3D instance layer in the node graph: the render node's side of Y^IR3D.

The render node renders Y^MC of a round's keyframes (keeping each one's depth and Y^MC here); the refine
node answers with the informed prompts' masks of each keyframe (a uint16 mask image, instance_layer.mask_image)
on TOPIC_REFINED_MASKS. Each mask image is lifted into the round's layer through the rendered depth and the
keyframe's pose as it arrives (the refine node works through the keyframes in the round's order, as
`uda-ros adapt` lifts its frames in order). Once every keyframe's masks are in, each keyframe's masks are
painted with their instances' classes (the map's votes over each instance's voxels) over its Y^MC: Y^IR3D,
as `uda-ros adapt` makes it. A round's layer holds that round's keyframes, as an adapt run's holds its frames.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.mapping.instance_layer import InstanceConfig, InstanceLayer, InstanceMemoryError
from uda_ros.mapping.semantic_tsdf import SemanticTSDF


@dataclass(frozen=True)
class _View:
    camera: CameraIntrinsics
    pose: np.ndarray | None
    depth: np.ndarray  # float16 metres: a round's depths in half the memory, far finer than a voxel
    y_mc: np.ndarray


@dataclass(frozen=True)
class Painted:
    """Y^IR3D of one keyframe and the pixels an instance painted (report.json coverage.ir_3d)."""

    stamp: int
    labels: np.ndarray
    hit: np.ndarray


class InstanceRound:
    """The round's keyframes (view), their masks as they come (lift), Y^IR3D once all are in (paint)."""

    def __init__(self, tsdf: SemanticTSDF, cfg: InstanceConfig | None = None) -> None:
        self.tsdf = tsdf
        self.layer = InstanceLayer(cfg or InstanceConfig(voxel_size=tsdf.cfg.voxel_size,
                                                         block_resolution=tsdf.cfg.block_resolution))
        self._views: dict[int, _View] = {}
        self._lifted: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # stamp -> (mask image, instance per mask)

    def view(self, stamp: int, camera: CameraIntrinsics, pose: np.ndarray | None, depth: np.ndarray,
             y_mc: np.ndarray) -> None:
        """A keyframe of the round, as rendered: its masks are expected."""
        self._views[stamp] = _View(camera, pose, np.asarray(depth, np.float16), np.asarray(y_mc, np.uint8))

    def expects(self, stamp: int) -> bool:
        return stamp in self._views and stamp not in self._lifted

    def lift(self, stamp: int, masks: np.ndarray) -> None:
        """One keyframe's mask image into the layer; ValueError for a stamp not expected or a wrong size,
        InputError past the layer's memory budget (the layer unchanged either way: the keyframe keeps its Y^MC)."""
        if not self.expects(stamp):
            raise ValueError(f"masks at {stamp} ns: not a keyframe of this round, or lifted already")
        v = self._views[stamp]
        if masks.shape != v.y_mc.shape:
            raise ValueError(f"masks at {stamp} ns are {masks.shape}, the keyframe {v.y_mc.shape}")
        try:
            ids = self.layer.lift(masks, v.depth.astype(np.float32), v.camera, v.pose)
        except InstanceMemoryError as exc:
            raise InputError(f"masks at {stamp} ns: {exc}; the keyframe keeps its Y^MC") from None
        self._lifted[stamp] = (masks, ids)

    @property
    def waiting(self) -> int:
        """Keyframes whose masks have not come yet."""
        return len(self._views) - len(self._lifted)

    def paint(self) -> Iterator[Painted]:
        """Y^IR3D of every keyframe whose masks came, in the round's order; a keyframe without masks keeps its
        Y^MC (no instance painted it), so that the round is complete."""
        classes = self.layer.instance_classes(self.tsdf)
        for stamp, v in self._views.items():
            if stamp in self._lifted:
                labels, hit = self.layer.paint(*self._lifted[stamp], classes, v.y_mc)
            else:
                labels, hit = v.y_mc.copy(), np.zeros(v.y_mc.shape, bool)
            yield Painted(stamp, labels, hit)

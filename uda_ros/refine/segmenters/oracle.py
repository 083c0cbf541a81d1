"""Ground-truth instances as a promptable segmenter: how much better true instances would refine.

A point picks the instance holding it (instance id 0 = none gives an empty mask). A box with its
point picks the instance holding the point; when the point lies on no instance, the instance
with the most pixels inside the box.
"""

from __future__ import annotations

import numpy as np

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.refine.prompts import Prompts
from uda_ros.refine.segmenters.base import prompt_pixels


class OracleSegmenter:
    """Masks = ground-truth instances (16UC1 ids from /camera/instance/ground_truth)."""

    name = "oracle"

    def segment(
        self,
        rgb: np.ndarray,
        prompts: Prompts,
        *,
        depth: np.ndarray | None = None,
        intrinsics: CameraIntrinsics | None = None,
        instance_gt: np.ndarray | None = None,
    ) -> np.ndarray:
        if instance_gt is None:
            raise InputError("oracle segmenter: the bag has no instance ground truth (/camera/instance/ground_truth)")
        inst = np.asarray(instance_gt)
        h, w = inst.shape
        u, v = prompt_pixels(prompts, h, w)
        ids = inst[v, u].astype(np.int64)
        if prompts.boxes is not None:
            for i in np.flatnonzero(ids == 0):
                u0, v0, u1, v1 = np.clip(np.rint(prompts.boxes[i]).astype(np.int64), 0, [w - 1, h - 1, w - 1, h - 1])
                counts = np.bincount(inst[v0 : v1 + 1, u0 : u1 + 1].ravel().astype(np.int64))
                counts[0] = 0
                ids[i] = int(counts.argmax()) if counts.size > 1 and counts.max() > 0 else 0
        return (inst[None, :, :] == ids[:, None, None]) & (ids[:, None, None] > 0)

"""The promptable instance segmenter interface shared by every backend."""

from __future__ import annotations

import hashlib
from typing import Protocol, runtime_checkable

import numpy as np

from uda_ros.frames import CameraIntrinsics
from uda_ros.refine.prompts import Prompts


@runtime_checkable
class PromptableSegmenter(Protocol):
    """Turns N prompts on one image into N boolean masks.

    ``segment`` returns an (N, H, W) bool array, mask i answering prompt i (a point, or a box with
    its point). Backends use what they need of the frame: ``geometric`` the depth and intrinsics,
    ``oracle`` the instance ground truth, ``sam`` only the RGB.
    """

    name: str

    def segment(
        self,
        rgb: np.ndarray,
        prompts: Prompts,
        *,
        depth: np.ndarray | None = None,
        intrinsics: CameraIntrinsics | None = None,
        instance_gt: np.ndarray | None = None,
    ) -> np.ndarray: ...


def image_key(*arrays: np.ndarray | None) -> bytes:
    """Content hash of an image (and its companions), for caching per-image work across prompt sets."""
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(str((a.shape, a.dtype.str)).encode())
        h.update(a.data)
    return h.digest()


def prompt_pixels(prompts: Prompts, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer (u, v) pixel of each prompt point, rounded and clipped to the image."""
    u = np.clip(np.rint(prompts.points[:, 0]).astype(np.int64), 0, width - 1)
    v = np.clip(np.rint(prompts.points[:, 1]).astype(np.int64), 0, height - 1)
    return u, v

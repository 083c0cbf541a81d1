"""Promptable instance segmenters: ``geometric`` (default, no weights), ``sam`` (Ultralytics), ``oracle``."""

from __future__ import annotations

from uda_ros.errors import InputError
from uda_ros.refine.segmenters.base import PromptableSegmenter
from uda_ros.refine.segmenters.geometric import GeometricSegmenter
from uda_ros.refine.segmenters.oracle import OracleSegmenter

SEGMENTERS: tuple[str, ...] = ("geometric", "sam", "oracle")


def make_segmenter(name: str, **kw) -> PromptableSegmenter:
    """A segmenter by name. geometric: GeometricConfig fields; sam: checkpoint, device, chunk; oracle: none."""
    if name == "geometric":
        return GeometricSegmenter(**kw)
    if name == "oracle":
        return OracleSegmenter(**kw)
    if name == "sam":
        from uda_ros.refine.segmenters.sam import SamSegmenter  # here: SAM (torch, ultralytics) only when asked for

        return SamSegmenter(**kw)
    raise InputError(f"unknown segmenter {name!r}; choose one of {', '.join(SEGMENTERS)}")


__all__ = ["SEGMENTERS", "PromptableSegmenter", "make_segmenter"]

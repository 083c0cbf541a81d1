"""How sure the map is of each voxel's class, from the class votes the voxel holds (docs/MAPPING.md).

The rule is the vote margin: (first - second) / all of the voxel's class evidence, in 0..1. A voxel
whose every vote went to one class is 1, a tie between two classes 0. Under the log-likelihood rule
the evidence of a class is its (weighted) vote count times a constant, so the margin is a share of
votes whichever update rule made the map; halving a row (evidence cap) keeps it.
"""

from __future__ import annotations

import numpy as np

from uda_ros.mapping.semantic_tsdf import SemanticTSDF

#: Rows of evidence scored at a time: bounds the float32 temporary (40 channels x 4 bytes a row).
CHUNK_VOXELS = 1 << 18


def vote_margin(tsdf: SemanticTSDF, rows: np.ndarray | None = None) -> np.ndarray:
    """uint8 vote margin of the voxels at `rows` of the per-voxel arrays (default: every row): 0 = no evidence,
    else 1..255 = margin 0..1 (a voxel with evidence is never 0, so 0 always means "the map knows nothing")."""
    labels = tsdf.voxel_labels()
    rows = np.arange(labels.size) if rows is None else np.asarray(rows, np.int64)
    out = np.zeros(rows.shape, np.uint8)
    ev = tsdf.evidence()
    voxels = np.flatnonzero(labels[rows])
    for i in range(0, voxels.size, CHUNK_VOXELS):
        sel = voxels[i:i + CHUNK_VOXELS]
        votes = ev[rows[sel]].astype(np.float32)
        top2 = np.partition(votes, -2, axis=1)[:, -2:]
        total = np.maximum(votes.sum(1), np.float32(1e-12))
        margin = (top2[:, 1] - top2[:, 0]) / total
        out[sel] = np.clip(np.rint(margin * 255), 1, 255).astype(np.uint8)
    return out

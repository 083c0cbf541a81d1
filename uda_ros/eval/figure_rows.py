"""The arrays behind a run's label grids, kept beside its report so a table can regrid them across runs.

A plain .npz of uint8 arrays (loaded with allow_pickle=False): key "<group>:<row>:<panel>", e.g.
"adapted:0:IR_GI". Panel order within a row is kept by a per-group "<group>:panels" string array.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.io.atomic import atomic_path

Rows = list[dict[str, np.ndarray]]


def save_figure_rows(path: str | Path, groups: Mapping[str, Sequence[Mapping[str, np.ndarray]]]) -> Path:
    arrays: dict[str, np.ndarray] = {}
    for group, rows in groups.items():
        if not rows:
            continue
        arrays[f"{group}:panels"] = np.array(list(rows[0].keys()))
        for i, row in enumerate(rows):
            for panel, image in row.items():
                arrays[f"{group}:{i}:{panel}"] = np.asarray(image, dtype=np.uint8)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:  # a file object: np.savez would append .npz to the temporary name
            np.savez_compressed(f, **arrays)
    return Path(path)


def load_figure_rows(path: str | Path, group: str) -> Rows:
    """The rows of one group (empty when the file or the group is absent)."""
    path = Path(path)
    if not path.exists():
        return []
    try:
        with np.load(path, allow_pickle=False) as data:
            if f"{group}:panels" not in data:
                return []
            panels = [str(p) for p in data[f"{group}:panels"]]
            rows: Rows = []
            while f"{group}:{len(rows)}:{panels[0]}" in data:
                rows.append({p: data[f"{group}:{len(rows)}:{p}"] for p in panels})
            return rows
    except (ValueError, OSError, KeyError) as exc:
        raise InputError(f"{path}: not a readable figure_rows file ({exc})") from None

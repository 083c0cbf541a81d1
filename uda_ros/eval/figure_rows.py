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
    """The rows of one group (empty when the file or the group is absent); InputError for a damaged file."""
    path = Path(path)
    if not path.exists():
        return []
    if not path.is_file():
        raise InputError(f"{path}: is not a file (expected a figure_rows .npz)")
    try:
        with np.load(path, allow_pickle=False) as data:
            if f"{group}:panels" not in data:
                return []
            panels = [str(p) for p in data[f"{group}:panels"]]
            if not panels:
                raise ValueError(f"group {group} has no panels")
            rows: Rows = []
            while f"{group}:{len(rows)}:{panels[0]}" in data:
                rows.append({p: data[f"{group}:{len(rows)}:{p}"] for p in panels})
    except Exception as exc:  # noqa: BLE001 - a damaged zip raises BadZipFile, EOFError, zlib.error, ...
        raise InputError(f"{path}: not a readable figure_rows file ({type(exc).__name__}: {exc})") from None
    for i, row in enumerate(rows):
        shapes = set()
        for panel, image in row.items():
            ok = image.dtype == np.uint8 and (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3))
            if not ok or 0 in image.shape:
                raise InputError(f"{path}: {group}:{i}:{panel} is {image.dtype} {image.shape}, expected a uint8 image")
            shapes.add(image.shape[:2])
        if len(shapes) > 1:
            raise InputError(f"{path}: the panels of {group} row {i} differ in size ({sorted(shapes)})")
    return rows

"""One .npz file of named arrays and a JSON header, written atomically and read back with one-line errors: the
format of the map snapshot (mapping/semantic_tsdf.py) and of the instance layer file (mapping/instance_layer.py)."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uda_ros.errors import InputError
from uda_ros.io.atomic import atomic_path


def write_npz(path: str | Path, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> Path:
    """`arrays` and `meta` (as the uint8 array "meta", JSON) into one .npz at `path`, atomically."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    return path


def read_npz(path: str | Path, names: Sequence[str], what: str, check: Callable[[dict], None],
             invalid: str = "not a complete") -> tuple[dict, dict[str, np.ndarray]]:
    """(meta, the arrays `names`) of a file write_npz wrote, no pickle; check(meta) raises ValueError for a foreign
    file. InputError (one line): "PATH: WHAT not found", or "PATH: INVALID WHAT (why)" for a truncated or foreign one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(bytes(data["meta"]).decode())
            if not isinstance(meta, dict):
                raise ValueError("its header is not a JSON object")
            check(meta)
            return meta, {name: data[name] for name in names}
    except FileNotFoundError:
        raise InputError(f"{path}: {what} not found") from None
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as e:
        raise InputError(f"{path}: {invalid} {what} ({type(e).__name__}: {e})") from None

"""Write-then-rename helpers, so an interrupted run never leaves output that looks complete."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike, *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary sibling path (file or directory) that becomes `final` on success.

    The temporary path does not exist yet: the caller creates a file or a directory there.
    On an exception it is removed and `final` is left untouched.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".partial", dir=final.parent))
    tmp = tmp_dir / final.name
    try:
        yield tmp
        if not tmp.exists():
            raise RuntimeError(f"{final}: nothing was written")
        if final.exists():
            if not overwrite:
                raise FileExistsError(f"{final}: already exists")
            if final.is_dir() and not final.is_symlink():
                # Rename the old output aside first so the swap itself stays one rename.
                old = tmp_dir / (final.name + ".old")
                os.replace(final, old)
            else:
                os.replace(tmp, final)
                return
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)

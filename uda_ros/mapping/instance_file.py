"""The render node's instance layer file as the mapper reads it, to colour its mesh by 3D instance.

The render node rewrites the file (atomically) after every adaptation round. poll() stats it and loads it
again only when it changed; until the first round there is no file, and a file that does not load is reported
once. Either way there is no layer, and the mesh is coloured by class.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from uda_ros.errors import InputError
from uda_ros.mapping.instance_layer import InstanceLayer

_UNSEEN = ("not polled yet",)


class InstanceFile:
    """The latest good instance layer at `path`; `info` and `warn` take one line each."""

    def __init__(self, path: Path, info: Callable[[str], None], warn: Callable[[str], None]) -> None:
        self.path, self._info, self._warn = Path(path), info, warn
        self.layer: InstanceLayer | None = None
        self._version: tuple = _UNSEEN

    def poll(self) -> InstanceLayer | None:
        """The layer in the file (None: no file yet or a bad one), loaded again only when the file changed."""
        try:
            st = self.path.stat()
            version: tuple = (st.st_ino, st.st_mtime_ns, st.st_size)  # a rename over the file changes the inode
        except FileNotFoundError:
            version = ()
        if version == self._version:
            return self.layer
        self._version, self.layer = version, None
        if not version:
            self._info(f"{self.path}: no instance layer yet (no adaptation round); mesh coloured by class")
            return None
        try:
            self.layer = InstanceLayer.load(self.path)
        except InputError as exc:
            self._warn(f"{exc}; mesh coloured by class")
        return self.layer

"""A file over DDS in chunks, without ROS: the trainer's checkpoint to a segmentation node on another host.

The file is cut into chunks of `chunk_size` bytes (the last one shorter). Every chunk carries the
whole header (ChunkHeader: the file's path on the sender, its size and SHA-256, the chunk size, the
chunk's index), so a receiver can start at any chunk, take them in any order, and needs no second
topic whose message might arrive before or after them. Assembler collects the chunks of the newest
transfer in memory and hands over the bytes only once every chunk is there and the SHA-256
matches: a transfer cut halfway never completes (expire() drops it after a quiet timeout), a
corrupt one is dropped when its hash does not match, and neither ever reaches the disk. save()
writes verified bytes with write-then-rename.
"""

from __future__ import annotations

import hashlib
import json
import re
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from uda_ros.graph.rounds import json_object
from uda_ros.io.atomic import atomic_path

_SHA256 = re.compile(r"[0-9a-f]{64}")


def file_sha256(path: str | Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


@dataclass(frozen=True)
class ChunkHeader:
    """What every chunk says about its transfer, and which chunk it is."""

    path: str
    size: int
    sha256: str
    chunk_size: int
    index: int = 0

    @property
    def chunks(self) -> int:
        return max(1, -(-self.size // self.chunk_size))

    @property
    def offset(self) -> int:
        return self.index * self.chunk_size

    @property
    def length(self) -> int:
        """Bytes this chunk must hold."""
        return max(0, min(self.chunk_size, self.size - self.offset))

    def describe(self) -> str:
        return f"{self.path} ({self.size / 2**20:.1f} MiB, sha256 {self.sha256[:12]})"

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> ChunkHeader:
        """A chunk's header, checked; ValueError, one line, for anything else."""
        d = json_object(text, {"path": str, "size": int, "sha256": str, "chunk_size": int, "index": int},
                        required=("path", "size", "sha256", "chunk_size", "index"))
        h = cls(d["path"], d["size"], d["sha256"], d["chunk_size"], d["index"])
        if not _SHA256.fullmatch(h.sha256):
            raise ValueError(f"sha256 {h.sha256[:70]!r} is not 64 lowercase hex digits")
        if h.size < 0 or h.chunk_size <= 0 or not 0 <= h.index < h.chunks:
            raise ValueError(f"chunk {h.index} of a {h.size}-byte file in chunks of {h.chunk_size}: out of range")
        return h


def split(path: str | Path, chunk_size: int) -> Iterator[tuple[ChunkHeader, memoryview]]:
    """The chunks of a file (read whole: a checkpoint fits in memory on the host that trained it)."""
    data = memoryview(Path(path).read_bytes())
    first = ChunkHeader(str(path), len(data), hashlib.sha256(data).hexdigest(), chunk_size)
    for index in range(first.chunks):
        header = replace(first, index=index)
        yield header, data[header.offset:header.offset + header.length]


@dataclass
class _Transfer:
    header: ChunkHeader  # index 0: the transfer's
    data: bytearray
    have: set[int]
    started: float
    last: float


@dataclass
class Received:
    """A transfer's verified bytes, and how long they took from the first chunk to the last."""

    header: ChunkHeader
    data: bytearray
    seconds: float


class Assembler:
    """The chunks of the newest transfer, put together and verified; thread-safe.

    A chunk whose header differs from the transfer in progress starts a new one (the sender has moved on
    to a newer file; what came of the old one is dropped, with a line to `log`). add() raises ValueError,
    one line, for a chunk that cannot belong to a good transfer (over max_bytes, a length other than its
    header's) and when the assembled bytes do not match their SHA-256. A file once completed is ignored
    from then on (the trainer's latched chunks come again after a restart of either node).
    """

    def __init__(self, max_bytes: int, timeout_s: float, *, log: Callable[[str], None] = lambda _: None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.max_bytes, self.timeout_s = max_bytes, timeout_s
        self._log, self._clock = log, clock
        self._current: _Transfer | None = None
        self._ignored: set[str] = set()
        self._lock = threading.Lock()

    def ignore(self, sha256: str) -> None:
        """Drop the transfer of this file if in progress, and skip its chunks from now on (e.g. it is here already)."""
        with self._lock:
            self._ignored.add(sha256)
            if self._current is not None and self._current.header.sha256 == sha256:
                self._current = None

    def add(self, header: ChunkHeader, data: bytes | memoryview) -> Received | None:
        """Take one chunk; the file's verified bytes when this chunk completes it, else None."""
        with self._lock:
            if header.sha256 in self._ignored:
                return None
            if header.size > self.max_bytes:
                raise ValueError(f"transfer of {header.describe()} is over the cap of "
                                 f"{self.max_bytes / 2**20:.0f} MiB; ignored")
            if len(data) != header.length:
                raise ValueError(f"chunk {header.index} of {header.describe()} holds {len(data)} bytes, expected "
                                 f"{header.length}; skipped")
            first = replace(header, index=0)
            t = self._current
            if t is None or t.header != first:
                if t is not None:
                    self._log(f"transfer of {t.header.describe()} abandoned at {len(t.have)} of {t.header.chunks} "
                              f"chunks: {header.describe()} is newer")
                now = self._clock()
                t = self._current = _Transfer(first, bytearray(header.size), set(), now, now)
            t.last = self._clock()
            if header.index in t.have:
                return None
            t.data[header.offset:header.offset + header.length] = data
            t.have.add(header.index)
            if len(t.have) < first.chunks:
                return None
            self._current = None
            digest = hashlib.sha256(t.data).hexdigest()
            if digest != first.sha256:
                raise ValueError(f"transfer of {first.describe()} is corrupt: its bytes hash to {digest[:12]}; ignored")
            self._ignored.add(first.sha256)
            return Received(first, t.data, t.last - t.started)

    def expire(self) -> str | None:
        """Drops a transfer that got no chunk for timeout_s (a link cut halfway); says so, else None."""
        with self._lock:
            t = self._current
            if t is None or self._clock() - t.last < self.timeout_s:
                return None
            self._current = None
            return (f"transfer of {t.header.describe()} incomplete: {len(t.have)} of {t.header.chunks} chunks, none "
                    f"for {self.timeout_s:.0f} s; dropped")

    def progress(self) -> tuple[ChunkHeader, int] | None:
        """(header, chunks received) of the transfer in progress."""
        with self._lock:
            t = self._current
            return None if t is None else (t.header, len(t.have))


def local_copy(header: ChunkHeader, *candidates: Path) -> Path | None:
    """The first of `candidates` that is a file of the transfer's size: possibly the file itself, already here (its
    SHA-256 is for the loader to check)."""
    return next((c for c in candidates if c.is_file() and c.stat().st_size == header.size), None)


def save(data: bytes | bytearray, path: str | Path) -> Path:
    """Bytes that add() verified to `path`, written to a temporary sibling and renamed into place, so a
    node killed while writing leaves no file under the final name."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path

"""Streaming reader for ScanNet .sens files (version 4), laid out exactly as ScanNet's SensorData.py.

Header: version uint32, sensor_name (uint64 length + bytes), intrinsic_color, extrinsic_color,
intrinsic_depth, extrinsic_depth (4x4 float32 each, row-major), color_compression_type int32,
depth_compression_type int32, color_width, color_height, depth_width, depth_height uint32,
depth_shift float32, num_frames uint64. Then per frame: camera_to_world 4x4 float32,
timestamp_color uint64, timestamp_depth uint64 (microseconds), color_size_bytes uint64,
depth_size_bytes uint64, color_data, depth_data. All little-endian.

Opening walks the frame headers only (seeking over the image data) so a truncated file is reported
before any output is written; frames are then read one at a time.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.io.image_codec import decode_compressed

SENS_VERSION = 4
COLOR_COMPRESSION = {0: "raw", 1: "png", 2: "jpeg"}  # SensorData.py COMPRESSION_TYPE_COLOR (-1 = unknown)
DEPTH_COMPRESSION = {0: "raw_ushort", 1: "zlib_ushort"}  # 2 = occi_ushort: no public decoder, so unsupported

_MAT = struct.Struct("<16f")
_FRAME = struct.Struct("<16fQQQQ")  # camera_to_world, timestamp_color, timestamp_depth, color/depth size
_MAX_NAME = 1 << 16  # a sensor name longer than this means the header is garbage


@dataclass(frozen=True)
class SensHeader:
    sensor_name: str
    intrinsic_color: np.ndarray  # (4, 4) float64
    extrinsic_color: np.ndarray
    intrinsic_depth: np.ndarray
    extrinsic_depth: np.ndarray
    color_compression: str  # "raw" | "png" | "jpeg"
    depth_compression: str  # "raw_ushort" | "zlib_ushort"
    color_width: int
    color_height: int
    depth_width: int
    depth_height: int
    depth_shift: float  # raw depth units per metre (1000 for ScanNet)
    num_frames: int


@dataclass(frozen=True)
class SensFrame:
    index: int
    camera_to_world: np.ndarray  # (4, 4) float64; may hold -inf/NaN when tracking failed
    timestamp_color_us: int
    timestamp_depth_us: int
    color_data: bytes
    depth_data: bytes


class SensReader:
    """One .sens file: `header`, `len()`, frame iteration and per-frame image decoding."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such .sens file")
        try:
            with self.path.open("rb") as f:
                self.header = self._read_header(f)
                self._offsets, self.timestamps_color_us = self._index_frames(f)
        except OSError as exc:
            raise InputError(f"{self.path}: cannot read ({exc.strerror or exc})") from None

    def _fail(self, what: str) -> InputError:
        return InputError(f"{self.path}: {what}")

    def _read(self, f, n: int, what: str) -> bytes:
        data = f.read(n)
        if len(data) != n:
            raise self._fail(f"truncated .sens file (ends inside {what})")
        return data

    def _read_header(self, f) -> SensHeader:
        (version,) = struct.unpack("<I", self._read(f, 4, "the header"))
        if version != SENS_VERSION:
            raise self._fail(f".sens version {version} is not supported (expected {SENS_VERSION})")
        (name_len,) = struct.unpack("<Q", self._read(f, 8, "the header"))
        if name_len > _MAX_NAME:
            raise self._fail(f"corrupt .sens header (sensor name length {name_len})")
        name = self._read(f, name_len, "the header").decode("utf-8", errors="replace")
        mats = [np.array(_MAT.unpack(self._read(f, 64, "the header"))).reshape(4, 4) for _ in range(4)]
        color_c, depth_c, cw, ch, dw, dh, shift, n = struct.unpack("<iiIIIIfQ", self._read(f, 36, "the header"))
        if color_c not in COLOR_COMPRESSION:
            raise self._fail(f"colour compression type {color_c} is not supported (expected 0 raw, 1 png or 2 jpeg)")
        if depth_c not in DEPTH_COMPRESSION:
            raise self._fail(
                f"depth compression type {depth_c} is not supported (expected 0 raw_ushort or 1 zlib_ushort)"
            )
        if min(cw, ch, dw, dh) == 0 or not np.isfinite(shift) or shift <= 0:
            raise self._fail(f"corrupt .sens header (colour {cw}x{ch}, depth {dw}x{dh}, depth_shift {shift})")
        return SensHeader(
            name, *mats, COLOR_COMPRESSION[color_c], DEPTH_COMPRESSION[depth_c], cw, ch, dw, dh, float(shift), n
        )

    def _index_frames(self, f) -> tuple[np.ndarray, np.ndarray]:
        size = os.fstat(f.fileno()).st_size
        n = self.header.num_frames
        if n > (size - f.tell()) // _FRAME.size:
            raise self._fail(f"truncated or corrupt .sens file (header says {n} frames, the file is {size} bytes)")
        offsets = np.empty(n, dtype=np.int64)
        stamps = np.empty(n, dtype=np.uint64)
        pos = f.tell()
        for i in range(n):
            f.seek(pos)
            head = self._read(f, _FRAME.size, f"frame {i}")
            *_, t_color, _t_depth, color_size, depth_size = _FRAME.unpack(head)
            offsets[i], stamps[i] = pos, t_color
            pos += _FRAME.size + color_size + depth_size
            if pos > size:
                raise self._fail(f"truncated .sens file (ends inside frame {i} of {n})")
        return offsets, stamps

    def __len__(self) -> int:
        return self.header.num_frames

    def __iter__(self) -> Iterator[SensFrame]:
        return self.frames()

    def frames(self, step: int = 1) -> Iterator[SensFrame]:
        """Frames 0, step, 2 step, ...; the skipped frames' image data is seeked over, not read."""
        with self.path.open("rb") as f:
            for i in range(0, self.header.num_frames, step):
                f.seek(int(self._offsets[i]))
                values = _FRAME.unpack(self._read(f, _FRAME.size, f"frame {i}"))
                color_size, depth_size = values[-2:]
                yield SensFrame(
                    index=i,
                    camera_to_world=np.array(values[:16], dtype=np.float64).reshape(4, 4),
                    timestamp_color_us=values[16],
                    timestamp_depth_us=values[17],
                    color_data=self._read(f, color_size, f"frame {i}"),
                    depth_data=self._read(f, depth_size, f"frame {i}"),
                )

    # --- decoding ---------------------------------------------------------------------------------

    def decode_color(self, frame: SensFrame, reduce: int = 1) -> np.ndarray:
        """RGB uint8 (H, W, 3) at 1/reduce size for jpeg (libjpeg decodes straight to it), full size otherwise.

        reduce is one of 1, 2, 4, 8; the reduced jpeg is ceil(W / reduce) x ceil(H / reduce).
        """
        h = self.header
        if h.color_compression == "raw":
            expected = h.color_width * h.color_height * 3
            if len(frame.color_data) != expected:
                got = len(frame.color_data)
                raise self._fail(f"frame {frame.index}: raw colour has {got} bytes, expected {expected}")
            return np.frombuffer(frame.color_data, np.uint8).reshape(h.color_height, h.color_width, 3).copy()
        if h.color_compression != "jpeg":
            reduce = 1
        rgb = decode_compressed(h.color_compression, frame.color_data, f"{self.path}: frame {frame.index}", reduce)
        want = (-(-h.color_height // reduce), -(-h.color_width // reduce))
        if rgb.shape[:2] != want:
            raise self._fail(
                f"frame {frame.index}: colour image is about {rgb.shape[1] * reduce}x{rgb.shape[0] * reduce}, "
                f"header says {h.color_width}x{h.color_height}"
            )
        return rgb

    def decode_depth(self, frame: SensFrame) -> np.ndarray:
        """Raw depth uint16 (depth_height, depth_width), in units of 1/depth_shift metres (0 = none)."""
        h = self.header
        data = frame.depth_data
        if h.depth_compression == "zlib_ushort":
            try:
                data = zlib.decompress(data)
            except zlib.error:
                raise self._fail(f"frame {frame.index}: corrupt zlib depth data") from None
        expected = h.depth_width * h.depth_height * 2
        if len(data) != expected:
            raise self._fail(
                f"frame {frame.index}: depth has {len(data)} bytes, "
                f"expected {expected} for {h.depth_width}x{h.depth_height}"
            )
        return np.frombuffer(data, dtype="<u2").reshape(h.depth_height, h.depth_width)

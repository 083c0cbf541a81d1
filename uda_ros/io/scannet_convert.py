"""ScanNet scene -> sensor bag (the `uda-ros scannet2bag` conversion, docs/CONTRACT.md section 3).

Two inputs: a raw scene (.sens + <scene>_2d-label-filt.zip + scannetv2-labels.combined.tsv), or a
scene folder exported by ScanNet's reader.py (color/, depth/, pose/, intrinsic/, label-filt/).
Output images are resized to one size (default 320x240): colour with area averaging, depth and
labels with nearest neighbour (no invented depths or classes); the camera_info is ScanNet's depth
intrinsics scaled to that size, because ScanNet's colour is resized onto the depth camera.
Frames whose pose is -inf/NaN (tracking lost) are kept without a pose message. `every` keeps every
N-th frame (ScanNet records at 30 Hz) and is recorded in the bag's metadata (custom_data).

Every bag directory gets a PROVENANCE_FILE: the size and mtime of each source file, `every` and the
size, so `keep_current` reuses a bag converted from unchanged sources with the same settings.
"""

from __future__ import annotations

import collections
import csv
import hashlib
import json
import logging
import os
import zipfile
import zlib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from uda_ros.constants import NUM_CLASSES
from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics, Frame
from uda_ros.io import outputs
from uda_ros.io.atomic import atomic_path
from uda_ros.io.bag_writer import BagWriter
from uda_ros.io.image_codec import decode_compressed
from uda_ros.io.scannet_sens import SensFrame, SensReader

log = logging.getLogger(__name__)

DEFAULT_SIZE = (320, 240)
FRAME_PERIOD_NS = 33_333_333  # 30 Hz, ScanNet's capture rate, for scenes without usable timestamps
EXPORTED_DEPTH_SHIFT = 1000.0  # reader.py writes the raw .sens depth, millimetres for ScanNet
_IDS = 65536  # every uint16 raw id gets a table entry
PROVENANCE_FILE = "scannet2bag.json"  # beside metadata.yaml in every converted bag directory
CONVERTER_VERSION = 1  # raise when the same sources would convert to different bags


@dataclass(frozen=True)
class ConversionStats:
    frames: int
    frames_with_pose: int
    unknown_label_pixels: int  # output pixels whose raw id is not in the label map (written as 0)
    unknown_label_ids: tuple[int, ...]
    kept: bool = False  # keep_current found the bag already converted from these sources


# --- labels ---------------------------------------------------------------------------------------


class LabelMapper:
    """Raw ScanNet ids -> NYU40 ids through a lookup table; ids it does not know become 0 and are counted."""

    def __init__(self, table: np.ndarray) -> None:
        self.table = table  # (65536,) int16, -1 = unknown
        self.unknown_pixels = 0
        self.unknown_ids: set[int] = set()

    @classmethod
    def from_tsv(cls, path: str | os.PathLike) -> LabelMapper:
        """scannetv2-labels.combined.tsv: column `id` (raw ScanNet id) -> column `nyu40id`."""
        path = Path(path)
        table = np.full(_IDS, -1, dtype=np.int16)
        table[0] = 0  # 0 = not annotated
        try:
            with path.open(newline="", encoding="utf-8") as f:
                rows = csv.DictReader(f, delimiter="\t")
                missing = {"id", "nyu40id"} - set(rows.fieldnames or ())
                if missing:
                    columns = ", ".join(sorted(missing))
                    raise InputError(f"{path}: label map has no column {columns} (needs id and nyu40id)")
                for line, row in enumerate(rows, start=2):
                    raw, nyu = row["id"].strip(), (row["nyu40id"] or "").strip()
                    try:
                        raw_id, nyu_id = int(raw), int(nyu) if nyu else 0
                    except ValueError:
                        raise InputError(
                            f"{path}: line {line}: id {raw!r} / nyu40id {nyu!r} are not integers"
                        ) from None
                    if not (0 <= raw_id < _IDS and 0 <= nyu_id < NUM_CLASSES):
                        raise InputError(f"{path}: line {line}: id {raw_id} or nyu40id {nyu_id} out of range")
                    table[raw_id] = nyu_id
        except OSError as exc:
            raise InputError(f"{path}: cannot read label map ({exc.strerror or exc})") from None
        except UnicodeDecodeError:
            raise InputError(f"{path}: label map is not a text (tsv) file") from None
        return cls(table)

    @classmethod
    def nyu40(cls) -> LabelMapper:
        """Identity for label images that already hold NYU40 ids (values above 40 are unknown)."""
        table = np.full(_IDS, -1, dtype=np.int16)
        table[:NUM_CLASSES] = np.arange(NUM_CLASSES)
        return cls(table)

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        mapped = self.table[raw]
        unknown = mapped < 0
        if unknown.any():
            self.unknown_pixels += int(unknown.sum())
            self.unknown_ids.update(np.unique(raw[unknown]).tolist())
            mapped = np.where(unknown, 0, mapped)
        return mapped.astype(np.uint8)

    def report(self, source: Path) -> None:
        if self.unknown_pixels:
            ids = sorted(self.unknown_ids)
            shown = ", ".join(map(str, ids[:10])) + (", ..." if len(ids) > 10 else "")
            log.warning(
                "%s: %d label pixels had %d raw ids not in the label map (%s); written as 0 (unlabeled)",
                source, self.unknown_pixels, len(ids), shown,
            )


# --- sources --------------------------------------------------------------------------------------


@dataclass
class _RawFrame:
    """One frame as ScanNet stores it, before resizing (colour may already be reduced by the decoder)."""

    index: int
    stamp_ns: int
    rgb: np.ndarray
    depth: np.ndarray  # uint16 raw units
    pose: np.ndarray | None
    labels: np.ndarray | None  # uint16 raw ids at colour resolution


def _jpeg_reduction(src: tuple[int, int], out: tuple[int, int]) -> int:
    """Largest libjpeg DCT reduction (1/2, 1/4, 1/8) whose image is still at least the output size.

    Legitimate because the colour is area-averaged down to the output size anyway: decoding a
    1296x968 jpeg at 1/4 (324x242) then resizing to 320x240 averages the same pixels, about 8x faster.
    """
    for r in (8, 4, 2):
        if -(-src[0] // r) >= out[0] and -(-src[1] // r) >= out[1]:
            return r
    return 1


def _valid_pose(pose: np.ndarray) -> np.ndarray | None:
    return pose if np.all(np.isfinite(pose)) else None


class _LabelZip:
    """<scene>_2d-label-filt.zip: one 16-bit png of raw ScanNet ids per frame, label-filt/<index>.png."""

    def __init__(self, path: str | os.PathLike, num_frames: int, every: int = 1) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such label zip")
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise InputError(f"{self.path}: not a readable zip file ({exc})") from None
        self.members: dict[int, str] = {}
        for name in self.zip.namelist():
            stem, ext = os.path.splitext(os.path.basename(name))
            if ext.lower() == ".png" and stem.isdigit():
                self.members[int(stem)] = name
        wanted = range(0, num_frames, every)
        missing = [i for i in wanted if i not in self.members]
        if missing:
            raise InputError(
                f"{self.path}: no label image for {len(missing)} of {len(wanted)} frames "
                f"(first: label-filt/{missing[0]}.png)"
            )

    def read(self, index: int) -> tuple[bytes, str]:
        """The png bytes of frame `index` and where they came from (for messages)."""
        name = self.members[index]
        try:
            return self.zip.read(name), f"{self.path}: {name}"
        except (zipfile.BadZipFile, OSError, zlib.error) as exc:  # zlib.error: corrupt deflate data
            raise InputError(f"{self.path}: cannot read {name} ({exc})") from None


def _decode_label_png(data: bytes, where: str) -> np.ndarray:
    labels = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if labels is None or labels.ndim != 2 or labels.dtype not in (np.uint16, np.uint8):
        raise InputError(f"{where}: not a single-channel 8- or 16-bit label png")
    return labels.astype(np.uint16, copy=False)


def _sens_frames(sens: SensReader, labels: _LabelZip | None, reduce: int, every: int) -> Iterator[_RawFrame]:
    stamps_us = sens.timestamps_color_us.astype(np.int64)
    use_stamps = len(stamps_us) > 0 and stamps_us[0] > 0 and bool(np.all(np.diff(stamps_us) > 0))

    def decode(item: tuple[SensFrame, tuple[bytes, str] | None]) -> _RawFrame:
        frame, label_png = item
        stamp = int(stamps_us[frame.index]) * 1000 if use_stamps else frame.index * FRAME_PERIOD_NS
        return _RawFrame(
            frame.index,
            stamp,
            sens.decode_color(frame, reduce),
            sens.decode_depth(frame),
            _valid_pose(frame.camera_to_world),
            _decode_label_png(*label_png) if label_png is not None else None,
        )

    # Files are read here, in order, on one thread; only the decoding runs on the workers.
    items = ((frame, labels.read(frame.index) if labels is not None else None) for frame in sens.frames(every))
    return _prefetch(decode, items)


def _exported_frames(
    root: Path,
    indices: list[int],
    has_labels: bool,
    color_size: tuple[int, int],
    depth_shape: tuple[int, ...],
    reduce: int,
) -> Iterator[_RawFrame]:
    reduced_shape = (-(-color_size[1] // reduce), -(-color_size[0] // reduce))

    def read(path: Path) -> bytes:
        try:
            return path.read_bytes()
        except OSError as exc:
            raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None

    def decode(index: int) -> _RawFrame:
        color_path = root / "color" / f"{index}.jpg"
        rgb = decode_compressed("jpeg", read(color_path), str(color_path), reduce)
        if rgb.shape[:2] != reduced_shape:
            first = f"{indices[0]}.jpg ({color_size[0]}x{color_size[1]})"
            raise InputError(f"{color_path}: colour size differs from {first}")
        depth_path = root / "depth" / f"{index}.png"
        depth = cv2.imdecode(np.frombuffer(read(depth_path), np.uint8), cv2.IMREAD_UNCHANGED)
        if depth is None or depth.dtype != np.uint16 or depth.ndim != 2:
            raise InputError(f"{depth_path}: not a 16-bit single-channel depth png")
        if depth.shape != depth_shape:
            size = f"{depth.shape[1]}x{depth.shape[0]}"
            raise InputError(f"{depth_path}: depth size {size} differs from frame {indices[0]}'s")
        pose_path = root / "pose" / f"{index}.txt"
        pose = _read_matrix(pose_path)
        labels = None
        if has_labels:
            label_path = root / "label-filt" / f"{index}.png"
            labels = _decode_label_png(read(label_path), str(label_path))
        return _RawFrame(index, index * FRAME_PERIOD_NS, rgb, depth, _valid_pose(pose), labels)

    return _prefetch(decode, iter(indices))


def _prefetch(decode, items: Iterator) -> Iterator[_RawFrame]:
    """decode(item) for each item, in order, on worker threads a few frames ahead.

    jpeg/png/zlib decoding releases the GIL and dominates the conversion, so frames decode in
    parallel (about 1.8x on 2 cores). At most 2 x workers decoded frames exist at a time.
    """
    workers = min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        queue: collections.deque = collections.deque()
        for item in items:
            queue.append(pool.submit(decode, item))
            if len(queue) >= 2 * workers:
                yield queue.popleft().result()
        while queue:
            yield queue.popleft().result()


def _intrinsics(matrix: np.ndarray, width: int, height: int, size: tuple[int, int], where: str) -> CameraIntrinsics:
    """ScanNet's 4x4 depth intrinsics at the depth image size, scaled to the output size."""
    K = matrix[:3, :3]
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{where}: not a pinhole intrinsic matrix ({K.tolist()})")
    return CameraIntrinsics.from_K(K, width, height).scaled(*size)


def _read_matrix(path: Path) -> np.ndarray:
    try:
        m = np.loadtxt(path, dtype=np.float64)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError:
        raise InputError(f"{path}: not a 4x4 matrix of numbers") from None
    if m.shape != (4, 4):
        raise InputError(f"{path}: expected a 4x4 matrix, got shape {m.shape}")
    return m


# --- conversion -----------------------------------------------------------------------------------


def _fingerprint(path: Path) -> dict:
    """Name, size and mtime of a source file; for a folder, a digest of those of every file in it."""
    if path.is_file():
        st = path.stat()
        return {"name": path.name, "size": st.st_size, "mtime_ns": st.st_mtime_ns}
    digest = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        st = f.stat()
        digest.update(f"{f.relative_to(path)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return {"name": path.name, "files": digest.hexdigest()}


def _provenance(sources: dict[str, str | os.PathLike | None], every: int, size: tuple[int, int]) -> dict:
    return {
        "converter": CONVERTER_VERSION,
        "every": every,
        "size": list(size),
        "sources": {role: _fingerprint(Path(p)) for role, p in sources.items() if p is not None},
    }


def _current(out: Path, provenance: dict) -> ConversionStats | None:
    """The stats of the bag at `out` when it was converted with exactly this provenance, else None."""
    try:
        stored = json.loads((out / PROVENANCE_FILE).read_text())
        if stored["provenance"] != provenance or not (out / "metadata.yaml").is_file():
            return None
        stats = stored["stats"]
        return ConversionStats(stats["frames"], stats["frames_with_pose"], stats["unknown_label_pixels"],
                               tuple(stats["unknown_label_ids"]), kept=True)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _check_every(every: int) -> None:
    if every < 1:
        raise InputError(f"--every must be >= 1, got {every}")


@dataclass(frozen=True)
class ConvertOptions:
    """How a scene becomes a bag, whichever its source."""

    #: Output (width, height).
    size: tuple[int, int] = DEFAULT_SIZE
    #: Frames 0, every, 2 every, ... are converted.
    every: int = 1
    #: Leave a bag converted from unchanged sources with the same settings as it is (stats.kept).
    keep_current: bool = False
    #: A tqdm bar when stderr is a terminal.
    progress: bool = True
    #: Replace whatever is at `out` (default: only a bag this project wrote; uda_ros.io.outputs).
    force: bool = False


@dataclass(frozen=True)
class _Scene:
    """A scene's frames as they are read, and what writing them needs."""

    frames: Iterator[_RawFrame]
    total: int
    intrinsics: CameraIntrinsics
    #: Raw depth units per metre.
    depth_shift: float
    mapper: LabelMapper | None
    source: Path


def _write(scene: _Scene, out: Path, options: ConvertOptions, provenance: dict) -> ConversionStats:
    """The bag and its PROVENANCE_FILE, which appear at `out` together, or not at all."""
    size, mapper = options.size, scene.mapper
    w, h = size
    with_pose = 0
    custom_data = {"uda_ros.scannet.source": scene.source.name, "uda_ros.scannet.every": str(provenance["every"])}
    with atomic_path(out, owned=outputs.owned_by(outputs.BAG, options.force)) as tmp:
        with BagWriter(tmp, custom_data=custom_data) as writer:
            bar = tqdm(scene.frames, total=scene.total, unit="frame", desc="scannet2bag",
                       disable=None if options.progress else True)
            for raw in bar:
                rgb = raw.rgb if raw.rgb.shape[:2] == (h, w) else cv2.resize(raw.rgb, size, interpolation=cv2.INTER_AREA)
                # INTER_NEAREST_EXACT samples the source pixel under each output pixel centre, the same
                # pixel-centre convention CameraIntrinsics.scaled uses; INTER_NEAREST is shifted by half a pixel.
                depth = cv2.resize(raw.depth, size, interpolation=cv2.INTER_NEAREST_EXACT).astype(np.float32)
                depth *= np.float32(1.0 / scene.depth_shift)
                semantic = None
                if raw.labels is not None and mapper is not None:
                    semantic = mapper(cv2.resize(raw.labels, size, interpolation=cv2.INTER_NEAREST_EXACT))
                writer.write_frame(Frame(raw.stamp_ns, rgb, depth, scene.intrinsics, raw.pose, semantic))
                with_pose += raw.pose is not None
            frames_written = writer.frames_written
        stats = ConversionStats(
            frames_written,
            with_pose,
            mapper.unknown_pixels if mapper else 0,
            tuple(sorted(mapper.unknown_ids)) if mapper else (),
        )
        record = {"provenance": provenance, "stats": asdict(stats) | {"unknown_label_ids": list(stats.unknown_label_ids)}}
        (tmp / PROVENANCE_FILE).write_text(json.dumps(record, indent=1) + "\n")
    return stats


def convert_sens(
    sens_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    labels_zip: str | os.PathLike | None = None,
    label_map: str | os.PathLike | None = None,
    options: ConvertOptions = ConvertOptions(),
) -> ConversionStats:
    """.sens (+ optional 2D label zip and its label-map tsv) -> rosbag2 directory `out`, atomically.

    Stamps are the .sens colour timestamps (microseconds) when all are non-zero and increasing, else
    frame_index x 1/30 s. `out` is refused before any work when it is an input or holds something else
    than a bag this project wrote (unless options.force; uda_ros.io.outputs).
    """
    outputs.check_out(out, outputs.BAG, inputs=(sens_path, labels_zip, label_map), force=options.force)
    if (labels_zip is None) != (label_map is None):
        raise InputError(
            "--labels and --label-map go together: the zip holds raw ScanNet ids that the tsv maps to NYU40"
        )
    every, size = options.every, options.size
    _check_every(every)
    sens = SensReader(sens_path)
    hdr = sens.header
    if hdr.num_frames == 0:
        raise InputError(f"{sens.path}: the .sens file has no frames")
    provenance = _provenance({"sens": sens_path, "labels": labels_zip, "label_map": label_map}, every, size)
    if options.keep_current and (kept := _current(Path(out), provenance)):
        return kept
    mapper = LabelMapper.from_tsv(label_map) if label_map is not None else None
    labels = _LabelZip(labels_zip, hdr.num_frames, every) if labels_zip is not None else None
    where = f"{sens.path}: intrinsic_depth"
    intrinsics = _intrinsics(hdr.intrinsic_depth, hdr.depth_width, hdr.depth_height, size, where)
    reduce = _jpeg_reduction((hdr.color_width, hdr.color_height), size)
    frames = _sens_frames(sens, labels, reduce, every)
    total = len(range(0, hdr.num_frames, every))
    scene = _Scene(frames, total, intrinsics, hdr.depth_shift, mapper, sens.path)
    stats = _write(scene, Path(out), options, provenance)
    if mapper:
        mapper.report(labels.path)
    return stats


def convert_exported(
    scene_dir: str | os.PathLike,
    out: str | os.PathLike,
    *,
    label_map: str | os.PathLike | None = None,
    options: ConvertOptions = ConvertOptions(),
) -> ConversionStats:
    """Exported ScanNet scene folder -> rosbag2 directory `out`, atomically.

    label-filt/ (optional) holds NYU40 ids unless a label-map tsv is given, in which case it holds raw
    ScanNet ids mapped through the tsv. Every `every`-th exported frame (in index order) is converted.
    Stamps are frame_index x 1/30 s (the export keeps none). `out` as for convert_sens.
    """
    every, size = options.every, options.size
    _check_every(every)
    outputs.check_out(out, outputs.BAG, inputs=(scene_dir, label_map), force=options.force)
    root = Path(scene_dir)
    if not root.is_dir():
        raise InputError(f"{root}: no such scene directory")
    for sub in ("color", "depth", "pose"):
        if not (root / sub).is_dir():
            raise InputError(f"{root}: no {sub}/ folder (expected an exported ScanNet scene)")
    provenance = _provenance({"scene": root, "label_map": label_map}, every, size)
    if options.keep_current and (kept := _current(Path(out), provenance)):
        return kept
    indices = sorted(int(p.stem) for p in (root / "color").glob("*.jpg") if p.stem.isdigit())[::every]
    if not indices:
        raise InputError(f"{root / 'color'}: no <index>.jpg colour images")
    has_labels = (root / "label-filt").is_dir()
    for sub, ext in (("depth", "png"), ("pose", "txt"), *((("label-filt", "png"),) if has_labels else ())):
        missing = [i for i in indices if not (root / sub / f"{i}.{ext}").is_file()]
        if missing:
            first = root / sub / f"{missing[0]}.{ext}"
            raise InputError(f"{first}: missing ({len(missing)} of {len(indices)} frames lack {sub}/)")
    K = _read_matrix(root / "intrinsic" / "intrinsic_depth.txt")
    depth0 = cv2.imread(str(root / "depth" / f"{indices[0]}.png"), cv2.IMREAD_UNCHANGED)
    if depth0 is None or depth0.ndim != 2:
        raise InputError(f"{root / 'depth' / f'{indices[0]}.png'}: not a single-channel depth png")
    intrinsics = _intrinsics(K, depth0.shape[1], depth0.shape[0], size, str(root / "intrinsic" / "intrinsic_depth.txt"))
    color0 = cv2.imread(str(root / "color" / f"{indices[0]}.jpg"), cv2.IMREAD_COLOR)
    if color0 is None:
        raise InputError(f"{root / 'color' / f'{indices[0]}.jpg'}: not a jpeg image")
    color_size = (color0.shape[1], color0.shape[0])
    reduce = _jpeg_reduction(color_size, size)
    mapper = (LabelMapper.from_tsv(label_map) if label_map is not None else LabelMapper.nyu40()) if has_labels else None
    frames = _exported_frames(root, indices, has_labels, color_size, depth0.shape, reduce)
    scene = _Scene(frames, len(indices), intrinsics, EXPORTED_DEPTH_SHIFT, mapper, root)
    stats = _write(scene, Path(out), options, provenance)
    if mapper:
        mapper.report(root / "label-filt")
    return stats

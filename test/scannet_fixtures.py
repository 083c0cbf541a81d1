"""Write small ScanNet-format inputs (.sens v4, 2D label zip, label-map tsv, exported scene folder, a download).

Follows ScanNet's SensorData.py byte layout (see uda_ros/io/scannet_sens.py) so tests and the
benchmark exercise the converter on the real formats without the (licensed) dataset.
"""

from __future__ import annotations

import csv
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

TSV_COLUMNS = (
    "id", "raw_category", "category", "count", "nyu40id", "eigen13id", "nyuClass", "nyu40class",
    "eigen13class", "ModelNet40", "ModelNet10", "ShapeNetCore55", "synsetoffset", "wnsynsetid",
    "wnsynsetkey", "mpcat40", "mpcat40index",
)

#: A few real rows of scannetv2-labels.combined.tsv: raw ScanNet id -> NYU40 id.
LABEL_MAP = {1: 1, 2: 5, 3: 22, 4: 2, 5: 3, 7: 7, 8: 8, 13: 40, 21: 39, 40: 40, 1163: 40}


@dataclass
class Scene:
    """Synthetic ScanNet-like scene: images at the sensor's native sizes."""

    colors: list[np.ndarray]  # RGB uint8 (Hc, Wc, 3)
    depths: list[np.ndarray]  # uint16 (Hd, Wd), millimetres
    poses: list[np.ndarray]  # (4, 4) camera_to_world; all -inf when tracking failed
    labels: list[np.ndarray]  # uint16 raw ScanNet ids at colour size
    timestamps_us: list[int]
    intrinsic_color: np.ndarray = field(default_factory=lambda: _K4(1170.2, 1170.2, 647.8, 483.8))
    intrinsic_depth: np.ndarray = field(default_factory=lambda: _K4(577.6, 577.6, 318.9, 238.4))


def _K4(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:  # noqa: N802
    K = np.eye(4)
    K[0, 0], K[1, 1], K[0, 2], K[1, 2] = fx, fy, cx, cy
    return K


def make_scene(
    n: int,
    color_size: tuple[int, int] = (1296, 968),
    depth_size: tuple[int, int] = (640, 480),
    *,
    invalid_pose: tuple[int, ...] = (),
    label_ids: tuple[int, ...] = (0, 1, 2, 5, 21, 1163),
    seed: int = 0,
) -> Scene:
    """n frames of smooth, textured images (so jpeg sizes are realistic) with blocky raw-id labels."""
    rng = np.random.default_rng(seed)
    (cw, ch), (dw, dh) = color_size, depth_size
    yc, xc = np.mgrid[0:ch, 0:cw].astype(np.float32)
    yd, xd = np.mgrid[0:dh, 0:dw].astype(np.float32)
    colors, depths, poses, labels = [], [], [], []
    for i in range(n):
        phase = 0.3 * i
        base = np.stack(
            [np.sin(xc / 37 + phase), np.cos(yc / 23 - phase), np.sin((xc + yc) / 51 + 2 * phase)], axis=-1
        )
        noise = rng.normal(0, 0.08, (ch, cw, 1)).astype(np.float32)
        colors.append(np.clip((base + noise + 1) * 127.5, 0, 255).astype(np.uint8))
        depth = 1500 + 800 * np.sin(xd / 90 + phase) + 300 * np.cos(yd / 70)
        depth[rng.random((dh, dw)) < 0.05] = 0  # holes, as a structured-light sensor leaves them
        depths.append(depth.astype(np.uint16))
        pose = np.eye(4)
        pose[:3, 3] = [0.05 * i, 0.5, 1.2]
        poses.append(np.full((4, 4), -np.inf) if i in invalid_pose else pose)
        cells = rng.choice(np.asarray(label_ids, dtype=np.uint16), size=(8, 8))
        labels.append(cv2.resize(cells, (cw, ch), interpolation=cv2.INTER_NEAREST))
    return Scene(colors, depths, poses, labels, [1_000_000 + 33_366 * i for i in range(n)])


def write_sens(
    path: Path,
    scene: Scene,
    *,
    version: int = 4,
    color_compression: int = 2,
    depth_compression: int = 1,
    depth_shift: float = 1000.0,
    jpeg_quality: int = 90,
    frames: int | None = None,
) -> Path:
    """A .sens file in ScanNet's SensorData layout (jpeg colour, zlib depth by default).

    frames > len(scene) repeats the scene's images cyclically (long files without the memory).
    """
    ch, cw = scene.colors[0].shape[:2]
    dh, dw = scene.depths[0].shape
    n = frames or len(scene.colors)
    with open(path, "wb") as f:
        name = b"StructureSensor"
        f.write(struct.pack("<IQ", version, len(name)) + name)
        for m in (scene.intrinsic_color, np.eye(4), scene.intrinsic_depth, np.eye(4)):
            f.write(np.asarray(m, dtype="<f4").tobytes())
        f.write(struct.pack("<iiIIIIfQ", color_compression, depth_compression, cw, ch, dw, dh, depth_shift, n))
        encoded: dict[int, tuple[bytes, bytes]] = {}
        for i in range(n):
            k = i % len(scene.colors)
            if k not in encoded:
                encoded[k] = _encode_frame(scene.colors[k], scene.depths[k], color_compression, depth_compression, jpeg_quality)
            color, depth_bytes = encoded[k]
            stamp = scene.timestamps_us[k] if frames is None else 1_000_000 + 33_366 * i
            f.write(np.asarray(scene.poses[k], dtype="<f4").tobytes())
            f.write(struct.pack("<QQQQ", stamp, stamp, len(color), len(depth_bytes)))
            f.write(color + depth_bytes)
    return path


def _encode_frame(rgb, depth, color_compression: int, depth_compression: int, jpeg_quality: int) -> tuple[bytes, bytes]:
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if color_compression == 2:
        color = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])[1].tobytes()
    elif color_compression == 1:
        color = cv2.imencode(".png", bgr)[1].tobytes()
    else:
        color = rgb.tobytes()
    raw = depth.astype("<u2").tobytes()
    return color, (zlib.compress(raw, 1) if depth_compression == 1 else raw)


def write_label_zip(path: Path, labels: list[np.ndarray], skip: tuple[int, ...] = (), frames: int | None = None) -> Path:
    """<scene>_2d-label-filt.zip: label-filt/<frame_index>.png, 16-bit raw ScanNet ids (cycled to `frames`)."""
    pngs = [cv2.imencode(".png", lab.astype(np.uint16))[1].tobytes() for lab in labels]
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for i in range(frames or len(labels)):
            if i not in skip:
                zf.writestr(f"label-filt/{i}.png", pngs[i % len(pngs)])
    return path


def write_label_tsv(path: Path, mapping: dict[int, int] = LABEL_MAP) -> Path:
    """scannetv2-labels.combined.tsv with the real column layout."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, delimiter="\t")
        writer.writerow(TSV_COLUMNS)
        for raw, nyu in mapping.items():
            row = {c: "" for c in TSV_COLUMNS} | {"id": raw, "raw_category": f"cat{raw}", "category": f"cat{raw}", "count": 1, "nyu40id": nyu}
            writer.writerow([row[c] for c in TSV_COLUMNS])
    return path


def write_exported(root: Path, scene: Scene, *, labels_as_nyu40: dict[int, int] | None = LABEL_MAP) -> Path:
    """A scene exported by ScanNet's reader.py (color/, depth/, pose/, intrinsic/) plus label-filt/.

    label-filt holds the labels mapped to NYU40 with labels_as_nyu40 (raw ids when None).
    """
    for sub in ("color", "depth", "pose", "intrinsic", "label-filt"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    np.savetxt(root / "intrinsic" / "intrinsic_color.txt", scene.intrinsic_color, fmt="%f")
    np.savetxt(root / "intrinsic" / "intrinsic_depth.txt", scene.intrinsic_depth, fmt="%f")
    lut = None
    if labels_as_nyu40 is not None:
        lut = np.zeros(65536, np.uint16)
        for raw, nyu in labels_as_nyu40.items():
            lut[raw] = nyu
    for i, (rgb, depth, pose, lab) in enumerate(zip(scene.colors, scene.depths, scene.poses, scene.labels, strict=True)):
        cv2.imwrite(str(root / "color" / f"{i}.jpg"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(root / "depth" / f"{i}.png"), depth)
        np.savetxt(root / "pose" / f"{i}.txt", pose, fmt="%f")
        cv2.imwrite(str(root / "label-filt" / f"{i}.png"), lut[lab] if lut is not None else lab)
    return root


def write_download(root: Path, sequences: dict[str, Scene]) -> Path:
    """A ScanNet download as its users have it: root/scans/<id>/<id>.sens and <id>_2d-label-filt.zip
    for each sequence id (e.g. scene0000_00), and root/scannetv2-labels.combined.tsv."""
    (root / "scans").mkdir(parents=True, exist_ok=True)
    for scan_id, scene in sequences.items():
        d = root / "scans" / scan_id
        d.mkdir()
        write_sens(d / f"{scan_id}.sens", scene)
        write_label_zip(d / f"{scan_id}_2d-label-filt.zip", scene.labels)
    write_label_tsv(root / "scannetv2-labels.combined.tsv")
    return root

"""ScanNet -> bag conversion: .sens reader, label mapping, exported folders, bad input, CLI."""

from __future__ import annotations

import logging
import os
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

import scannet_fixtures as fx
from uda_ros.cli import main as cli_main
from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.io.bag_reader import BagReader
from uda_ros.io.scannet_convert import (FRAME_PERIOD_NS, PROVENANCE_FILE, ConvertOptions, convert_exported,
                                         convert_sens)
from uda_ros.io.scannet_sens import SensReader

OUT = (320, 240)
UNKNOWN = (77, 9999)  # raw ids that are not in the label map
LABEL_IDS = (0, 1, 2, 5, 21, *UNKNOWN)
QUIET = ConvertOptions(progress=False)


def nearest(src: np.ndarray, size=OUT) -> np.ndarray:
    """Source pixel under each output pixel centre: u_src = floor((u + 0.5) * W_src / W)."""
    h, w = src.shape[:2]
    ys = np.floor((np.arange(size[1]) + 0.5) * h / size[1]).astype(int)
    xs = np.floor((np.arange(size[0]) + 0.5) * w / size[0]).astype(int)
    return src[ys[:, None], xs[None, :]]


def mapped(raw: np.ndarray, mapping=fx.LABEL_MAP) -> np.ndarray:
    lut = np.zeros(65536, np.uint8)
    for k, v in mapping.items():
        lut[k] = v
    return lut[raw]


@pytest.fixture(scope="module")
def scene() -> fx.Scene:
    return fx.make_scene(6, invalid_pose=(2,), label_ids=LABEL_IDS)


@pytest.fixture(scope="module")
def small_scene() -> fx.Scene:
    return fx.make_scene(4, color_size=(160, 120), depth_size=(80, 60), label_ids=LABEL_IDS, seed=1)


@pytest.fixture
def inputs(tmp_path, scene):
    return (
        fx.write_sens(tmp_path / "scene.sens", scene),
        fx.write_label_zip(tmp_path / "scene_2d-label-filt.zip", scene.labels),
        fx.write_label_tsv(tmp_path / "scannetv2-labels.combined.tsv"),
    )


def assert_no_output(tmp_path: Path):
    assert not (tmp_path / "bag").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".bag")]


# --- .sens reader ---------------------------------------------------------------------------------


def test_sens_reader_header_and_frames(tmp_path, small_scene):
    reader = SensReader(fx.write_sens(tmp_path / "s.sens", small_scene, color_compression=0, depth_compression=0))
    h = reader.header
    assert (h.color_width, h.color_height, h.depth_width, h.depth_height) == (160, 120, 80, 60)
    assert (h.color_compression, h.depth_compression, h.depth_shift, len(reader)) == ("raw", "raw_ushort", 1000.0, 4)
    np.testing.assert_allclose(h.intrinsic_depth, small_scene.intrinsic_depth.astype(np.float32))
    frames = list(reader)
    assert [f.timestamp_color_us for f in frames] == small_scene.timestamps_us
    np.testing.assert_array_equal(reader.decode_color(frames[1]), small_scene.colors[1])
    np.testing.assert_array_equal(reader.decode_depth(frames[3]), small_scene.depths[3])
    np.testing.assert_allclose(frames[0].camera_to_world, small_scene.poses[0].astype(np.float32))


# --- conversion -----------------------------------------------------------------------------------


def test_convert_sens_scannet_size(tmp_path, scene, inputs, caplog):
    sens, labels, tsv = inputs
    with caplog.at_level(logging.WARNING, logger="uda_ros.io.scannet_convert"):
        stats = convert_sens(sens, tmp_path / "bag", labels_zip=labels, label_map=tsv, options=QUIET)
    assert (stats.frames, stats.frames_with_pose) == (6, 5)

    frames = list(BagReader(tmp_path / "bag"))
    assert len(frames) == 6
    K = CameraIntrinsics.from_K(scene.intrinsic_depth.astype(np.float32)[:3, :3], 640, 480).scaled(*OUT)
    expected_unknown = 0
    for i, f in enumerate(frames):
        assert f.stamp_ns == scene.timestamps_us[i] * 1000
        assert f.rgb.shape == (240, 320, 3) and f.depth.shape == (240, 320)
        assert f.intrinsics == K
        if i == 2:
            assert f.pose is None
        else:
            np.testing.assert_allclose(f.pose, scene.poses[i], atol=1e-6)
        np.testing.assert_allclose(f.depth, nearest(scene.depths[i]) / 1000.0, atol=6e-4)
        area = cv2.resize(scene.colors[i], OUT, interpolation=cv2.INTER_AREA)
        assert np.abs(f.rgb.astype(int) - area.astype(int)).mean() < 4.0  # jpeg + reduced decode
        raw = nearest(scene.labels[i])
        np.testing.assert_array_equal(f.semantic_gt, mapped(raw))
        expected_unknown += int(np.isin(raw, UNKNOWN).sum())
    assert expected_unknown > 0 and stats.unknown_label_pixels == expected_unknown
    assert set(stats.unknown_label_ids) == set(UNKNOWN)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    message = warnings[0].getMessage()
    assert f"{expected_unknown} label pixels" in message and "77, 9999" in message and "\n" not in message


def test_stamps_fall_back_to_frame_rate(tmp_path, small_scene):
    small_scene = fx.Scene(**{**small_scene.__dict__, "timestamps_us": [0, 0, 0, 0]})
    convert_sens(fx.write_sens(tmp_path / "s.sens", small_scene), tmp_path / "bag", options=QUIET)
    reader = BagReader(tmp_path / "bag")
    assert not reader.has_semantic_gt
    assert [f.stamp_ns for f in reader] == [i * FRAME_PERIOD_NS for i in range(4)]


def test_png_colour_and_custom_size(tmp_path, small_scene):
    sens = fx.write_sens(tmp_path / "s.sens", small_scene, color_compression=1, depth_shift=500.0)
    convert_sens(sens, tmp_path / "bag", options=ConvertOptions(size=(40, 30), progress=False))
    f = next(iter(BagReader(tmp_path / "bag")))
    assert f.rgb.shape == (30, 40, 3)
    np.testing.assert_array_equal(f.rgb, cv2.resize(small_scene.colors[0], (40, 30), interpolation=cv2.INTER_AREA))
    np.testing.assert_allclose(f.depth, nearest(small_scene.depths[0], (40, 30)) / 500.0, atol=6e-4)


def test_convert_exported_nyu40_labels(tmp_path, small_scene):
    small = fx.Scene(**{**small_scene.__dict__, "poses": [p if i != 1 else np.full((4, 4), np.nan) for i, p in enumerate(small_scene.poses)]})
    root = fx.write_exported(tmp_path / "scene", small)
    stats = convert_exported(root, tmp_path / "bag", options=QUIET)
    assert (stats.frames, stats.frames_with_pose, stats.unknown_label_pixels) == (4, 3, 0)
    frames = list(BagReader(tmp_path / "bag"))
    assert [f.stamp_ns for f in frames] == [i * FRAME_PERIOD_NS for i in range(4)]
    assert frames[1].pose is None and frames[0].pose is not None
    assert frames[0].intrinsics == CameraIntrinsics.from_K(np.round(small.intrinsic_depth, 6)[:3, :3], 80, 60).scaled(*OUT)
    np.testing.assert_array_equal(frames[3].semantic_gt, mapped(nearest(small.labels[3])))
    np.testing.assert_allclose(frames[3].depth, nearest(small.depths[3]) / 1000.0, atol=6e-4)


def test_convert_exported_with_label_map(tmp_path, small_scene, caplog):
    root = fx.write_exported(tmp_path / "scene", small_scene, labels_as_nyu40=None)  # raw ids on disk
    tsv = fx.write_label_tsv(tmp_path / "map.tsv")
    with caplog.at_level(logging.WARNING, logger="uda_ros.io.scannet_convert"):
        stats = convert_exported(root, tmp_path / "bag", label_map=tsv, options=QUIET)
    frames = list(BagReader(tmp_path / "bag"))
    np.testing.assert_array_equal(frames[2].semantic_gt, mapped(nearest(small_scene.labels[2])))
    assert stats.unknown_label_pixels == sum(int(np.isin(nearest(lab), UNKNOWN).sum()) for lab in small_scene.labels)
    assert "not in the label map" in caplog.text


def test_exported_raw_ids_without_label_map_are_unknown(tmp_path, small_scene):
    root = fx.write_exported(tmp_path / "scene", small_scene, labels_as_nyu40=None)
    stats = convert_exported(root, tmp_path / "bag", options=QUIET)
    assert {1163, 77, 9999} & set(stats.unknown_label_ids)  # > 40: not NYU40 ids
    assert max(f.semantic_gt.max() for f in BagReader(tmp_path / "bag")) <= 40


def test_every_keeps_every_nth_frame_and_records_it(tmp_path, scene):
    sens = fx.write_sens(tmp_path / "scene.sens", scene)
    tsv = fx.write_label_tsv(tmp_path / "map.tsv")
    # Only the kept frames need a label image.
    labels = fx.write_label_zip(tmp_path / "labels.zip", scene.labels, skip=(1, 3, 5))
    stats = convert_sens(sens, tmp_path / "bag", labels_zip=labels, label_map=tsv,
                         options=ConvertOptions(every=2, progress=False))
    assert (stats.frames, stats.frames_with_pose) == (3, 2)  # frame 2 has no pose
    frames = list(BagReader(tmp_path / "bag"))
    assert [f.stamp_ns for f in frames] == [scene.timestamps_us[i] * 1000 for i in (0, 2, 4)]
    np.testing.assert_array_equal(frames[2].semantic_gt, mapped(nearest(scene.labels[4])))
    np.testing.assert_allclose(frames[2].depth, nearest(scene.depths[4]) / 1000.0, atol=6e-4)
    custom = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert custom == {"uda_ros.scannet.source": "scene.sens", "uda_ros.scannet.every": "2"}
    root = fx.write_exported(tmp_path / "exported", scene)
    assert convert_exported(root, tmp_path / "bag2", options=ConvertOptions(every=4, progress=False)).frames == 2  # 0, 4
    with pytest.raises(InputError, match="--every must be >= 1"):
        convert_sens(sens, tmp_path / "bag3", options=ConvertOptions(every=0, progress=False))


def test_keep_current_reuses_a_bag_only_while_its_sources_and_settings_are_unchanged(tmp_path, small_scene):
    sens = fx.write_sens(tmp_path / "s.sens", small_scene)
    tsv = fx.write_label_tsv(tmp_path / "map.tsv")
    labels = fx.write_label_zip(tmp_path / "labels.zip", small_scene.labels)
    bag = tmp_path / "bag"

    def convert(**kw):
        return convert_sens(sens, bag, labels_zip=labels, label_map=tsv,
                            options=ConvertOptions(keep_current=True, progress=False, **kw))

    def written():
        return (bag / PROVENANCE_FILE).stat().st_mtime_ns

    assert not convert().kept
    first = written()
    again = convert()
    assert again.kept and (again.frames, again.frames_with_pose) == (4, 4) and written() == first
    assert not convert(every=2).kept and len(BagReader(bag)) == 2  # other settings: converted again
    assert convert(every=2).kept
    os.utime(labels, ns=(first, first + 10**9))  # a source touched (e.g. downloaded again)
    assert not convert(every=2).kept
    no_keep = ConvertOptions(every=2, progress=False)
    assert not convert_sens(sens, bag, labels_zip=labels, label_map=tsv, options=no_keep).kept
    (bag / PROVENANCE_FILE).write_text("{")
    assert not convert(every=2).kept

    root = fx.write_exported(tmp_path / "scene", small_scene)
    assert not convert_exported(root, tmp_path / "ebag", options=ConvertOptions(keep_current=True, progress=False)).kept
    assert convert_exported(root, tmp_path / "ebag", options=ConvertOptions(keep_current=True, progress=False)).kept
    cv2.imwrite(str(root / "depth" / "1.png"), small_scene.depths[2])  # one file of the folder changed
    assert not convert_exported(root, tmp_path / "ebag", options=ConvertOptions(keep_current=True, progress=False)).kept


# --- bad input ------------------------------------------------------------------------------------


def _patch(path: Path, offset: int, fmt: str, value) -> Path:
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path.write_bytes(bytes(data))
    return path


HEADER_AFTER_NAME = 4 + 8 + len(b"StructureSensor") + 4 * 64  # version, name, four 4x4 matrices


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: p.unlink(), "no such .sens"),
        (lambda p: _patch(p, 0, "<I", 3), "version 3"),
        (lambda p: _patch(p, HEADER_AFTER_NAME, "<i", 7), "colour compression type 7"),
        (lambda p: _patch(p, HEADER_AFTER_NAME + 4, "<i", 2), "depth compression type 2"),
        (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) * 2 // 3]), "truncated"),
        (lambda p: p.write_bytes(p.read_bytes()[:50]), "truncated"),
        (lambda p: _patch(p, HEADER_AFTER_NAME + 8, "<I", 200), "colour image"),  # header colour width
        (lambda p: _patch(p, HEADER_AFTER_NAME + 16, "<I", 81), "depth has"),  # header depth width
        (lambda p: _patch(p, HEADER_AFTER_NAME - 2 * 64, "<f", 0.0), "intrinsic_depth"),  # fx = 0
    ],
)
def test_bad_sens(tmp_path, small_scene, damage, message):
    sens = fx.write_sens(tmp_path / "s.sens", small_scene)
    damage(sens)
    with pytest.raises(InputError, match=f"s.sens.*{message}"):
        convert_sens(sens, tmp_path / "bag", options=QUIET)
    assert_no_output(tmp_path)


def test_corrupt_depth_stream(tmp_path, small_scene):
    sens = fx.write_sens(tmp_path / "s.sens", small_scene)
    reader = SensReader(sens)
    frame = next(iter(reader))
    data = sens.read_bytes()
    start = data.index(frame.depth_data)
    sens.write_bytes(data[:start] + bytes(len(frame.depth_data)) + data[start + len(frame.depth_data):])
    with pytest.raises(InputError, match="s.sens: frame 0: corrupt zlib depth"):
        convert_sens(sens, tmp_path / "bag", options=QUIET)
    assert_no_output(tmp_path)


def test_bad_labels(tmp_path, small_scene):
    sens = fx.write_sens(tmp_path / "s.sens", small_scene)
    tsv = fx.write_label_tsv(tmp_path / "map.tsv")
    partial = fx.write_label_zip(tmp_path / "partial.zip", small_scene.labels, skip=(2,))
    with pytest.raises(InputError, match="partial.zip.*label-filt/2.png"):
        convert_sens(sens, tmp_path / "bag", labels_zip=partial, label_map=tsv, options=QUIET)
    not_zip = tmp_path / "not.zip"
    not_zip.write_bytes(b"hello")
    with pytest.raises(InputError, match="not.zip.*zip"):
        convert_sens(sens, tmp_path / "bag", labels_zip=not_zip, label_map=tsv, options=QUIET)
    full = fx.write_label_zip(tmp_path / "full.zip", small_scene.labels)
    with pytest.raises(InputError, match="missing.tsv"):
        convert_sens(sens, tmp_path / "bag", labels_zip=full, label_map=tmp_path / "missing.tsv", options=QUIET)
    bad_tsv = tmp_path / "bad.tsv"
    bad_tsv.write_text("id\tcategory\n1\twall\n")
    with pytest.raises(InputError, match="bad.tsv.*nyu40id"):
        convert_sens(sens, tmp_path / "bag", labels_zip=full, label_map=bad_tsv, options=QUIET)
    with pytest.raises(InputError, match="--label-map"):
        convert_sens(sens, tmp_path / "bag", labels_zip=full, options=QUIET)
    with zipfile.ZipFile(tmp_path / "junk.zip", "w") as zf:
        for i in range(4):
            zf.writestr(f"label-filt/{i}.png", b"not a png")
    with pytest.raises(InputError, match="junk.zip: label-filt/0.png"):
        convert_sens(sens, tmp_path / "bag", labels_zip=tmp_path / "junk.zip", label_map=tsv, options=QUIET)
    assert_no_output(tmp_path)


def test_bad_exported_folder(tmp_path, small_scene):
    with pytest.raises(InputError, match="nowhere"):
        convert_exported(tmp_path / "nowhere", tmp_path / "bag", options=QUIET)
    root = fx.write_exported(tmp_path / "scene", small_scene)
    (root / "depth" / "2.png").unlink()
    with pytest.raises(InputError, match="depth/2.png: missing"):
        convert_exported(root, tmp_path / "bag", options=QUIET)
    root = fx.write_exported(tmp_path / "scene2", small_scene)
    (root / "pose" / "1.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match="pose/1.txt"):
        convert_exported(root, tmp_path / "bag", options=QUIET)
    root = fx.write_exported(tmp_path / "scene3", small_scene)
    cv2.imwrite(str(root / "depth" / "3.png"), np.zeros((30, 40), np.uint16))
    with pytest.raises(InputError, match="depth/3.png.*size"):
        convert_exported(root, tmp_path / "bag", options=QUIET)
    assert_no_output(tmp_path)


# --- command line ---------------------------------------------------------------------------------


def test_cli_converts(tmp_path, small_scene, capsys):
    root = fx.write_exported(tmp_path / "scene", small_scene)
    assert cli_main.main(["scannet2bag", "--scannet-dir", str(root), "--out", str(tmp_path / "bag"), "--size", "64x48"]) == 0
    assert "4 frames" in capsys.readouterr().out
    assert next(iter(BagReader(tmp_path / "bag"))).rgb.shape == (48, 64, 3)


def test_cli_every_and_keep_current(tmp_path, small_scene, capsys):
    root = fx.write_exported(tmp_path / "scene", small_scene)
    args = ["scannet2bag", "--scannet-dir", str(root), "--out", str(tmp_path / "bag"), "--every", "2", "--keep-current"]
    assert cli_main.main(args) == 0
    out = capsys.readouterr().out
    assert "2 frames" in out and "every 2" in out and "kept" not in out
    assert cli_main.main(args) == 0
    assert "kept" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        cli_main.main([*args[:-3], "--every", "0"])
    assert exc.value.code == 2 and "positive integer" in capsys.readouterr().err


def test_cli_bad_input_exit_2_one_line(tmp_path, small_scene, capsys):
    sens = fx.write_sens(tmp_path / "s.sens", small_scene)
    _patch(sens, 0, "<I", 5)
    assert cli_main.main(["scannet2bag", "--sens", str(sens), "--out", str(tmp_path / "bag")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uda-ros scannet2bag: error: ") and "s.sens" in err[0] and "version 5" in err[0]
    assert_no_output(tmp_path)


def test_cli_size_flag_is_checked(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main.main(["scannet2bag", "--sens", "x.sens", "--out", str(tmp_path / "bag"), "--size", "big"])
    assert exc.value.code == 2 and "WIDTHxHEIGHT" in capsys.readouterr().err


def test_installed_entry_point(tmp_path):
    exe = Path(sys.executable).with_name("uda-ros")  # scripts/setup.sh installs it
    result = subprocess.run(
        [str(exe), "scannet2bag", "--sens", str(tmp_path / "missing.sens"), "--out", str(tmp_path / "bag")],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "missing.sens" in lines[0] and lines[0].startswith("uda-ros scannet2bag: error:")
    assert not (tmp_path / "bag").exists()

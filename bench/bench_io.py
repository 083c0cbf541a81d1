"""Sensor-bag I/O speed: ScanNet conversion, bag writing and bag reading, printed as frames/s.

    .venv/bin/python bench/bench_io.py [--frames 300]

Input is synthetic ScanNet-size data written in the real formats by test/scannet_fixtures.py:
1296x968 jpeg colour, 640x480 zlib depth, 1296x968 16-bit label pngs. Targets on the 2-core dev
machine: converter >= 30 frames/s, bag reading >= 200 frames/s at 320x240.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

import scannet_fixtures as fx  # noqa: E402

from uda_ros.io.bag_reader import BagReader  # noqa: E402
from uda_ros.io.bag_writer import BagWriter  # noqa: E402
from uda_ros.io.scannet_convert import ConvertOptions, convert_exported, convert_sens  # noqa: E402


def timed(fn):
    start = time.perf_counter()
    result = fn()
    return result, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frames per run (default 300)")
    args = parser.parse_args()
    n = args.frames
    quiet = ConvertOptions(progress=False)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scene = fx.make_scene(12, invalid_pose=(5,))
        sens = fx.write_sens(tmp / "scene.sens", scene, frames=n)
        labels = fx.write_label_zip(tmp / "labels.zip", scene.labels, frames=n)
        tsv = fx.write_label_tsv(tmp / "labels.tsv")
        print(f"input: {n} frames, 1296x968 jpeg + 640x480 zlib depth + 1296x968 label png, "
              f"{sens.stat().st_size / n / 1e3:.0f} kB/frame in the .sens")

        stats, dt = timed(lambda: convert_sens(sens, tmp / "bag", labels_zip=labels, label_map=tsv, options=quiet))
        print(f"scannet2bag --sens (with labels) -> 320x240:   {stats.frames / dt:7.1f} frames/s  ({dt:.2f} s)")

        few = fx.make_scene(12, invalid_pose=(5,))
        exported = fx.write_exported(tmp / "exported", few)
        stats_e, dt = timed(lambda: convert_exported(exported, tmp / "bag_exported", options=quiet))
        print(f"scannet2bag --scannet-dir -> 320x240:         {stats_e.frames / dt:7.1f} frames/s  ({stats_e.frames} frames)")

        frames, dt = timed(lambda: list(BagReader(tmp / "bag")))
        print(f"bag reading (rgb8 + 16UC1 + gt, 320x240):      {len(frames) / dt:7.1f} frames/s  "
              f"({(tmp / 'bag' / 'bag.mcap').stat().st_size / len(frames) / 1e3:.0f} kB/frame)")

        for color_format in ("rgb8", "jpeg"):
            out = tmp / f"bag_{color_format}"

            def write(out=out, color_format=color_format):
                with BagWriter(out, color_format=color_format) as writer:
                    for frame in frames:
                        writer.write_frame(frame)

            _, dt = timed(write)
            print(f"bag writing ({color_format:4s} + 16UC1 + gt, 320x240):      {len(frames) / dt:7.1f} frames/s")
            if color_format == "jpeg":
                read, dt = timed(lambda out=out: sum(1 for _ in BagReader(out)))
                print(f"bag reading (jpeg + 16UC1 + gt, 320x240):      {read / dt:7.1f} frames/s")


if __name__ == "__main__":
    main()

"""uda-ros export-onnx: a checkpoint as ONNX, the same network for ONNX Runtime or TensorRT (models/onnx_export.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from uda_ros.cli.argtypes import parse_size
from uda_ros.io.outputs import ONNX_EXPORT, check_out
from uda_ros.models.onnx_export import FALLBACK_SIZE, INPUT_NAME, OUTPUT_NAME, onnx_path

HELP = "export a checkpoint as ONNX (fixed-size float input, logits output) for ONNX Runtime or TensorRT"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", type=Path, help="checkpoint in any format --model takes (.pt)")
    p.add_argument("--out", type=Path, help="ONNX file to write (default: the checkpoint's path with .onnx); an existing "
                   "file is replaced only when an export of this project wrote it")
    p.add_argument("--size", type=parse_size, metavar="WxH",
                   help="input size (default: the size the checkpoint was trained at, else "
                   f"{FALLBACK_SIZE[0]}x{FALLBACK_SIZE[1]})")
    p.add_argument("--force", action="store_true", help="replace what is at --out even when this project did not write it")


def run(args: argparse.Namespace) -> int:
    from uda_ros.models.onnx_export import export_checkpoint

    out = check_out(args.out or onnx_path(args.checkpoint), ONNX_EXPORT, inputs=[args.checkpoint], force=args.force)
    export_checkpoint(args.checkpoint, out, size=args.size, force=args.force)
    print(f"wrote {out} (input {INPUT_NAME!r}, output {OUTPUT_NAME!r})")
    return 0

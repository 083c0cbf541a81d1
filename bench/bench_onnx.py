"""Per-frame latency of the network under torch and under ONNX Runtime (its X.onnx export), CPU, same run.

    .venv/bin/python bench/bench_onnx.py [--model CKPT] [--size WxH] [--frames 40] [--threads 2]

The default model is the committed checkpoint, at its input size (the size the segmentation node resizes
every frame to; --size exports and times another). Each frame times the network alone, a normalised float
image (1, 3, H, W) in and the logits out, under torch (channels-last, as Predictor runs it) and then under
ONNX Runtime, alternately, so that the load of a shared CPU falls on both alike. OMP_WAIT_POLICY defaults
to PASSIVE here as in `uda-ros pretrain`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is imported

import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
import torch  # noqa: E402

from uda_ros.cli.argtypes import parse_size  # noqa: E402
from uda_ros.models.checkpoint import load_source_model  # noqa: E402
from uda_ros.models.onnx_export import INPUT_NAME, OUTPUT_NAME, export_model, export_size  # noqa: E402
from uda_ros.models.registry import normalize_images  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="", help="checkpoint (default: the committed model)")
    p.add_argument("--size", type=parse_size, help="network input WxH (default: the checkpoint's input size)")
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    path, model, _ = load_source_model(args.model)
    width, height = export_size(model, args.size)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        onnx_file = export_model(model, Path(tmp) / "model.onnx", size=(width, height))
        export_s = time.perf_counter() - t0
        options = ort.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = args.threads, 1
        runtime = ort.InferenceSession(str(onnx_file), options, providers=["CPUExecutionProvider"])
    net = model.to(memory_format=torch.channels_last)
    rng = np.random.default_rng(0)
    times: dict[str, list[float]] = {"torch": [], "onnxruntime": []}
    worst = 0.0
    for i in range(args.frames + 3):  # the first 3: warm-up (allocator, oneDNN / ORT kernel choice)
        rgb = torch.from_numpy(rng.integers(0, 256, (1, 3, height, width), dtype=np.uint8))
        x = normalize_images(rgb, model.input_norm)
        t0 = time.perf_counter()
        with torch.inference_mode():
            want = net(x.contiguous(memory_format=torch.channels_last)).numpy()
        t1 = time.perf_counter()
        [got] = runtime.run([OUTPUT_NAME], {INPUT_NAME: x.numpy()})
        t2 = time.perf_counter()
        if i >= 3:
            times["torch"].append(t1 - t0)
            times["onnxruntime"].append(t2 - t1)
        worst = max(worst, float(np.abs(got - want).max()))
    print(f"model: {path} ({model.model_name}), input {width}x{height}; CPU, {args.threads} threads, "
          f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}; torch {torch.__version__}, onnxruntime {ort.__version__}")
    print(f"export: {export_s:.1f} s; largest logit difference {worst:.2e}")
    for name, t in times.items():
        ms = sorted(1e3 * v for v in t)
        print(f"{name:>12}: median {statistics.median(ms):6.1f} ms/frame, mean {statistics.fmean(ms):6.1f}, "
              f"p90 {ms[int(0.9 * (len(ms) - 1))]:6.1f} ({len(ms)} frames)")


if __name__ == "__main__":
    main()

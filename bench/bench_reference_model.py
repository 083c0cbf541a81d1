"""Y* speed of the paper's network: DeepLabV3-ResNet101 (40 classes, unit input) at 320x240, in ms/frame.

    .venv/bin/python bench/bench_reference_model.py [--model CKPT] [--threads 2] [--seconds 20]

A 320x240 uint8 frame in, NYU40 labels out (batch 1, Predictor: normalisation, network, argmax, copy
back), on the CPU and, where one is available, on CUDA. Without --model the network is randomly
initialised (the speed does not depend on the weights). OMP_WAIT_POLICY defaults to PASSIVE as in
bench_models.py.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is imported

import torch  # noqa: E402
from bench_models import seconds_per_frame  # noqa: E402

from uda_ros.models.checkpoint import load_checkpoint  # noqa: E402
from uda_ros.models.predictor import Predictor  # noqa: E402
from uda_ros.models.registry import REFERENCE_CLASSES, REFERENCE_INPUT_SIZE, REFERENCE_MODEL, build_model  # noqa: E402


def ms_per_frame(model: torch.nn.Module, device: str, size: tuple[int, int], seconds: float) -> tuple[float, int]:
    s, n = seconds_per_frame(Predictor(model, device, input_size=size), size, seconds)
    return 1000.0 * s, n


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", help="a checkpoint (e.g. the paper's); default: a random DeepLabV3-ResNet101")
    p.add_argument("--threads", type=int, default=2, help="CPU threads for torch (default 2)")
    p.add_argument("--seconds", type=float, default=20.0, help="timing window per device (default 20)")
    p.add_argument("--devices", default="cpu,cuda", help="comma list; cuda is skipped where none is available")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.model:
        model, _ = load_checkpoint(args.model)
    else:
        model = build_model(REFERENCE_MODEL, pretrained_backbone=False, num_classes=REFERENCE_CLASSES, input_norm="unit")
    size = REFERENCE_INPUT_SIZE
    print(f"{model.model_name}, {model.num_classes} classes, {model.input_norm} input, {size[0]}x{size[1]}, batch 1; "
          f"torch {torch.__version__}")
    for device in args.devices.split(","):
        if device == "cuda" and not torch.cuda.is_available():
            print("cuda: no CUDA device available, skipped")
            continue
        where = (torch.cuda.get_device_name() if device == "cuda"
                 else f"CPU ({os.cpu_count()} cores), {torch.get_num_threads()} threads, "
                      f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}")
        ms, n = ms_per_frame(model, device, size, args.seconds)
        print(f"{device}: {ms:.1f} ms/frame ({1000.0 / ms:.2f} frames/s, {n} frames) on {where}", flush=True)


if __name__ == "__main__":
    main()

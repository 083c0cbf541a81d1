"""Inference frames/s (batch 1, uint8 frame in -> labels out) and training images/s of the networks.

    .venv/bin/python bench/bench_models.py [--device cuda] [--threads 2] [--size 320x240]

OMP_WAIT_POLICY defaults to PASSIVE here as in `uda-ros pretrain`: with spinning OpenMP workers a
CPU shared with other processes runs these networks many times slower.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is imported

import numpy as np  # noqa: E402
import torch  # noqa: E402

from uda_ros.cli.pretrain import parse_size  # noqa: E402
from uda_ros.models.predictor import Predictor  # noqa: E402
from uda_ros.models.registry import DEFAULT_MODEL, MODEL_NAMES, build_model  # noqa: E402
from uda_ros.train.datasets import LabeledImages  # noqa: E402
from uda_ros.train.trainer import TrainConfig, train  # noqa: E402
from uda_ros.train.transforms import train_transform  # noqa: E402


def seconds_per_frame(predictor: Predictor, size: tuple[int, int], seconds: float) -> tuple[float, int]:
    """(mean seconds per Y* of a random (width, height) frame, frames timed) over at least `seconds`."""
    rgb = np.random.default_rng(0).integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    for _ in range(2):
        predictor.predict(rgb)  # warm-up: allocator, cuDNN / oneDNN kernel choice
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < seconds:
        predictor.predict(rgb)  # returns numpy, so CUDA work is synchronised
        n += 1
    return (time.perf_counter() - t0) / n, n


def inference_fps(name: str, device: str, size: tuple[int, int], seconds: float) -> float:
    return 1.0 / seconds_per_frame(Predictor(build_model(name, pretrained_backbone=False), device), size, seconds)[0]


def train_images_per_s(name: str, device: str, size: tuple[int, int], batch: int, steps: int) -> float:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8) for _ in range(batch * steps)]
    labels = [rng.integers(0, 41, (size[1], size[0]), dtype=np.uint8) for _ in range(batch * steps)]
    model = build_model(name, pretrained_backbone=False)
    ds = LabeledImages(images, labels, train_transform())
    warm = LabeledImages(images[: 2 * batch], labels[: 2 * batch], train_transform())
    cfg = TrainConfig(lr=1e-4, batch_size=batch, epochs=1)
    train(model, warm, cfg, device=device, progress=False, log=lambda s: None)
    return train(model, ds, cfg, device=device, progress=False, log=lambda s: None).images_per_s


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--size", default="320x240")
    p.add_argument("--models", default=",".join(MODEL_NAMES))
    p.add_argument("--seconds", type=float, default=5.0, help="timing window per model")
    p.add_argument("--train-batch", type=int, default=4)
    p.add_argument("--train-steps", type=int, default=8)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    size = parse_size(args.size)
    device = args.device
    where = (
        torch.cuda.get_device_name()
        if device == "cuda"
        else f"CPU, {torch.get_num_threads()} threads, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}"
    )
    print(f"device: {where}; torch {torch.__version__}; input {size[0]}x{size[1]}")
    for name in args.models.split(","):
        print(f"inference {name}: {inference_fps(name, device, size, args.seconds):.2f} frames/s (batch 1)", flush=True)
    ips = train_images_per_s(DEFAULT_MODEL, device, size, args.train_batch, args.train_steps)
    print(f"training {DEFAULT_MODEL}: {ips:.2f} images/s (batch {args.train_batch}, {size[0]}x{size[1]})")


if __name__ == "__main__":
    main()

"""Inference: RGB uint8 images -> NYU40 label images, with thread-safe hot swapping of the weights."""

from __future__ import annotations

import copy
import threading
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from uda_ros.models.checkpoint import load_checkpoint, load_state_into
from uda_ros.models.registry import class_logits, input_norm_of, normalize_images


class Predictor:
    """Wraps a segmentation model of either class layout (registry.py) for per-frame labelling.

    Predictions are NYU40 ids 1..40: a 41-channel model's argmax runs over channels 1..40 (id 0,
    unlabeled, is never predicted), a 40-channel model's channel k is id k + 1. Images are normalised
    as the model's `input_norm` says. `input_size`
    (width, height) optionally resizes images for the network and the logits back to the image size.
    predict() may run in one thread while swap_weights()/swap_model() run in another: a swap builds
    the new model first and then replaces the reference under a lock, so a call in progress finishes
    with the model it started with.
    """

    def __init__(
        self,
        model: nn.Module,
        device: str | torch.device = "cpu",
        *,
        input_size: tuple[int, int] | None = None,
        batch_size: int = 4,
    ) -> None:
        self.device = torch.device(device)
        # Default: the resolution the network was trained at (set by load_checkpoint / pretrain).
        self.input_size = input_size if input_size is not None else getattr(model, "input_size", None)
        self.batch_size = batch_size
        self._lock = threading.Lock()
        self._model = self._prepare(model)

    @classmethod
    def from_checkpoint(cls, path, device: str | torch.device = "cpu", *, model_name: str | None = None, **kwargs):
        model, _ = load_checkpoint(path, model_name, device=device)
        return cls(model, device, **kwargs)

    @property
    def model(self) -> nn.Module:
        with self._lock:
            return self._model

    def _prepare(self, model: nn.Module) -> nn.Module:
        model = model.to(self.device).eval()
        if self.device.type == "cpu":
            model = model.to(memory_format=torch.channels_last)  # faster convolutions on x86 CPUs
        return model

    def swap_model(self, model: nn.Module) -> None:
        """Replace the model by `model` (moved to this predictor's device first)."""
        model = self._prepare(model)
        with self._lock:
            self._model = model

    def swap_weights(self, state: Any) -> None:
        """Replace the weights by a state dict or checkpoint object (any format load_checkpoint accepts)
        of the same network and class layout; an input normalisation stored with it is taken over."""
        current = self.model
        name = getattr(current, "model_name", None)
        new = copy.deepcopy(current).cpu()
        if name is not None:
            meta = load_state_into(new, state, model_name=name)
            if meta.get("input_norm"):
                new.input_norm = meta["input_norm"]
        else:
            new.load_state_dict(state, strict=True)
        new.model_name = name
        self.swap_model(new)

    @torch.inference_mode()
    def logits(self, rgb: np.ndarray) -> torch.Tensor:
        """(B, H, W, 3) uint8 RGB -> float32 logits (B, C, H, W) in the model's class layout, on this
        predictor's device."""
        model = self.model
        x = torch.from_numpy(np.ascontiguousarray(rgb)).to(self.device).permute(0, 3, 1, 2)
        x = normalize_images(x, input_norm_of(model))
        size = x.shape[-2:]
        if self.input_size is not None and tuple(self.input_size[::-1]) != tuple(size):
            x = F.interpolate(x, size=self.input_size[::-1], mode="bilinear", align_corners=False, antialias=True)
        if self.device.type == "cpu":
            x = x.contiguous(memory_format=torch.channels_last)
        out = model(x).float()
        if out.shape[-2:] != size:
            out = F.interpolate(out, size=size, mode="bilinear", align_corners=False)
        return out

    def predict(self, rgb: np.ndarray, *, probabilities: bool = False):
        """NYU40 labels of one image (H, W, 3) -> (H, W) uint8, or of a batch (B, H, W, 3) -> (B, H, W).

        With probabilities=True also returns float32 class probabilities (41, H, W) / (B, 41, H, W):
        a softmax over classes 1..40, with channel 0 (unlabeled) always 0.
        """
        rgb = np.asarray(rgb)
        single = rgb.ndim == 3
        batch = rgb[None] if single else rgb
        if batch.ndim != 4 or batch.shape[-1] != 3 or batch.dtype != np.uint8 or len(batch) == 0:
            raise ValueError(f"expected uint8 RGB (H, W, 3) or (B, H, W, 3), got {rgb.dtype} {rgb.shape}")
        labels, probs = [], []
        for start in range(0, len(batch), self.batch_size):
            logits = class_logits(self.logits(batch[start : start + self.batch_size]))  # ids 1..40
            labels.append((logits.argmax(1) + 1).to(torch.uint8).cpu().numpy())
            if probabilities:
                p = torch.softmax(logits, dim=1)
                probs.append(F.pad(p, (0, 0, 0, 0, 1, 0)).cpu().numpy())
        out = np.concatenate(labels)
        if single:
            out = out[0]
        if not probabilities:
            return out
        prob = np.concatenate(probs)
        return out, (prob[0] if single else prob)

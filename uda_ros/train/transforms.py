"""Joint image/label transforms for training (in the style of torchvision's references/segmentation).

Each transform maps (image, label) to (image, label). The pipeline starts from numpy arrays (RGB
uint8 (H, W, 3), NYU40 uint8 (H, W)), works on torch tensors and ends with the network input (float
(3, H, W), normalised) and an int64 target (H, W) in which 0 is ignored by the loss. Randomness comes
from torch's global generator, which the trainer seeds (and DataLoader seeds per worker).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torchvision import transforms as T

from uda_ros.constants import IGNORE_ID
from uda_ros.models.registry import DEFAULT_INPUT_NORM, check_input_norm, normalize_images

Pair = tuple[torch.Tensor, torch.Tensor]


class Compose:
    def __init__(self, transforms: Sequence[Callable]) -> None:
        self.transforms = list(transforms)

    def __call__(self, image, label):
        for t in self.transforms:
            image, label = t(image, label)
        return image, label


class ToTensor:
    """numpy RGB (H, W, 3) uint8 + labels (H, W) -> uint8 (3, H, W) + int64 (H, W)."""

    def __call__(self, image: np.ndarray, label: np.ndarray) -> Pair:
        img = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).contiguous()
        return img, torch.from_numpy(np.asarray(label, dtype=np.int64))


class RandomHorizontalFlip:
    def __init__(self, p: float = 0.5) -> None:
        self.p = p

    def __call__(self, image: torch.Tensor, label: torch.Tensor) -> Pair:
        if torch.rand(()) < self.p:
            return image.flip(-1), label.flip(-1)
        return image, label


class RandomScale:
    """Resize by a factor drawn uniformly from [low, high] (bilinear image, nearest labels)."""

    def __init__(self, low: float, high: float) -> None:
        self.low, self.high = low, high

    def __call__(self, image: torch.Tensor, label: torch.Tensor) -> Pair:
        s = self.low + (self.high - self.low) * float(torch.rand(()))
        h, w = image.shape[-2:]
        size = (max(1, round(h * s)), max(1, round(w * s)))
        img = F.interpolate(image[None].float(), size=size, mode="bilinear", align_corners=False, antialias=s < 1)
        lbl = F.interpolate(label[None, None].float(), size=size, mode="nearest-exact")
        return img[0].round().clamp(0, 255).to(torch.uint8), lbl[0, 0].long()


class RandomCrop:
    """A random (width, height) window; smaller images are padded (image 0, labels ignored)."""

    def __init__(self, size: tuple[int, int]) -> None:
        self.width, self.height = size

    def __call__(self, image: torch.Tensor, label: torch.Tensor) -> Pair:
        h, w = image.shape[-2:]
        ph, pw = max(0, self.height - h), max(0, self.width - w)
        if ph or pw:
            image = F.pad(image, (0, pw, 0, ph), value=0)
            label = F.pad(label, (0, pw, 0, ph), value=IGNORE_ID)
            h, w = image.shape[-2:]
        top = int(torch.randint(0, h - self.height + 1, ()))
        left = int(torch.randint(0, w - self.width + 1, ()))
        return (
            image[:, top : top + self.height, left : left + self.width],
            label[top : top + self.height, left : left + self.width],
        )


class ColorJitter:
    """torchvision ColorJitter on the image only."""

    def __init__(self, brightness: float, contrast: float, saturation: float, hue: float) -> None:
        self.jitter = T.ColorJitter(brightness, contrast, saturation, hue)

    def __call__(self, image: torch.Tensor, label: torch.Tensor) -> Pair:
        return self.jitter(image), label


class Normalize:
    """uint8 image -> float network input: "imagenet" statistics or "unit" [0, 1] (see models.registry)."""

    def __init__(self, norm: str = DEFAULT_INPUT_NORM) -> None:
        self.norm = check_input_norm(norm)

    def __call__(self, image: torch.Tensor, label: torch.Tensor) -> Pair:
        return normalize_images(image, self.norm), label


def train_transform(
    *,
    flip: bool = True,
    jitter: tuple[float, float, float, float] | None = (0.3, 0.3, 0.3, 0.03),
    scale: tuple[float, float] | None = None,
    crop: tuple[int, int] | None = None,
    input_norm: str = DEFAULT_INPUT_NORM,
) -> Compose:
    """Flip + colour jitter (+ optional scale and (width, height) crop) + normalisation `input_norm`.

    scale needs crop: batches need one image size.
    """
    if scale is not None and crop is None:
        raise ValueError("a random scale needs a crop size, so that batches have one image size")
    steps: list[Callable] = [ToTensor()]
    if scale is not None:
        steps.append(RandomScale(*scale))
    if crop is not None:
        steps.append(RandomCrop(crop))
    if flip:
        steps.append(RandomHorizontalFlip())
    if jitter is not None:
        steps.append(ColorJitter(*jitter))
    steps.append(Normalize(input_norm))
    return Compose(steps)


def eval_transform(input_norm: str = DEFAULT_INPUT_NORM) -> Compose:
    return Compose([ToTensor(), Normalize(input_norm)])

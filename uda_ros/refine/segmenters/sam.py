"""SAM / SAM2 / SAM2.1 / MobileSAM through Ultralytics (optional extra ``uda_ros[sam]``, AGPL-3.0).

The user names a local checkpoint file; nothing is ever downloaded:

* the file must exist (Ultralytics' loader would otherwise try to fetch a known asset name), and
  Ultralytics is imported with ``YOLO_OFFLINE=1`` so that it does not probe the network either;
* the architecture is chosen from the file name exactly as ``ultralytics.models.sam.build.build_sam``
  does (the name must end in ``sam_b.pt``, ``mobile_sam.pt``, ``sam2_t.pt``, ``sam2.1_l.pt``, ...);
  SAM2.1 differs from SAM2 only by ``sam2.1`` in the name;
* the file is read once, with ``torch.load(weights_only=True)`` (memory-mapped where the file allows):
  only plain tensors and containers pass. Those weights are handed to Ultralytics' builder, whose own
  loader (``build._load_checkpoint``, a full ``torch.load(weights_only=False)`` of the path) is
  replaced for the call: no unsafe load of the file happens at all. The builder is still called with
  the file name, because it selects the architecture from it (SAM2.1's three extra settings come
  from ``"sam2.1" in checkpoint``); the name is all it reads of it.

The image is encoded once per frame (``set_image``); prompts are then decoded in chunks, with
multi-mask output, keeping each prompt's highest-scoring mask, scaled back to the image size.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from uda_ros.errors import InputError
from uda_ros.frames import CameraIntrinsics
from uda_ros.refine.prompts import Prompts
from uda_ros.refine.segmenters.base import image_key

_INSTALL_HINT = "pip install uda_ros[sam]"


def _ultralytics_build():
    """ultralytics.models.sam.build, imported offline; InputError when the extra is not installed."""
    os.environ.setdefault("YOLO_OFFLINE", "1")  # read once at import: no DNS probing, no events
    os.environ.setdefault("YOLO_VERBOSE", "False")
    try:
        from ultralytics.models.sam import build
    except ImportError as exc:
        raise InputError(f"segmenter sam needs Ultralytics ({exc}); install it with: {_INSTALL_HINT}") from None
    return build


def load_sam_model(checkpoint: str | Path):
    """The Ultralytics SAM-family model of a local checkpoint file (eval mode, on the CPU)."""
    path = Path(checkpoint)
    if not path.is_file():
        raise InputError(f"{path}: SAM checkpoint file not found (weights are never downloaded)")
    build = _ultralytics_build()
    if "sam3" in path.name:
        raise InputError(f"{path}: SAM3 checkpoints are not supported; use SAM, SAM2, SAM2.1 or MobileSAM")
    builder = None
    for suffix, fn in build.sam_model_map.items():
        if path.name.endswith(suffix):
            builder = fn  # the same dispatch (last match wins) as build.build_sam
    if builder is None:
        names = ", ".join(build.sam_model_map)
        raise InputError(f"{path}: the file name must end in one of {names} (it selects the architecture)")
    state = _read_weights(path)
    if isinstance(state, dict) and isinstance(state.get("model"), dict):
        state = state["model"]  # SAM2 releases nest the state dict under "model", as Ultralytics handles it
    if not isinstance(state, dict):
        raise InputError(f"{path}: holds a {type(state).__name__}, not a state dict")

    def load_weights(model, checkpoint):  # stands in for build._load_checkpoint: the weights read above
        model.load_state_dict(state)
        return model

    original = build._load_checkpoint
    build._load_checkpoint = load_weights
    try:
        return builder(str(path))
    except (RuntimeError, KeyError) as exc:
        raise InputError(f"{path}: weights do not fit the architecture its name selects ({str(exc).splitlines()[0]})") from None
    finally:
        build._load_checkpoint = original


def _read_weights(path: Path):
    """The one load of a SAM checkpoint: torch.load(weights_only=True), memory-mapped where possible."""
    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except RuntimeError:
        try:  # legacy (non-zip) torch files cannot be memory-mapped
            return torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any failure means "not a safe weights file"
            raise InputError(f"{path}: not a weights-only torch checkpoint ({str(exc).splitlines()[0]})") from None
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"{path}: not a weights-only torch checkpoint ({str(exc).splitlines()[0]})") from None


class SamSegmenter:
    """Promptable segmentation with an Ultralytics SAM-family checkpoint (``--sam-checkpoint FILE``)."""

    name = "sam"

    def __init__(self, checkpoint: str | Path | None = None, device: str = "cpu", chunk: int = 16) -> None:
        if checkpoint is None:
            raise InputError("segmenter sam needs a checkpoint file (--sam-checkpoint FILE); nothing is downloaded")
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        model = load_sam_model(checkpoint)
        from ultralytics.models.sam.predict import Predictor, SAM2Predictor

        is_sam2 = "sam2" in Path(checkpoint).stem  # as ultralytics.models.sam.model.SAM decides
        cls = SAM2Predictor if is_sam2 else Predictor
        overrides = {"imgsz": 1024, "device": device, "verbose": False, "conf": 0.0, "save": False}
        try:
            self._predictor = cls(overrides=overrides)
            self._predictor.setup_model(model=model, verbose=False)
        except (RuntimeError, ValueError, AssertionError) as exc:
            raise InputError(f"segmenter sam: cannot use device {device!r} ({str(exc).splitlines()[0]})") from None
        self.chunk = chunk
        self._key: bytes | None = None

    def segment(
        self,
        rgb: np.ndarray,
        prompts: Prompts,
        *,
        depth: np.ndarray | None = None,
        intrinsics: CameraIntrinsics | None = None,
        instance_gt: np.ndarray | None = None,
    ) -> np.ndarray:
        h, w = rgb.shape[:2]
        n = len(prompts)
        out = np.zeros((n, h, w), dtype=bool)
        if n == 0:
            return out
        p = self._predictor
        key = image_key(rgb)
        if key != self._key:
            p.set_image(np.ascontiguousarray(rgb[..., ::-1]))  # Ultralytics expects OpenCV's BGR
            self._key = key
        for s in range(0, n, self.chunk):
            e = min(n, s + self.chunk)
            boxes = None if prompts.boxes is None else prompts.boxes[s:e]
            masks, info = p.inference_features(
                p.features, src_shape=(h, w), points=prompts.points[s:e], bboxes=boxes, multimask_output=True
            )
            if masks is None:
                continue
            k = masks.shape[0] // (e - s)  # masks per prompt (3 with multi-mask output)
            scores = info[:, 4].reshape(e - s, k)
            best = scores.argmax(dim=1)
            masks = masks.reshape(e - s, k, h, w)[np.arange(e - s), best.cpu().numpy()]
            out[s:e] = masks.cpu().numpy()
        return out

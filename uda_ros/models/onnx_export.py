"""ONNX export of a segmentation checkpoint: X.pt -> X.onnx beside it, the same network for ONNX Runtime or
TensorRT (docs/CONTRACT.md section 4: every deployed checkpoint of the node graph has one).

The graph has one input, INPUT_NAME: float32 (1, 3, H, W), the RGB image normalised as the checkpoint's
input_norm says (registry.normalize_images: RGB / 255, then minus input_mean over input_std), and one
output, OUTPUT_NAME: float32 (1, C, H, W), the logits in the checkpoint's class layout (C = 41: channel k is
NYU40 id k; C = 40: channel k is id k + 1; the label is the argmax over ids 1..40, registry.class_logits).
H x W is fixed: the checkpoint's input_size (the resolution it was trained at, which Predictor resizes
every frame to), else FALLBACK_SIZE; a caller resizes a frame to it and the logits back, as Predictor does.
H and W are not dynamic because torch.export of the backbone's TF-"SAME" padding, computed from the input
size, did not finish in 15 minutes with symbolic sizes. The file's metadata_props say the rest: "written_by"
(io/outputs.py's ONNX_MARK, by which a later export may replace the file), "model_name", "num_classes",
"input_norm", "input_mean", "input_std" (JSON lists, on the [0, 1] scale) and "input_size" ("WxH").
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from uda_ros.io.atomic import atomic_path
from uda_ros.io.outputs import ONNX_EXPORT, ONNX_MARK, owned_by
from uda_ros.models.registry import INPUT_MEAN, INPUT_STD, REFERENCE_INPUT_SIZE, input_norm_of, num_outputs

if TYPE_CHECKING:  # torch is imported when exporting, so that `uda-ros --help` stays fast
    from torch import nn

#: torch's dynamo exporter translates to this opset natively (its torchlib's); another one would be converted after.
OPSET = 18
INPUT_NAME = "image"
OUTPUT_NAME = "logits"
SUFFIX = ".onnx"
#: (width, height) of a checkpoint that stores no input_size (it runs at the frame size): the contract camera's.
FALLBACK_SIZE = REFERENCE_INPUT_SIZE


def onnx_path(checkpoint: str | os.PathLike) -> Path:
    """X.onnx beside X.pt."""
    return Path(checkpoint).with_suffix(SUFFIX)


def export_size(model: nn.Module, size: tuple[int, int] | None = None) -> tuple[int, int]:
    """(width, height) of the exported input: `size`, else the model's input_size, else FALLBACK_SIZE."""
    return tuple(size or getattr(model, "input_size", None) or FALLBACK_SIZE)


def metadata(model: nn.Module, size: tuple[int, int]) -> dict[str, str]:
    """The file's metadata_props (the module docstring)."""
    norm = input_norm_of(model)
    mean, std = (INPUT_MEAN, INPUT_STD) if norm == "imagenet" else ((0.0,) * 3, (1.0,) * 3)
    return {"written_by": ONNX_MARK, "model_name": str(getattr(model, "model_name", None)),
            "num_classes": str(num_outputs(model)), "input_norm": norm, "input_mean": json.dumps(list(mean)),
            "input_std": json.dumps(list(std)), "input_size": f"{size[0]}x{size[1]}"}


def export_model(model: nn.Module, out: str | os.PathLike, *, size: tuple[int, int] | None = None,
                 force: bool = False) -> Path:
    """Write `model` (a registry model, on the CPU) as ONNX to `out`, atomically: nothing is left at `out` when
    the export fails. What is there already is replaced only when an export wrote it, or with force."""
    import torch

    width, height = export_size(model, size)
    x = torch.zeros(1, 3, height, width)
    program = torch.onnx.export(model.eval(), (x,), dynamo=True, input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                                opset_version=OPSET, verbose=False)
    program.model.metadata_props.update(metadata(model, (width, height)))
    out = Path(out)
    with atomic_path(out, owned=owned_by(ONNX_EXPORT, force)) as tmp:
        program.save(tmp, external_data=False)  # one file: the weights inside, as atomic as the rest
    return out


def export_checkpoint(checkpoint: str | os.PathLike, out: str | os.PathLike | None = None, *,
                      size: tuple[int, int] | None = None, force: bool = False) -> Path:
    """Export a checkpoint file (any format load_checkpoint reads) to `out`, by default X.onnx beside it."""
    from uda_ros.models.checkpoint import load_checkpoint

    model, _ = load_checkpoint(checkpoint)
    return export_model(model, onnx_path(checkpoint) if out is None else out, size=size, force=force)


def export_beside(checkpoint: str | os.PathLike, warn: Callable[[str], None]) -> Path | None:
    """X.onnx beside the checkpoint X.pt; a failure is one `warn` line naming the checkpoint and why, and None.

    An X.onnx already there is replaced, or removed when the export fails: it may be of another network.
    """
    out = onnx_path(checkpoint)
    try:
        return export_checkpoint(checkpoint, out, force=True)
    except Exception as exc:  # noqa: BLE001 - the exporter raises many types; a missing export must not fail a round
        out.unlink(missing_ok=True)
        reason = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
        warn(f"{checkpoint}: no ONNX export beside it: {type(exc).__name__}: {reason}"[:1000])
        return None

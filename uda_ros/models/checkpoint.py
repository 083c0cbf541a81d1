"""Saving and loading model checkpoints, including the public formats DeepLabV3 weights circulate in.

Our format is a dict {"format", "model_name", "num_classes", "state_dict", "meta"} (plus "train_state"
while a training run is in progress, for resuming). load_checkpoint also accepts
  * a plain torchvision-style state dict ("backbone.*", "classifier.*"),
  * a PyTorch Lightning checkpoint: {"state_dict": ...} with keys prefixed "model." or "net.",
  * a torchvision-references checkpoint {"model": state_dict, ...}, "module."-prefixed (DataParallel)
    keys, and keys under any one wrapper name that all of them share.
Keys of an auxiliary head ("aux_classifier.*") are ignored: our models have none (the paper trains
without it). Files are always read with torch.load(weights_only=True), so a checkpoint can never run
code; one that pickles Python objects must be re-saved as a plain state dict.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import nn

from uda_ros.constants import NUM_CLASSES
from uda_ros.errors import InputError
from uda_ros.io.atomic import atomic_path
from uda_ros.models.registry import DEFAULT_MODEL, MODEL_NAMES, build_model

CHECKPOINT_FORMAT = 1
_IGNORED_PREFIXES = ("aux_classifier.",)
_WRAPPER_PREFIXES = ("model.", "net.", "module.")
_SAMPLE = 3  # keys named in an error message


def default_checkpoint_path() -> Path:
    """The committed source-trained model (see weights/MODEL_CARD.md)."""
    return Path(__file__).resolve().parent / "weights" / f"{DEFAULT_MODEL}_source.pt"


def load_default_model(device: str | torch.device = "cpu") -> tuple[nn.Module, dict]:
    """(model, meta) of the committed default checkpoint, in eval mode on `device`."""
    path = default_checkpoint_path()
    if not path.is_file():
        raise InputError(f"{path}: the default model is not installed; train one with `uda-ros pretrain --out {path}`")
    return load_checkpoint(path, DEFAULT_MODEL, device=device)


def save_checkpoint(
    model: nn.Module,
    path: str | os.PathLike,
    *,
    model_name: str,
    meta: dict,
    half: bool = False,
    train_state: dict | None = None,
    force: bool = False,
) -> Path:
    """Write `model` atomically. half stores parameters as float16 (buffers such as BatchNorm statistics
    stay float32: small running variances would lose their precision). meta must be JSON-like so that
    weights_only loading can read it back."""
    if model_name not in MODEL_NAMES:
        raise ValueError(f"unknown model {model_name!r}")
    # A JSON round trip fails early on objects weights_only=True could not load back, and turns str
    # subclasses (e.g. torch.__version__) and tuples into plain str and list.
    meta = json.loads(json.dumps(meta))
    if getattr(model, "input_size", None):
        meta["input_size"] = list(model.input_size)  # the resolution the network was trained at
    buffers = {name for name, _ in model.named_buffers()}
    state = {}
    for key, tensor in model.state_dict().items():
        tensor = tensor.detach().cpu()
        if half and key not in buffers and tensor.is_floating_point():
            tensor = tensor.half()
        state[key] = tensor.contiguous()
    payload: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "model_name": model_name,
        "num_classes": NUM_CLASSES,
        "state_dict": state,
        "meta": meta,
    }
    if train_state is not None:
        payload["train_state"] = train_state
    from uda_ros.io.outputs import CHECKPOINT, owned_by

    path = Path(path)
    # Replaces only a checkpoint of this project (unless force): never a user's other file or a directory.
    with atomic_path(path, owned=owned_by(CHECKPOINT, force)) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | os.PathLike) -> Any:
    """torch.load(weights_only=True) of `path`, with every failure as a one-line InputError."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such checkpoint file")
    if not path.is_file():
        raise InputError(f"{path}: is not a file (expected a PyTorch checkpoint)")
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the error below says what matters
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file; all mean the same to a user
        text = " ".join(str(exc).split())
        name = re.search(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) (\S+)", text)
        found = name.group(1) if name else _pickled_global(path)
        if found:
            raise InputError(
                f"{path}: holds pickled Python code or objects ({found}), refused for safety (checkpoints are read "
                "with torch.load(weights_only=True), which runs no code); re-save only its state_dict"
            ) from None
        # torch's messages for a damaged file (bad zip, unknown pickle opcode, KeyError) say nothing useful.
        raise InputError(
            f"{path}: not a readable PyTorch checkpoint (corrupt, truncated or another file type)"
        ) from None


_SAFE_MODULES = ("torch", "collections", "builtins", "_codecs", "numpy")


def _pickled_global(path: Path) -> str | None:
    """The first class or function outside torch's own that a pickle in `path` would import, else None.

    Parsed with pickletools (which decodes opcodes and runs nothing): a torch zip's data.pkl, or the
    pickles at the start of a plain or legacy-format file. Random bytes are no valid pickle: None.
    """
    import io
    import pickletools
    import zipfile

    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                name = next((n for n in z.namelist() if n.endswith("data.pkl")), None)
                data = z.read(name) if name else b""
        else:
            with open(path, "rb") as f:
                data = f.read(1 << 26)
    except (OSError, zipfile.BadZipFile, RuntimeError):
        return None
    stream = io.BytesIO(data)
    found = []
    try:
        for _ in range(4):  # a legacy torch file is several pickles in a row
            if stream.tell() >= len(data) or data[stream.tell()] != 0x80:
                break
            strings: list[str] = []
            for op, arg, _ in pickletools.genops(stream):
                if op.name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE", "BINUNICODE8"):
                    strings = (strings + [arg])[-2:]
                elif op.name in ("GLOBAL", "INST"):
                    found.append(arg.replace(" ", "."))
                elif op.name == "STACK_GLOBAL" and len(strings) == 2:
                    found.append(".".join(strings))
    except Exception:  # noqa: BLE001 - not a valid pickle (garbage, truncated): nothing to name
        if not found:
            return None
    foreign = [g for g in found if g.split(".")[0] not in _SAFE_MODULES]
    return foreign[0] if foreign else None


def _input_size(meta: dict, source: str) -> tuple[int, int] | None:
    """meta["input_size"]: the (width, height) the network was trained at, checked."""
    size = meta.get("input_size")
    if size is None or size == []:
        return None
    ok = (isinstance(size, (list, tuple)) and len(size) == 2
          and all(isinstance(v, int) and not isinstance(v, bool) and 16 <= v <= 4096 for v in size))
    if not ok:
        raise InputError(f"{source}: meta input_size is {size!r}, expected [width, height] in 16..4096")
    return int(size[0]), int(size[1])


def _unpack(obj: Any, source: str) -> tuple[dict[str, torch.Tensor], str | None, dict]:
    """(state dict, declared model name or None, meta) of a loaded checkpoint object."""
    if not isinstance(obj, dict):
        raise InputError(f"{source}: holds a {type(obj).__name__}, not a state dict or checkpoint dict")
    if isinstance(obj.get("state_dict"), dict):
        if obj.get("num_classes", NUM_CLASSES) != NUM_CLASSES:
            raise InputError(f"{source}: has {obj['num_classes']} classes, expected {NUM_CLASSES}")
        meta = obj.get("meta") or {}
        if not isinstance(meta, dict):
            raise InputError(f"{source}: meta is a {type(meta).__name__}, expected a dict")
        return obj["state_dict"], obj.get("model_name"), dict(meta)
    if isinstance(obj.get("model"), dict):  # torchvision references/segmentation/train.py
        return obj["model"], None, {}
    if obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        return obj, None, {}
    keys = ", ".join(map(str, list(obj)[:5]))
    raise InputError(f"{source}: no state dict found (top-level keys: {keys})")


def _candidates(state: dict[str, torch.Tensor]) -> list[dict[str, torch.Tensor]]:
    """The state dict and its sub-dicts under wrapper prefixes: Lightning's "model."/"net.",
    DataParallel's "module.", or any first name component that all keys share (a user's wrapper)."""
    found, frontier = [state], [state]
    for _ in range(2):  # e.g. "model.module." from a Lightning module around DataParallel
        nxt = []
        for sd in frontier:
            firsts = {k.split(".", 1)[0] for k in sd}
            shared = (f"{firsts.pop()}.",) if len(firsts) == 1 else ()
            for prefix in dict.fromkeys(_WRAPPER_PREFIXES + shared):
                sub = {k[len(prefix) :]: v for k, v in sd.items() if k.startswith(prefix)}
                if sub:
                    nxt.append(sub)
        found += nxt
        frontier = nxt
    return [{k: v for k, v in sd.items() if not k.startswith(_IGNORED_PREFIXES)} for sd in found]


def _match(state: dict[str, torch.Tensor], expected: dict[str, torch.Tensor]) -> tuple[int, str | None]:
    """(number of keys with equal shapes, reason why `state` does not fit `expected` or None)."""
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    common = [k for k in expected if k in state]
    wrong = [k for k in common if tuple(state[k].shape) != tuple(expected[k].shape)]
    score = len(common) - len(wrong)
    for k in wrong:
        have, want = tuple(state[k].shape), tuple(expected[k].shape)
        if want and want[0] == NUM_CLASSES and have[1:] == want[1:] and not missing and not unexpected:
            return score, f"has {have[0]} classes, expected {NUM_CLASSES} (tensor {k})"
    if not (missing or unexpected or wrong):
        return score, None
    parts = []
    if missing:
        parts.append(f"{len(missing)} of its {len(expected)} tensors are missing (e.g. {', '.join(missing[:_SAMPLE])})")
    if unexpected:
        parts.append(f"{len(unexpected)} are unexpected (e.g. {', '.join(unexpected[:_SAMPLE])})")
    if wrong:
        sample = ", ".join(f"{k} {tuple(state[k].shape)} vs {tuple(expected[k].shape)}" for k in wrong[:_SAMPLE])
        parts.append(f"{len(wrong)} have other shapes (e.g. {sample})")
    return score, "; ".join(parts)


def _fit(state: dict[str, torch.Tensor], expected: dict[str, torch.Tensor]) -> tuple[dict | None, int, str]:
    """The candidate of `state` that fits `expected`, else (None, best score, reason of the best)."""
    best_score, best_reason = -1, "no tensors"
    for candidate in _candidates(state):
        score, reason = _match(candidate, expected)
        if reason is None:
            return candidate, score, ""
        if score > best_score:
            best_score, best_reason = score, reason
    return None, best_score, best_reason


def _expected_state(model_name: str) -> dict[str, torch.Tensor]:
    with torch.device("meta"):  # shapes only: nothing is allocated or initialised
        return build_model(model_name, pretrained_backbone=False).state_dict()


def load_state_into(model: nn.Module, obj: Any, *, model_name: str, source: str = "state dict") -> dict:
    """Load a checkpoint object or state dict (any accepted format) into `model`; return its meta."""
    state, declared, meta = _unpack(obj, source)
    if declared is not None and declared != model_name:
        raise InputError(f"{source}: is a checkpoint of {declared}, expected {model_name}")
    fitted, _, reason = _fit(state, model.state_dict())
    if fitted is None:
        raise InputError(f"{source}: not a {model_name} checkpoint: {reason}")
    model.load_state_dict(fitted, strict=True)  # copy_ casts float16 checkpoints to the model's float32
    return meta


def load_checkpoint(
    path: str | os.PathLike, model_name: str | None = None, device: str | torch.device = "cpu"
) -> tuple[nn.Module, dict]:
    """(model in eval mode on `device`, meta) from a checkpoint file in any accepted format.

    Without model_name, our checkpoints name their model; for a foreign state dict the registry model
    whose tensor names and shapes it matches is used.
    """
    source = str(path)
    obj = read_checkpoint(path)
    state, declared, _ = _unpack(obj, source)
    if model_name is None:
        model_name = declared or _infer_model_name(state, source)
    elif model_name not in MODEL_NAMES:
        raise InputError(f"unknown model {model_name!r}; choose one of {', '.join(MODEL_NAMES)}")
    model = build_model(model_name, pretrained_backbone=False)
    meta = load_state_into(model, obj, model_name=model_name, source=source)
    # The network runs at the resolution it was trained at; Predictor and fine-tuning read this.
    model.input_size = _input_size(meta, source)
    return model.to(device).eval(), meta


def _infer_model_name(state: dict[str, torch.Tensor], source: str) -> str:
    best_name, best_score, best_reason = MODEL_NAMES[0], -1, ""
    for name in MODEL_NAMES:
        fitted, score, reason = _fit(state, _expected_state(name))
        if fitted is not None:
            return name
        if score > best_score:
            best_name, best_score, best_reason = name, score, reason
    raise InputError(f"{source}: matches none of {', '.join(MODEL_NAMES)}; closest is {best_name}: {best_reason}")

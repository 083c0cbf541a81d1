"""Saving and loading model checkpoints, including the public formats DeepLabV3 weights circulate in.

Our format is a dict {"format", "model_name", "num_classes", "state_dict", "meta"} (plus "train_state"
while a training run is in progress, for resuming); meta holds the class layout ("num_classes", 41
or 40) and the input normalisation ("input_norm") besides the training record. load_checkpoint also
accepts
  * the reference format, the paper's DeepLabV3-ResNet101 as its code saves it: a PyTorch Lightning
    checkpoint {"state_dict": ...} with every key prefixed "_model._model." (a LightningModule holding
    a wrapper holding torchvision's deeplabv3_resnet101(num_classes=40)), aux_classifier keys
    included. It is recognised by that key layout and defaults to "unit" input normalisation and
    320x240 input (models/registry.py);
  * a plain torchvision-style state dict ("backbone.*", "classifier.*"),
  * a PyTorch Lightning checkpoint: {"state_dict": ...} with keys prefixed "model." or "net.",
  * a torchvision-references checkpoint {"model": state_dict, ...}, "module."-prefixed (DataParallel)
    keys, and keys under any one wrapper name that all of them share.
The class layout (41 or 40 channels) is inferred from the weights; the input normalisation of a
foreign file cannot be, and comes from the caller (`--input-norm`). Keys of an auxiliary head
("aux_classifier.*") are ignored: our models have none (the paper trains without it). Files are
always read with torch.load(weights_only=True), so a checkpoint can never run code; one that pickles
Python objects must be re-saved as a plain state dict. save_model writes our format or the
reference format (`--save-format reference`), which loads in the paper's code.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch
from torch import nn

from uda_ros.errors import InputError
from uda_ros.io.atomic import atomic_path
from uda_ros.io.outputs import CHECKPOINT, owned_by
from uda_ros.models.checkpoint_format import CHECKPOINT_FORMAT, REFERENCE_PREFIX, is_reference_checkpoint
from uda_ros.models.registry import (
    CLASS_LAYOUTS,
    DEFAULT_INPUT_NORM,
    DEFAULT_MODEL,
    MODEL_NAMES,
    REFERENCE_CLASSES,
    REFERENCE_INPUT_SIZE,
    REFERENCE_MODEL,
    SAVE_FORMATS,
    build_model,
    check_input_norm,
    default_checkpoint_path,
    input_norm_of,
    num_outputs,
)

REFERENCE_INPUT_NORM = "unit"
_IGNORED_PREFIXES = ("aux_classifier.",)
_WRAPPER_PREFIXES = ("model.", "net.", "module.")
_SAMPLE = 3  # keys named in an error message



def load_default_model(device: str | torch.device = "cpu") -> tuple[nn.Module, dict]:
    """(model, meta) of the committed default checkpoint, in eval mode on `device`."""
    path = default_checkpoint_path()
    if not path.is_file():
        raise InputError(f"{path}: the default model is not installed; train one with `uda-ros pretrain --out {path}`")
    return load_checkpoint(path, DEFAULT_MODEL, device=device)


def load_source_model(
    model: str | os.PathLike | None, device: str | torch.device = "cpu"
) -> tuple[Path, nn.Module, dict]:
    """(path, model in eval mode on `device`, meta) of the checkpoint a run starts from: `model`, or the committed
    default when it is empty."""
    if not model:
        return (default_checkpoint_path(), *load_default_model(device))
    return (Path(model), *load_checkpoint(model, device=device))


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
    """Write `model` atomically in our format. half stores parameters as float16 (buffers such as
    BatchNorm statistics stay float32: small running variances would lose their precision). meta must
    be JSON-like so that weights_only loading can read it back; the model's class layout, input
    normalisation and input size are added to it."""
    if model_name not in MODEL_NAMES:
        raise ValueError(f"unknown model {model_name!r}")
    meta = _model_meta(model, meta)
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
        "num_classes": num_outputs(model),
        "state_dict": state,
        "meta": meta,
    }
    if train_state is not None:
        payload["train_state"] = train_state
    path = Path(path)
    # Replaces only a checkpoint of this project (unless force): never a user's other file or a directory.
    with atomic_path(path, owned=owned_by(CHECKPOINT, force)) as tmp:
        torch.save(payload, tmp)
    return path


def _model_meta(model: nn.Module, meta: dict) -> dict:
    # A JSON round trip fails early on objects weights_only=True could not load back, and turns str
    # subclasses (e.g. torch.__version__) and tuples into plain str and list.
    meta = json.loads(json.dumps(meta))
    if getattr(model, "input_size", None):
        meta["input_size"] = list(model.input_size)  # the resolution the network was trained at
    meta["num_classes"] = num_outputs(model)
    meta["input_norm"] = input_norm_of(model)
    return meta


def check_reference_format(model_name: str | None, num_classes: int, input_norm: str, source: str = "model") -> None:
    """InputError unless a model of this kind can be written in the reference format (the paper's
    code builds deeplabv3_resnet101(num_classes=40) and feeds it unit-normalised images)."""
    have = (model_name, num_classes, input_norm)
    want = (REFERENCE_MODEL, REFERENCE_CLASSES, REFERENCE_INPUT_NORM)
    if have != want:
        raise InputError(
            f"--save-format reference needs the paper's network ({want[0]}, {want[1]} classes, {want[2]} input); "
            f"{source} is {have[0]} with {have[1]} classes and {have[2]} input"
        )


def save_reference_checkpoint(model: nn.Module, path: str | os.PathLike, *, meta: dict, force: bool = False) -> Path:
    """Write `model` atomically in the reference (PyTorch Lightning) layout, so that the paper's code
    loads it: {"state_dict": {"_model._model." + key: tensor}, "epoch", "global_step"}, float32, no aux
    head (that code drops aux keys and loads into deeplabv3_resnet101(num_classes=40, aux_loss=None)).
    Our meta rides along under "uda_ros" (the paper's code reads only "state_dict")."""
    check_reference_format(getattr(model, "model_name", None), num_outputs(model), input_norm_of(model))
    state = {REFERENCE_PREFIX + k: v.detach().cpu().float().contiguous() for k, v in model.state_dict().items()}
    payload = {"state_dict": state, "epoch": 0, "global_step": 0, "uda_ros": _model_meta(model, meta)}
    path = Path(path)
    with atomic_path(path, owned=owned_by(CHECKPOINT, force)) as tmp:
        torch.save(payload, tmp)
    return path


def save_model(
    model: nn.Module, path: str | os.PathLike, *, model_name: str, meta: dict, save_format: str = "uda_ros",
    force: bool = False,
) -> Path:
    """save_checkpoint or save_reference_checkpoint, by `save_format` (one of SAVE_FORMATS)."""
    if save_format == "reference":
        return save_reference_checkpoint(model, path, meta=meta, force=force)
    if save_format != "uda_ros":
        raise InputError(f"unknown save format {save_format!r}; choose one of {', '.join(SAVE_FORMATS)}")
    return save_checkpoint(model, path, model_name=model_name, meta=meta, force=force)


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
                "with torch.load(weights_only=True), which runs no code); re-save only its state_dict, if you trust the file: "
                "torch.save({'state_dict': torch.load(OLD, weights_only=False)['state_dict']}, NEW)"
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


@dataclass
class _Unpacked:
    state: dict[str, torch.Tensor]
    model_name: str | None  # declared by our format
    num_classes: int | None  # declared by our format
    meta: dict
    format: str  # "uda_ros", "reference" or "foreign"


def _unpack(obj: Any, source: str) -> _Unpacked:
    """State dict, declarations and meta of a loaded checkpoint object."""
    if not isinstance(obj, dict):
        raise InputError(f"{source}: holds a {type(obj).__name__}, not a state dict or checkpoint dict")
    if isinstance(obj.get("state_dict"), dict):
        if is_reference_checkpoint(obj):
            meta = obj.get("uda_ros")  # our meta, when we wrote the file
            return _Unpacked(obj["state_dict"], None, None, dict(meta) if isinstance(meta, dict) else {}, "reference")
        declared = obj.get("num_classes")
        if declared is not None and declared not in CLASS_LAYOUTS:
            raise InputError(f"{source}: has {declared} classes, expected {' or '.join(map(str, CLASS_LAYOUTS))}")
        fmt = "uda_ros" if "format" in obj else "foreign"
        meta = obj.get("meta") or {}
        if not isinstance(meta, dict):
            raise InputError(f"{source}: meta is a {type(meta).__name__}, expected a dict")
        return _Unpacked(obj["state_dict"], obj.get("model_name"), declared, dict(meta), fmt)
    if isinstance(obj.get("model"), dict):  # torchvision references/segmentation/train.py
        return _Unpacked(obj["model"], None, None, {}, "foreign")
    if obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        return _Unpacked(obj, None, None, {}, "foreign")
    keys = ", ".join(map(str, list(obj)[:5]))
    raise InputError(f"{source}: no state dict found (top-level keys: {keys})")


def _candidates(state: dict[str, torch.Tensor]) -> list[dict[str, torch.Tensor]]:
    """The state dict and its sub-dicts under wrapper prefixes: Lightning's "model."/"net.",
    DataParallel's "module.", or any first name component that all keys share (a user's wrapper;
    twice for the reference format's "_model._model.")."""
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


def _match(
    state: dict[str, torch.Tensor], expected: dict[str, torch.Tensor], classes: str | None = None
) -> tuple[int, str | None]:
    """(number of keys with equal shapes, reason why `state` does not fit `expected` or None).

    classes: how the expected class count is named in a message (default: the expected tensor's).
    """
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    common = [k for k in expected if k in state]
    wrong = [k for k in common if tuple(state[k].shape) != tuple(expected[k].shape)]
    score = len(common) - len(wrong)
    for k in wrong:
        have, want = tuple(state[k].shape), tuple(expected[k].shape)
        if want and want[0] in CLASS_LAYOUTS and have[1:] == want[1:] and not missing and not unexpected:
            return score, f"has {have[0]} classes, expected {classes or want[0]} (tensor {k})"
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


def _fit(
    state: dict[str, torch.Tensor], expected: dict[str, torch.Tensor], classes: str | None = None
) -> tuple[dict | None, int, str]:
    """The candidate of `state` that fits `expected`, else (None, best score, reason of the best)."""
    best_score, best_reason = -1, "no tensors"
    for candidate in _candidates(state):
        score, reason = _match(candidate, expected, classes)
        if reason is None:
            return candidate, score, ""
        if score > best_score:
            best_score, best_reason = score, reason
    return None, best_score, best_reason


@lru_cache(maxsize=None)
def _expected_state(model_name: str, num_classes: int) -> dict[str, torch.Tensor]:
    with torch.device("meta"):  # shapes only: nothing is allocated or initialised
        return build_model(model_name, pretrained_backbone=False, num_classes=num_classes).state_dict()


def load_state_into(model: nn.Module, obj: Any, *, model_name: str, source: str = "state dict") -> dict:
    """Load a checkpoint object or state dict (any accepted format) into `model`; return its meta.

    The checkpoint must have the model's class layout (num_outputs(model) channels).
    """
    u = _unpack(obj, source)
    if u.model_name is not None and u.model_name != model_name:
        raise InputError(f"{source}: is a checkpoint of {u.model_name}, expected {model_name}")
    channels = num_outputs(model)
    if u.num_classes is not None and u.num_classes != channels:
        raise InputError(f"{source}: has {u.num_classes} classes, expected {channels}")
    fitted, _, reason = _fit(u.state, model.state_dict())
    if fitted is None:
        raise InputError(f"{source}: not a {model_name} checkpoint: {reason}")
    model.load_state_dict(fitted, strict=True)  # copy_ casts float16 checkpoints to the model's float32
    return u.meta


def _resolve(u: _Unpacked, model_name: str | None, source: str) -> tuple[str, int, dict[str, torch.Tensor]]:
    """(model name, class layout, fitting state dict) of a checkpoint: declared, else inferred from
    which registry model and layout its tensor names and shapes match."""
    names = [model_name or u.model_name] if (model_name or u.model_name) else list(MODEL_NAMES)
    if u.format == "reference" and model_name is None:
        names = [REFERENCE_MODEL] + [n for n in names if n != REFERENCE_MODEL]
    layouts = [u.num_classes] if u.num_classes is not None else list(CLASS_LAYOUTS)
    classes = " or ".join(map(str, layouts))
    best_name, best_score, best_reason = names[0], -1, ""
    for name in names:
        for channels in layouts:
            fitted, score, reason = _fit(u.state, _expected_state(name, channels), classes)
            if fitted is not None:
                return name, channels, fitted
            if score > best_score:
                best_name, best_score, best_reason = name, score, reason
    if len(names) == 1:
        raise InputError(f"{source}: not a {names[0]} checkpoint: {best_reason}")
    raise InputError(f"{source}: matches none of {', '.join(MODEL_NAMES)}; closest is {best_name}: {best_reason}")


def _empty_model(model_name: str, num_classes: int, input_norm: str) -> nn.Module:
    """build_model without the random initialisation (seconds for a ResNet-101) that a checkpoint
    overwrites anyway: built on the meta device, then given uninitialised CPU storage. Every tensor
    of these models is in its state dict, so a strict load_state_dict fills all of them."""
    with torch.device("meta"):
        model = build_model(model_name, pretrained_backbone=False, num_classes=num_classes, input_norm=input_norm)
    model = model.to_empty(device="cpu")
    in_state = set(model.state_dict())
    if any(k not in in_state for k, _ in model.named_buffers()):  # a non-persistent buffer: initialise properly
        model = build_model(model_name, pretrained_backbone=False, num_classes=num_classes, input_norm=input_norm)
    return model


def load_checkpoint(
    path: str | os.PathLike,
    model_name: str | None = None,
    device: str | torch.device = "cpu",
    *,
    input_norm: str | None = None,
) -> tuple[nn.Module, dict]:
    """(model in eval mode on `device`, meta) from a checkpoint file in any accepted format.

    Without model_name, our checkpoints name their model; for a foreign state dict the registry model
    whose tensor names and shapes it matches is used, with the class layout (41 or 40 channels) its
    classifier has. The input normalisation is the one stored in the meta, else `input_norm`, else
    "unit" for a reference-format file and "imagenet" for any other; an `input_norm` that contradicts
    the stored one is an InputError. The model carries model_name, num_classes, input_norm and
    input_size (the resolution it was trained at: stored, or 320x240 for a reference-format file).
    """
    source = str(path)
    obj = read_checkpoint(path)
    u = _unpack(obj, source)
    if model_name is not None and model_name not in MODEL_NAMES:
        raise InputError(f"unknown model {model_name!r}; choose one of {', '.join(MODEL_NAMES)}")
    if model_name is not None and u.model_name is not None and u.model_name != model_name:
        raise InputError(f"{source}: is a checkpoint of {u.model_name}, expected {model_name}")
    name, channels, fitted = _resolve(u, model_name, source)
    stored = u.meta.get("input_norm")
    if input_norm is not None:
        check_input_norm(input_norm)
        if stored is not None and stored != input_norm:
            raise InputError(f"{source}: was trained on {stored!r}-normalised input (stored in the checkpoint); "
                             f"--input-norm {input_norm} would feed it other images")
    default = REFERENCE_INPUT_NORM if u.format == "reference" else DEFAULT_INPUT_NORM
    model = _empty_model(name, channels, stored or input_norm or default)
    model.load_state_dict(fitted, strict=True)  # copy_ casts float16 checkpoints to the model's float32
    # The network runs at the resolution it was trained at; Predictor and fine-tuning read this.
    model.input_size = _input_size(u.meta, source) or (REFERENCE_INPUT_SIZE if u.format == "reference" else None)
    model.checkpoint_format = u.format
    return model.to(device).eval(), u.meta

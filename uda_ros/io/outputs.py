"""What a command may replace at --out (docs/CONTRACT.md section 3, "Outputs").

A command replaces only what this project wrote. Each kind of output carries a mark by which a
later run recognises it:

| kind        | written by                                  | recognised by                                                  |
|-------------|---------------------------------------------|----------------------------------------------------------------|
| bag         | `sim`, `scannet2bag`, bag_recorder_node     | a directory holding `.uda_ros_bag` (BagWriter writes it), or a `sim.json` with "sim_version" or a `scannet2bag.json` with "provenance" (bags written before the mark) |
| sequences   | `sim --sequences N` (N > 1)                 | a directory holding `.uda_ros_sequences`, or holding only seq<k> bags |
| run         | `adapt`, scripts/run_graph.sh               | a directory holding `report.json` or `.uda_ros_run` (written first, so a run that failed midway is recognised too) |
| checkpoint  | `pretrain` (save_checkpoint, save_reference_checkpoint) | a file that torch.load(weights_only=True) reads as a dict with a "state_dict" and this project's "format", or in the reference layout with this project's meta under "uda_ros" |
| ONNX export | `export-onnx`, the trainer node (models/onnx_export.py) | a file that onnx reads as a model whose metadata "written_by" is ONNX_MARK |
| table       | `table`                                     | a directory holding `table.md` (written before the plots), or only table files and run directories |

An absent path may always be written, and so may an empty directory where the output is a directory.
Anything else is refused before any work, with one line (InputError: exit 2), unless --force is
given. An --out equal to or inside an input, or one that holds an input, is refused even with --force.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from uda_ros import __version__
from uda_ros.errors import InputError
from uda_ros.io.atomic import is_partial_name
from uda_ros.models.checkpoint_format import written_here

BAG_MARKER = ".uda_ros_bag"
SEQUENCES_MARKER = ".uda_ros_sequences"
RUN_MARKER = ".uda_ros_run"
SIM_PROVENANCE = "sim.json"  # uda_ros.sim.generate.PROVENANCE_FILE (not imported: that module imports numpy)
SCANNET_PROVENANCE = "scannet2bag.json"  # uda_ros.io.scannet_convert.PROVENANCE_FILE
REPORT = "report.json"
ONNX_MARK = "uda_ros"  # an ONNX export's metadata "written_by" (models/onnx_export.py)
TABLE = "table.md"
_SEQ = re.compile(r"seq\d+")


def sequence_index(name: str) -> int | None:
    """k of a sequence bag's name seq<k>, else None."""
    return int(name[3:]) if _SEQ.fullmatch(name) else None


def entries(path: Path) -> list[Path]:
    """The entries of a directory, without the partial directories of interrupted writes."""
    try:
        return [p for p in path.iterdir() if not is_partial_name(p.name)]
    except OSError:
        return []


def is_bag(path: Path) -> bool:
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / BAG_MARKER).is_file():
        return True
    for name, key in ((SIM_PROVENANCE, "sim_version"), (SCANNET_PROVENANCE, "provenance")):
        try:
            if key in json.loads((path / name).read_text()):
                return True
        except (OSError, ValueError, TypeError):
            pass
    return False


def is_sequences(path: Path) -> bool:
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / SEQUENCES_MARKER).is_file():
        return True
    found = entries(path)
    return bool(found) and all(_SEQ.fullmatch(p.name) and is_bag(p) for p in found)


def is_run(path: Path) -> bool:
    path = Path(path)
    return path.is_dir() and ((path / REPORT).is_file() or (path / RUN_MARKER).is_file())


def is_checkpoint(path: Path) -> bool:
    path = Path(path)
    if not path.is_file() or not zipfile.is_zipfile(path):
        return False
    import torch  # here: every command checks its --out through this module, most never load a checkpoint

    try:
        obj = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # noqa: BLE001 - whatever it is, it is not a checkpoint this project can read
        return False
    return written_here(obj)


def is_onnx_export(path: Path) -> bool:
    path = Path(path)
    if not path.is_file():
        return False
    import onnx  # here, as torch above

    try:
        model = onnx.load(path, load_external_data=False)
    except Exception:  # noqa: BLE001 - whatever it is, it is not an export of this project
        return False
    return any(p.key == "written_by" and p.value == ONNX_MARK for p in model.metadata_props)


#: What `uda-ros table` writes into its directory (uda_ros.eval.table.TABLE_FILES).
TABLE_FILES = (TABLE, "pseudo_labels.png", "adapted.png", "scenes_pseudo_labels.png", "scenes_adapted.png")


def is_table(path: Path) -> bool:
    """A directory holding table.md, or holding only table files and run directories of this project
    (scripts/scannet_tables.sh keeps the runs of a table inside its directory, also before its first table)."""
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / TABLE).is_file():
        return True
    found = entries(path)

    def ours(p: Path) -> bool:
        return p.name in TABLE_FILES or is_run(p) or (p.is_dir() and bool(entries(p)) and all(is_run(q) for q in entries(p)))

    return bool(found) and all(ours(p) for p in found)


@dataclass(frozen=True)
class Kind:
    what: str  # "a bag directory", for messages
    directory: bool
    mark: str  # how it is recognised, for messages
    test: Callable[[Path], bool]


BAG = Kind("a bag directory", True, f"it has no {BAG_MARKER} or {SIM_PROVENANCE}", is_bag)
SEQUENCES = Kind("a directory of sim sequences", True, f"it has no {SEQUENCES_MARKER} and holds more than seq<k> bags",
                 is_sequences)
RUN = Kind("a run directory", True, f"it has no {REPORT} or {RUN_MARKER}", is_run)
CHECKPOINT = Kind("a checkpoint", False, "it is not a checkpoint that `uda-ros pretrain` writes", is_checkpoint)
ONNX_EXPORT = Kind("an ONNX export", False, "it is not an ONNX file that `uda-ros export-onnx` writes", is_onnx_export)
TABLE_DIR = Kind("a table directory", True, f"it has no {TABLE} and holds more than run directories", is_table)


def _empty_dir(path: Path) -> bool:
    return path.is_dir() and not path.is_symlink() and not entries(path)


def owned(path: str | os.PathLike, kinds: Kind | Iterable[Kind]) -> bool:
    """True when `path` may be replaced: absent, an empty directory (for directory kinds), or one of `kinds`."""
    path = Path(path)
    kinds = (kinds,) if isinstance(kinds, Kind) else tuple(kinds)
    if not os.path.lexists(path):
        return True
    if any(k.directory for k in kinds) and _empty_dir(path):
        return True
    return any(k.test(path) for k in kinds)


def owned_by(kinds: Kind | Iterable[Kind], force: bool = False) -> Callable[[Path], bool] | None:
    """The `owned` predicate for atomic_path (None with force: anything is replaced)."""
    return None if force else (lambda path: owned(path, kinds))


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def check_out(
    out: str | os.PathLike,
    kinds: Kind | Iterable[Kind],
    *,
    inputs: Iterable[str | os.PathLike | None] = (),
    force: bool = False,
    inputs_may_lie_inside: bool = False,
    option: str = "--out",
) -> Path:
    """Refuse (InputError, one line) an --out that this command must not write; call it before any work.

    `inputs`: every file or directory the command reads (None entries are skipped). An --out equal to
    or inside one of them is always refused, and so is an --out that holds one, unless
    inputs_may_lie_inside (a command that writes files into --out instead of replacing it whole).
    """
    out = Path(out)
    kinds = (kinds,) if isinstance(kinds, Kind) else tuple(kinds)
    real_out = Path(os.path.realpath(out))
    for inp in inputs:
        if inp is None:
            continue
        real_in = Path(os.path.realpath(inp))
        if real_out == real_in:
            raise InputError(f"{option} {out}: is the input {inp}; choose another {option} (refused even with --force)")
        if _inside(real_out, real_in):
            raise InputError(f"{option} {out}: lies inside the input {inp}; choose another {option} "
                             "(refused even with --force)")
        if not inputs_may_lie_inside and _inside(real_in, real_out):
            raise InputError(f"{option} {out}: holds the input {inp}, which replacing it would delete; choose another "
                             f"{option} (refused even with --force)")
    if force or owned(out, kinds):
        return out
    what = " or ".join(k.what for k in kinds)
    if out.is_dir() and not any(k.directory for k in kinds):
        problem = f"is a directory, not {what}"
    elif not out.is_dir() and all(k.directory for k in kinds):
        problem = f"is {'a broken symbolic link' if not out.exists() else 'a file'}, not {what}"
    else:
        problem = f"holds files this project did not write ({kinds[0].mark})"
    raise InputError(f"{option} {out}: {problem}; refusing to replace it (--force replaces it)")


def write_marker(directory: str | os.PathLike, marker: str, **info) -> Path:
    """The mark of this project's output (a small JSON file) in `directory`, written atomically."""
    path = Path(directory) / marker
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"written_by": "uda_ros", "version": __version__, **info}) + "\n")
    os.replace(tmp, path)
    return path

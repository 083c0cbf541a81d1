"""report.json "provenance": what made a run, so that a table can say which code and settings it holds.

    {"commit": "3b96879...", "dirty": false, "code": "<sha256>", "versions": {"uda_ros": .., "torch": ..},
     "host": "...", "argv": [...], "config": {section: {field: value}}, "inputs": {name: {"path", "sha256"}}}

"code" fingerprints what decides the numbers besides the inputs: the package's .py files, the shipped
config/uda_ros.yaml and the committed default weights; not the plan of the published tables
(PLAN_FILES), which chooses which runs are made, so that a change of plan keeps the runs it still names. The commit alone cannot: a dirty tree, or an
install outside a git checkout, has code no commit names. Two runs are the same experiment
(`same_run`) when code, config and inputs agree; commit, argv and host may differ (the same command in
another checkout, or a rerun after a documentation commit).

No ROS, no torch at import: the table tools read provenance without either.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import os
import platform
import subprocess
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

PACKAGE_DIR = Path(__file__).resolve().parents[1]
#: The published tables' plan and the command that runs it (package-relative): which runs, in what order,
#: never what a run computes.
PLAN_FILES = ("eval/published.py", "cli/tables.py")
#: Packages whose versions decide the numbers.
VERSIONED = ("uda_ros", "torch", "torchvision", "open3d")
#: What `same_run` compares; the rest (commit, dirty, versions, host, argv) is recorded, not compared.
COMPARED = ("code", "config", "inputs")
_CHUNK = 1 << 20


def jsonable(value: Any) -> Any:
    """A config value in JSON types: dataclasses as objects (dataclasses.asdict, so every field, also ones
    added later), paths as strings, tuples as lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):  # no git on this machine
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_state(root: Path) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout at root; (None, None) when root is not in a git checkout (an installed
    package) or git is missing. Dirty: a tracked file differs from the commit, or an untracked file that git
    does not ignore lies in the package or config/ (it may be imported or read)."""
    commit = _git(root, "rev-parse", "HEAD")
    # Only a checkout of this package names its code: a package installed inside some other repository
    # (a venv in a checkout's ignored .venv/) is not at that repository's top, or not tracked there.
    if commit is None or not _git(root, "ls-files", "--", "uda_ros/__init__.py"):
        return None, None
    status = _git(root, "status", "--porcelain", "--untracked-files=all", "--", "uda_ros", "config", "setup.py",
                  "setup.cfg")
    tracked = _git(root, "status", "--porcelain", "--untracked-files=no")
    return commit, bool(status) or bool(tracked)


def _hash_file(h, path: Path) -> None:
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)


def tree_fingerprint(paths: Iterable[Path], base: Path) -> str:
    """sha256 over the files' paths relative to base and their bytes, in sorted order."""
    h = hashlib.sha256()
    for path in sorted(Path(p) for p in paths):
        h.update(str(path.relative_to(base)).encode() + b"\0")
        _hash_file(h, path)
        h.update(b"\0")
    return h.hexdigest()


def code_files(package_dir: Path = PACKAGE_DIR) -> list[Path]:
    """The package's .py files but PLAN_FILES, the shipped node-graph config and the committed default weights."""
    plan = {package_dir / f for f in PLAN_FILES}
    files = [p for p in package_dir.rglob("*.py") if "__pycache__" not in p.parts and p not in plan]
    files += [p for p in (package_dir / "models" / "weights").glob("*.pt")]
    shipped = package_dir.parent / "config" / "uda_ros.yaml"
    if shipped.is_file():
        files.append(shipped)
    return files


def code_fingerprint(package_dir: Path = PACKAGE_DIR) -> str:
    return tree_fingerprint(code_files(package_dir), package_dir.parent)


@functools.lru_cache(maxsize=None)
def _input_digest(path: str, stamp: tuple) -> str:
    p = Path(path)
    files = [q for q in p.rglob("*") if q.is_file()] if p.is_dir() else [p]
    return tree_fingerprint(files, p if p.is_dir() else p.parent)


def input_fingerprint(path: str | os.PathLike) -> str | None:
    """sha256 of a file, or of a directory's files (a bag: metadata.yaml + .mcap); None when it is absent.
    Cached per process while the files' sizes and mtimes stay: a graph round hashes its bag once."""
    p = Path(path)
    if not p.exists():
        return None
    files = [q for q in p.rglob("*") if q.is_file()] if p.is_dir() else [p]
    stamp = tuple(sorted((str(q), q.stat().st_size, q.stat().st_mtime_ns) for q in files))
    return _input_digest(str(p.resolve()), stamp)


def _version(name: str) -> str | None:
    # open3d is also installed as open3d-cpu; a source checkout of uda_ros may not be installed at all.
    for dist in (name, f"{name}-cpu"):
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            pass
    if name == "uda_ros":
        from uda_ros import __version__

        return __version__
    return None


def versions() -> dict[str, str | None]:
    return {name: _version(name) for name in VERSIONED}


@functools.lru_cache(maxsize=1)
def _code_state() -> tuple[str | None, bool | None, str]:
    # Once per process: the code does not change under a running command, and a graph writes many rounds.
    commit, dirty = git_state(PACKAGE_DIR.parent)
    return commit, dirty, code_fingerprint()


def collect(config: Mapping[str, Any], inputs: Mapping[str, str | os.PathLike | None],
            argv: list[str] | None = None) -> dict[str, Any]:
    """The provenance object of a run (module doc). config: section -> dataclass or mapping of resolved
    settings; inputs: name -> file or directory read (None: not used)."""
    commit, dirty, code = _code_state()
    return {
        "commit": commit, "dirty": dirty, "code": code, "versions": versions(), "host": platform.node(),
        "python": platform.python_version(), "argv": list(sys.argv if argv is None else argv),
        "config": jsonable(config),
        "inputs": {name: {"path": os.fspath(p), "sha256": input_fingerprint(p)}
                   for name, p in inputs.items() if p is not None},
    }


def _comparable(prov: Mapping[str, Any]) -> dict[str, Any]:
    inputs = {k: (v or {}).get("sha256") for k, v in (prov.get("inputs") or {}).items()}
    return {"code": prov.get("code"), "config": prov.get("config"), "inputs": inputs}


def same_run(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None) -> bool:
    """True when two provenance objects describe the same experiment: code fingerprint, configuration and
    input contents agree (commit, argv, host and input paths may differ)."""
    return a is not None and b is not None and _comparable(a) == _comparable(b)


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"adapt.epochs": 10, ...}: nested settings as dotted keys (for printing differences)."""
    out: dict[str, Any] = {}
    for k, v in config.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def differences(configs: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Settings that differ between named configurations: dotted key -> {name: value} (absent: None)."""
    flat = {name: flatten(c) for name, c in configs.items()}
    keys = sorted(set().union(*(f.keys() for f in flat.values()))) if flat else []
    return {k: {name: f.get(k) for name, f in flat.items()} for k in keys
            if len({repr(f.get(k)) for f in flat.values()}) > 1}

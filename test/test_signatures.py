"""No function of the core (uda_ros/ but uda_ros/nodes/) takes more than 8 parameters (read with ast).

A long parameter list is grouped into small frozen dataclasses by meaning instead (e.g. pipeline/round.py's
ReportContext, RoundCheckpoints). Counted: positional and keyword-only parameters, less self/cls, *args and
**kwargs.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "uda_ros"
MAX_PARAMETERS = 8


def parameter_count(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    names = [a.arg for a in (*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs)]
    return len(names) - (names[:1] in (["self"], ["cls"]))


def long_signatures(root: Path) -> list[str]:
    """'path:line name (n parameters)' of every function under root, uda_ros/nodes/ left out, with too many."""
    found = []
    for path in sorted(root.rglob("*.py")):
        if path.relative_to(root).parts[0] == "nodes":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and parameter_count(node) > MAX_PARAMETERS:
                found.append(f"{path.relative_to(root.parent)}:{node.lineno} {node.name} "
                             f"({parameter_count(node)} parameters)")
    return found


def test_no_core_function_takes_more_than_eight_parameters():
    too_long = long_signatures(PACKAGE)
    assert not too_long, (f"more than {MAX_PARAMETERS} parameters (group them in a frozen dataclass): "
                          + "; ".join(too_long))


def test_the_check_finds_a_long_signature_and_skips_the_nodes(tmp_path):
    package = tmp_path / "uda_ros"
    (package / "nodes").mkdir(parents=True)
    long = "def f(a, b, c, d, e, f, g, h, *args, i, **kwargs):\n    pass\n"
    (package / "nodes" / "node.py").write_text(long)
    (package / "core.py").write_text("class C:\n    def m(self, a, b, c, d, e, f, g, h):\n        pass\n\n\n" + long)
    assert long_signatures(package) == ["uda_ros/core.py:6 f (9 parameters)"]

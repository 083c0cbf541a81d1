"""config/uda_ros.yaml written from the nodes' parameter dataclasses: each parameter under its description.

`python -m uda_ros.graph.params.yaml_file config/uda_ros.yaml` rewrites the file; test_config_defaults checks that
it is what this writes, so the YAML, the dataclasses and `ros2 param describe` say the same thing.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
import sys
import textwrap
from pathlib import Path
from typing import Any

import yaml

from uda_ros.io.atomic import atomic_path

#: node -> "module:class" of its parameters, in the order the file lists them.
SECTIONS = {
    "segmentation_node": "uda_ros.graph.params.segmentation:SegmentationParams",
    "mapping_node": "uda_ros.graph.params.mapping:MappingParams",
    "render_node": "uda_ros.graph.params.render:RenderParams",
    "refine_node": "uda_ros.graph.params.refine:RefineParams",
    "trainer_node": "uda_ros.graph.params.trainer:TrainerParams",
    "bag_player_node": "uda_ros.graph.params.bag_player:BagPlayerParams",
    "bag_recorder_node": "uda_ros.graph.params.bag_recorder:BagRecorderParams",
    "pose_relay_node": "uda_ros.graph.params.pose_relay:PoseRelayParams",
    "foxglove_bridge_node": "uda_ros.graph.params.foxglove_bridge:FoxgloveBridgeParams",
}
WIDTH = 120


def params_class(node: str) -> type:
    module, name = SECTIONS[node].split(":")
    return getattr(importlib.import_module(module), name)


def yaml_value(value: Any) -> str:
    """One value as the file writes it: flow style, quoted only where YAML needs it."""
    plain = list(value) if isinstance(value, tuple) else value
    return yaml.safe_dump([plain], default_flow_style=True, width=10**6).strip()[1:-1]


def section(node: str) -> str:
    """A node's section: the dataclass's docstring as its comment, each parameter under its description."""
    cls = params_class(node)
    lines = [f"{node}:"]
    doc = (cls.__doc__ or "").strip()
    if doc and not doc.startswith(cls.__name__ + "("):  # dataclass's generated signature is no description
        lines += [f"# {line}" for line in textwrap.wrap(" ".join(doc.split()), WIDTH - 2)]
    lines.append("  ros__parameters:")
    defaults = cls()
    for field in dataclasses.fields(cls):
        lines += [f"    # {line}" for line in textwrap.wrap(field.metadata["description"], WIDTH - 6)]
        # A long list goes on under its first element, as one would write it by hand (YAML folds it back).
        lines += textwrap.wrap(f"{field.name}: {yaml_value(getattr(defaults, field.name))}", WIDTH,
                               initial_indent="    ", subsequent_indent=" " * (len(field.name) + 7),
                               break_long_words=False, break_on_hyphens=False)
    return "\n".join(lines) + "\n"


def sections_of(text: str) -> dict[str, str]:
    """{top-level key: its block, comment lines before it included} of a YAML file written like config/uda_ros.yaml."""
    blocks: dict[str, str] = {}
    for block in re.split(r"\n\n+", text.strip("\n")):
        if (m := re.search(r"^([a-z_]+):", block, re.M)) is not None:
            blocks[m.group(1)] = block + "\n"
    return blocks


def rewrite(path: Path) -> None:
    """The file with every section named in SECTIONS written anew (the others kept as they are)."""
    text = path.read_text()
    for node, block in sections_of(text).items():
        if node in SECTIONS:
            text = text.replace(block, section(node))
    with atomic_path(path) as tmp:
        tmp.write_text(text)


if __name__ == "__main__":
    rewrite(Path(sys.argv[1]))

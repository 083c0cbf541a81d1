"""Node parameters: declared with their descriptions from the configs' dataclasses, one home per default."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, TypeVar

from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import ParameterDescriptor

from uda_ros.errors import InputError

P = TypeVar("P")


def declare(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare a parameter with its description; returns its value (from the command line or a YAML file)."""
    descriptor = ParameterDescriptor(description=description)
    if isinstance(default, list) and not default:
        # An empty list has no element type to infer; all list parameters here are string lists.
        descriptor.type = Parameter.Type.STRING_ARRAY.value
        return list(node.declare_parameter(name, Parameter.Type.STRING_ARRAY, descriptor).value or [])
    value = node.declare_parameter(name, default, descriptor).value
    # An empty list given on the command line or in YAML (`[]`) arrives untyped, as no value.
    return list(value or []) if isinstance(default, list) else value


def declare_field(node: Node, name: str, default: Any, description: str) -> Any:
    """A dataclass field as a parameter: its value typed like the default (a tuple for a list, a Path or None for a
    path field, given as a string with "" for none)."""
    if default is None or isinstance(default, Path):
        value = declare(node, name, "" if default is None else str(default), description)
        return Path(value) if value else None
    if isinstance(default, tuple):
        return tuple(declare(node, name, list(default), description))
    return declare(node, name, default, description)


def declare_params(node: Node, params_cls: type[P]) -> P:
    """Every field of a node's parameter dataclass (uda_ros.graph.params) as a parameter with its description;
    the dataclass made from the values given (command line, YAML) checks them: InputError naming the bad one."""
    values = {f.name: declare_field(node, f.name, f.default, f.metadata["description"])
              for f in dataclasses.fields(params_cls)}
    try:
        return params_cls(**values)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def set_torch_threads(threads: int) -> None:
    """torch's intra-op threads from a node's torch_threads parameter; 0 keeps torch's default."""
    if threads > 0:
        import torch

        torch.set_num_threads(threads)

"""Every node's parameters as one frozen dataclass: each default and its description (the field's metadata) in one
place, ROS-free. The node declares them from it (nodes/parameters.declare_params, so `ros2 param describe` says the
same), and config/uda_ros.yaml is written from the same dataclasses, the descriptions as its comments
(uda_ros.graph.params.yaml_file).

Defaults that belong to a method config (RoundConfig, RenderConfig, FaultConfig, AdaptConfig, ...) are read from it
here, so each default keeps its one home.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from uda_ros.graph.faults import PARAMETERS as FAULT_PARAMETERS
from uda_ros.graph.faults import FaultConfig

QOS_RELIABILITY = ("reliable", "best_effort")
#: Every node's run_dir default: where a node started by hand, without `uda-ros graph`, keeps its state.
RUN_DIR = "runs/graph"


def param(default: Any, description: str) -> Any:
    """A parameter field: its default (immutable: a tuple for a list parameter) and what `ros2 param describe` says."""
    if isinstance(default, (list, dict, set)):
        raise TypeError(f"a parameter's default is immutable (a tuple for a list), got {default!r}")
    return dataclasses.field(default=default, metadata={"description": description})


def descriptions(cls: type) -> dict[str, str]:
    """{parameter: description} of a node's parameter dataclass, in declaration order."""
    return {f.name: f.metadata["description"] for f in dataclasses.fields(cls)}


@dataclass(frozen=True)
class NodeParams:
    """The root of every node's parameters: construction runs each class's `check` along the MRO, so a mixin's
    rules hold wherever it is mixed in; a bad value raises ValueError naming the parameter."""

    def __post_init__(self) -> None:
        for klass in reversed(type(self).__mro__):
            if (check := klass.__dict__.get("check")) is not None:
                check(self)


@dataclass(frozen=True)
class StreamParams(NodeParams):
    """What every node with per-frame subscriptions has."""

    qos_depth: int = param(10, "subscription queue depth")
    qos_reliability: str = param("reliable", "reliable or best_effort (for camera drivers that publish best effort)")
    log_period_s: float = param(10.0, "seconds between progress lines")

    def check(self) -> None:
        if self.qos_reliability not in QOS_RELIABILITY:
            raise ValueError(f"qos_reliability must be reliable or best_effort, got {self.qos_reliability!r}")
        if self.qos_depth < 1:
            raise ValueError(f"qos_depth must be at least 1, got {self.qos_depth}")
        if self.log_period_s <= 0:
            raise ValueError(f"log_period_s must be positive, got {self.log_period_s}")


@dataclass(frozen=True)
class TimeJumpParams(NodeParams):
    """The nodes that keep state across frames: what a backward time jump does to it."""

    on_time_jump: str = param(FaultConfig.on_time_jump, FAULT_PARAMETERS["on_time_jump"])

    def check(self) -> None:
        self.faults  # noqa: B018 - FaultConfig checks the value

    @property
    def faults(self) -> FaultConfig:
        return FaultConfig(**{name: getattr(self, name) for name in FAULT_PARAMETERS if hasattr(self, name)})


@dataclass(frozen=True)
class FaultParams(TimeJumpParams):
    """The stages that watch themselves for stalls, too."""

    stall_s: float = param(FaultConfig.stall_s, FAULT_PARAMETERS["stall_s"])

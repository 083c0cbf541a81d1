"""config/uda_ros.yaml equals the defaults the nodes declare, which come from the configs (one home each)."""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NODE_CLASSES = {"segmentation_node": "SegmentationNode", "mapping_node": "MappingNode", "render_node": "RenderNode",
                "refine_node": "RefineNode", "trainer_node": "TrainerNode", "bag_player_node": "BagPlayerNode",
                "bag_recorder_node": "BagRecorderNode", "pose_relay_node": "PoseRelayNode",
                "foxglove_bridge_node": "FoxgloveBridgeNode"}

#: What rclpy declares on every node.
ROS_PARAMETERS = {"use_sim_time", "start_type_description_service"}


def test_launcher_section_equals_the_launcher_defaults():
    from uda_ros.graph.launcher import LAUNCHER_SECTION, LauncherParams

    params = yaml.safe_load((ROOT / "config" / "uda_ros.yaml").read_text())[LAUNCHER_SECTION]["ros__parameters"]
    defaults = LauncherParams()
    assert sorted(params) == sorted(f.name for f in dataclasses.fields(LauncherParams)), "every setting, once"
    assert LauncherParams.from_file(ROOT / "config" / "uda_ros.yaml") == defaults
    for name, value in params.items():
        assert value == (list(getattr(defaults, name)) if isinstance(value, list) else getattr(defaults, name)), name


def test_yaml_sections_are_written_from_the_parameter_dataclasses():
    """Each parameter under its description, as uda_ros.graph.params.yaml_file writes it: the YAML's comments, the
    dataclasses and `ros2 param describe` say the same thing."""
    from uda_ros.graph.params.yaml_file import SECTIONS, section, sections_of

    blocks = sections_of((ROOT / "config" / "uda_ros.yaml").read_text())
    for node in SECTIONS:
        assert blocks[node] == section(node), (
            f"config/uda_ros.yaml: {node} is not what its dataclass says; run "
            "`python -m uda_ros.graph.params.yaml_file config/uda_ros.yaml`")


def test_a_parameter_dataclass_refuses_bad_values_naming_them():
    from uda_ros.graph.params.pose_relay import PoseRelayParams

    with pytest.raises(ValueError, match="^qos_reliability must be reliable or best_effort, got 'sometimes'$"):
        PoseRelayParams(qos_reliability="sometimes")
    with pytest.raises(ValueError, match="^input_type must be one of odometry, pose_stamped, got 'gps'$"):
        PoseRelayParams(input_type="gps")
    with pytest.raises(TypeError, match="immutable"):
        from uda_ros.graph.params import param

        param([1, 2], "a list default would be shared by every instance")


def test_trainer_parameters_are_the_method_config_defaults():
    from uda_ros.pipeline.config import AdaptConfig

    trainer = yaml.safe_load((ROOT / "config" / "uda_ros.yaml").read_text())["trainer_node"]["ros__parameters"]
    defaults = AdaptConfig().to_dict()
    from uda_ros.graph.params.trainer import PARAMETERS

    assert set(PARAMETERS) <= set(trainer), "every method setting of the trainer is in config/uda_ros.yaml"
    assert {k: trainer[k] for k in PARAMETERS} == {k: defaults[k] for k in PARAMETERS}


@pytest.mark.ros
def test_yaml_equals_every_nodes_declared_defaults(tmp_path, sim_bag):
    """Each node is made in-process with no parameter file; every value in the YAML must be its default.

    Only the paths a node cannot start without (run_dir, bag, output) and the bridge's port (a free one)
    are given, and not compared.
    """
    import rclpy

    from uda_ros.graph.launcher import LAUNCHER_SECTION
    from uda_ros.graph.params import descriptions
    from uda_ros.graph.params.yaml_file import SECTIONS, params_class

    params = yaml.safe_load((ROOT / "config" / "uda_ros.yaml").read_text())
    assert set(params) == {*NODE_CLASSES, LAUNCHER_SECTION}, "config/uda_ros.yaml: a section per node, the launcher's"
    given = {"run_dir": str(tmp_path / "run"), "bag": str(sim_bag), "output": str(tmp_path / "rec"), "port": "0"}
    args = ["--ros-args", *[x for k, v in given.items() for x in ("-p", f"{k}:={v}")]]
    rclpy.init(args=args)
    try:
        for name, cls in NODE_CLASSES.items():
            node = getattr(importlib.import_module(f"uda_ros.nodes.{name}"), cls)()
            try:
                declared = {k: p.value for k, p in node._parameters.items()}
                for key, value in params[name]["ros__parameters"].items():
                    if key in given:
                        continue
                    assert key in declared, f"{name} declares no parameter {key}"
                    got = list(declared[key] or []) if isinstance(value, list) else declared[key]
                    assert got == value, f"{name}.{key}: YAML {value!r}, declared default {got!r}"
                if name in SECTIONS:  # what `ros2 param describe` says is the dataclass's description
                    ours = set(declared) - ROS_PARAMETERS
                    assert {k: node.describe_parameter(k).description for k in ours} == \
                        descriptions(params_class(name)), name
            finally:
                if hasattr(node, "close"):
                    node.close()
                node.destroy_node()
    finally:
        rclpy.shutdown()

"""What an installed package (colcon / pip) carries: config/, the ament marker, every node, every ROS dependency."""

from __future__ import annotations

import re
import runpy
import xml.etree.ElementTree as ET
from pathlib import Path

import setuptools

ROOT = Path(__file__).resolve().parents[1]


def setup_kwargs(monkeypatch) -> dict:
    """setup.py's arguments, without running setuptools."""
    captured: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(ROOT)
    runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    return captured


def test_setup_installs_config_the_ament_marker_and_every_node(monkeypatch):
    kwargs = setup_kwargs(monkeypatch)
    data = dict(kwargs["data_files"])
    assert data["share/ament_index/resource_index/packages"] == ["resource/uda_ros"]
    assert (ROOT / "resource" / "uda_ros").is_file()
    assert sorted(data["share/uda_ros/config"]) == sorted(f"config/{p.name}" for p in (ROOT / "config").iterdir()
                                                          if p.is_file())
    assert {"config/uda_ros.yaml", "config/foxglove_layout.json"} <= set(data["share/uda_ros/config"])
    assert data["share/uda_ros"] == ["package.xml"]
    scripts = {line.split(" = ")[0]: line.split(" = ")[1] for line in kwargs["entry_points"]["console_scripts"]}
    nodes = sorted(p.stem for p in (ROOT / "uda_ros" / "nodes").glob("*_node.py"))
    assert {n: scripts.get(n) for n in nodes} == {n: f"uda_ros.nodes.{n}:main" for n in nodes}


def test_package_xml_declares_every_ros_package_the_code_uses():
    declared = {e.text for tag in ("depend", "exec_depend") for e in ET.parse(ROOT / "package.xml").getroot().iter(tag)}
    used = set()
    for path in (ROOT / "uda_ros").rglob("*.py"):
        text = path.read_text()
        used |= set(re.findall(r"^\s*(?:from|import) (rclpy|rcl_interfaces|\w+_(?:msgs|srvs|interfaces))\b", text, re.M))
        used |= set(re.findall(r"[\"'](\w+_(?:msgs|srvs|interfaces))/(?:msg|srv)/\w+[\"']", text))
    assert {"rclpy", "nav_msgs", "visualization_msgs", "rcl_interfaces"} <= used  # the scan finds them
    assert used <= declared, f"package.xml lacks {sorted(used - declared)}"

from pathlib import Path

from setuptools import find_packages, setup

package_name = "uda_ros"
HERE = Path(__file__).resolve().parent

NODES: dict[str, str] = {n: f"uda_ros.nodes.{n}:main" for n in ("segmentation_node", "mapping_node", "render_node", "refine_node", "trainer_node", "bag_player_node", "bag_recorder_node", "foxglove_bridge_node", "pose_relay_node")}  # ROS 2 node executables: name -> "module:main"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={"uda_ros": ["models/weights/*.pt", "models/weights/*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The node parameters and the Foxglove layout, where `ros2 pkg prefix uda_ros`/share/uda_ros/config finds them.
        ("share/" + package_name + "/config", sorted(str(p.relative_to(HERE)) for p in (HERE / "config").iterdir() if p.is_file())),
    ],
    install_requires=["setuptools"],
    extras_require={"sam": ["ultralytics>=8.3"]},
    zip_safe=True,
    maintainer="uda_ros developers",
    maintainer_email="uda-ros@example.org",
    description="Instance-guided unsupervised domain adaptation of semantic segmentation for ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    python_requires=">=3.10",
    entry_points={
        "console_scripts": ["uda-ros = uda_ros.cli.main:main"]
        + [f"{name} = {target}" for name, target in NODES.items()],
    },
)

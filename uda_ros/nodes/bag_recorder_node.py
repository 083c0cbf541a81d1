"""Bag recorder node: chosen topics into an MCAP rosbag2 directory, atomically on close.

Messages are written as they arrive on the wire (serialized CDR, no decoding), with the receive
time as log time, like `ros2 bag record`. Topics are subscribed once the graph advertises them
(checked every second), with the advertised type. The bag is written into a temporary sibling
directory and renamed to `output` when the node shuts down cleanly (SIGINT/SIGTERM); a killed
recorder leaves only the temporary ".<name>.*.partial" directory, never a bag that looks complete.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from rclpy.node import Node
from rosbags.rosbag2 import StoragePlugin, Writer

from uda_ros.constants import (TOPIC_MODEL_UPDATE, TOPIC_MULTIVIEW, TOPIC_PREDICTION, TOPIC_REFINED_GRID,
                               TOPIC_REFINED_INFORMED)
from uda_ros.errors import InputError
from uda_ros.io import image_codec as codec
from uda_ros.io.atomic import atomic_path
from uda_ros.io.outputs import BAG_MARKER, write_marker
from uda_ros.io.bag_writer import BAG_VERSION
from uda_ros.nodes import ros_convert as rc

DEFAULT_TOPICS = [TOPIC_PREDICTION, TOPIC_MULTIVIEW, TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED, TOPIC_MODEL_UPDATE]


class BagRecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("bag_recorder_node")
        p = lambda name, default, text: rc.declare(self, name, default, text)  # noqa: E731
        output = p("output", "", "rosbag2 directory to write (must not exist yet)")
        self.wanted = p("topics", DEFAULT_TOPICS, "topics to record")
        depth = p("qos_depth", 1000, "subscription queue depth (recording should not lose messages)")
        if not output:
            raise InputError("parameter output is required (output:=BAGDIR)")
        self.output = Path(output)
        if self.output.exists():
            raise InputError(f"{self.output}: already exists; choose a new bag directory")
        self.counts: dict[str, int] = {}
        self._connections: dict = {}
        self._stack = contextlib.ExitStack()
        tmp = self._tmp = self._stack.enter_context(atomic_path(self.output, overwrite=False))
        self._writer = Writer(tmp, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._qos = rc.stream_qos(depth)
        self._warn = rc.WarnOnce(self)
        self._discover()
        self.create_timer(1.0, self._discover)
        self.create_timer(10.0, self._report)

    def _discover(self) -> None:
        advertised = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self._connections or topic not in advertised:
                continue
            msgtype = advertised[topic][0]
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=codec.typestore())
            self.counts[topic] = 0
            self.create_subscription(rc.ros_type(msgtype), topic, rc.guarded(self, self._warn, topic, self._on_message(topic)),
                                     self._qos, raw=True)
            self.get_logger().info(f"recording {topic} ({msgtype})")

    def _on_message(self, topic: str):
        def take(raw: bytes) -> None:
            if self._writer is not None:
                self._writer.write(self._connections[topic], self.get_clock().now().nanoseconds, raw)
                self.counts[topic] += 1
        return take

    def _report(self) -> None:
        self.get_logger().info("recorded " + (", ".join(f"{t} {n}" for t, n in self.counts.items()) or "nothing yet"))

    def close(self) -> None:
        writer, self._writer = self._writer, None
        writer.close()
        write_marker(self._tmp, BAG_MARKER, kind="bag")
        self._stack.close()
        self.get_logger().info(f"{self.output}: {sum(self.counts.values())} messages")


def main(args: list[str] | None = None) -> None:
    rc.run(BagRecorderNode, args)


if __name__ == "__main__":
    main()

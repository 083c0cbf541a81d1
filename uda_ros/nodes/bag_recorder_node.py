"""Bag recorder node: chosen topics into an MCAP rosbag2 directory, atomically on close.

Messages are written as they arrive on the wire (serialized CDR, no decoding), with the receive
time as log time, like `ros2 bag record`. Topics are subscribed once a publisher offers them
(checked every second), with the advertised type, and like `ros2 bag record` with the QoS the
publishers offer (reliable only when they all are, transient local only when they all are, so a
latched topic's last message is recorded even when it was published before the recorder joined);
the offered profiles go into the bag's metadata, so a replay publishes latched topics latched.
Metadata version 9 (Jazzy); `compression:=zstd` compresses the MCAP chunks. The bag is written into a temporary sibling
directory and renamed to `output` when the node shuts down cleanly (SIGINT/SIGTERM); a killed
recorder leaves only the temporary ".<name>.*.partial" directory, never a bag that looks complete.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from uda_ros.errors import InputError
from uda_ros.graph.params.bag_recorder import BagRecorderParams
from uda_ros.io import image_codec as codec
from uda_ros.io.atomic import atomic_path
from uda_ros.io.bag_writer import Rosbag2Writer
from uda_ros.io.outputs import BAG_MARKER, write_marker
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import run


def _time(duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def bag_qos(profile: QoSProfile) -> Qos:
    """An offered rclpy QoS profile as rosbags writes it into the metadata (same policy names as rmw's)."""
    return Qos(QosHistory[profile.history.name], profile.depth, QosReliability[profile.reliability.name],
               QosDurability[profile.durability.name], _time(profile.deadline), _time(profile.lifespan),
               QosLiveliness[profile.liveliness.name], _time(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """What `ros2 bag record` subscribes with: the strongest policies every publisher offers."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class BagRecorderNode(UdaNode[BagRecorderParams]):
    #: Seconds the node goes on recording after SIGINT/SIGTERM (run): messages sent just before the graph
    #: stopped (the last model update) may still wait in the queue behind a burst of label images.
    drain_s = 1.0

    def __init__(self) -> None:
        super().__init__("bag_recorder_node", BagRecorderParams)
        if not self.params.output:
            raise InputError("parameter output is required (output:=BAGDIR)")
        self.output = Path(self.params.output)
        if self.output.exists():
            raise InputError(f"{self.output}: already exists; choose a new bag directory")
        self.counts: dict[str, int] = {}
        self._connections: dict = {}
        self._stack = contextlib.ExitStack()
        tmp = self._tmp = self._stack.enter_context(atomic_path(self.output, overwrite=False))
        self._writer = Rosbag2Writer(tmp, self.params.compression)
        self._writer.open()
        self._discover()
        self.create_timer(1.0, self._discover)
        self.create_timer(10.0, self._report)

    def _discover(self) -> None:
        advertised = dict(self.get_topic_names_and_types())
        for topic in self.params.topics:
            if topic in self._connections or topic not in advertised:
                continue
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # only subscribers so far: no QoS to record with yet
            msgtype = advertised[topic][0]
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=codec.typestore(), offered_qos_profiles=[bag_qos(q) for q in offered])
            self.counts[topic] = 0
            qos = subscription_qos(offered, self.params.qos_depth)
            self.subscribe(msgtype, topic, self._on_message(topic), qos)
            self.get_logger().info(f"recording {topic} ({msgtype}, {qos.reliability.name.lower()}, "
                                   f"{qos.durability.name.lower()})")

    def _on_message(self, topic: str):
        def take(raw: bytes) -> None:
            if self._writer is not None:
                self._writer.write(self._connections[topic], self.get_clock().now().nanoseconds, raw)
                self.counts[topic] += 1
        return take

    def _report(self) -> None:
        self.get_logger().info("recorded " + (", ".join(f"{t} {n}" for t, n in self.counts.items()) or "nothing yet"))

    def close(self) -> None:
        super().close()
        writer, self._writer = self._writer, None
        writer.close()
        write_marker(self._tmp, BAG_MARKER, kind="bag")
        self._stack.close()
        self.get_logger().info(f"{self.output}: {sum(self.counts.values())} messages")


def main(args: list[str] | None = None) -> None:
    run(BagRecorderNode, args)


if __name__ == "__main__":
    main()

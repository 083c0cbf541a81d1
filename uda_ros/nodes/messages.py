"""ROS 2 messages <-> numpy for the nodes, through uda_ros.io.image_codec, and the QoS profiles they use.

Nodes subscribe and publish serialized messages (rclpy raw=True / publish(bytes)): the CDR bytes on
the wire are exactly what rosbags reads and writes, so image_codec's decoders and encoders (the
same ones the bag reader and writer use) serve the live topics too, with no second conversion
path and no per-pixel Python. A message that does not decode, or decodes to something invalid,
raises InputError naming the topic; runtime.guarded() turns that into a throttled warning and the
message is skipped, so no bad message stops a node.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from uda_ros.constants import colorize, instance_colors
from uda_ros.errors import InputError
from uda_ros.graph import color_topic, rounds
from uda_ros.graph.params import QOS_RELIABILITY
from uda_ros.graph.transfer import ChunkHeader, split
from uda_ros.io import image_codec as codec


Msg = codec.Msg
HEADER = "std_msgs/msg/Header"
MARKER = "visualization_msgs/msg/Marker"
TRIGGER = "std_srvs/srv/Trigger"
CHUNK = "std_msgs/msg/UInt8MultiArray"


def ros_type(msgtype: str) -> type:
    """The rclpy message class of a type name such as "sensor_msgs/msg/Image"."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def decode(raw: bytes, msgtype: str, topic: str) -> Msg:
    """Serialized message from a raw subscription -> rosbags message (what image_codec decodes)."""
    try:
        return codec.deserialize(raw, msgtype)
    except Exception as exc:  # noqa: BLE001 - truncated or foreign bytes raise assorted errors
        raise InputError(f"{topic}: not a valid {msgtype} message ({type(exc).__name__}: {exc})") from None


def encode(msg: Msg) -> bytes:
    """rosbags message (what image_codec encodes) -> bytes for Publisher.publish."""
    return bytes(codec.serialize(msg))


def stamp_of(msg: Msg) -> int:
    """header.stamp of a message in nanoseconds, or the stamp of a std_msgs/Header itself."""
    stamp = getattr(msg, "header", msg).stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_header(stamp_ns: int, frame_id: str) -> bytes:
    """A std_msgs/Header message: the graph's acknowledgements and keyframe announcements."""
    return encode(codec.header(stamp_ns, frame_id))


def string(text: str) -> bytes:
    return encode(codec.encode_string(text))


def mesh_marker(vertices: np.ndarray, labels: np.ndarray, stamp_ns: int, frame_id: str, *, ns: str = "semantic_map",
                by_instance: bool = False) -> bytes:
    """TRIANGLE_LIST Marker from (3T, 3) triangle-soup vertices and their NYU40 ids (NYU40 palette colours), or
    with by_instance their 3D instance ids (instance_colors)."""
    t = codec.typestore().types
    point, rgba = t["geometry_msgs/msg/Point"], t["std_msgs/msg/ColorRGBA"]
    colours = (instance_colors(labels) if by_instance else colorize(labels)) / 255.0
    msg = t[MARKER](
        header=codec.header(stamp_ns, frame_id), ns=ns, id=0, type=t[MARKER].TRIANGLE_LIST, action=t[MARKER].ADD,
        pose=t["geometry_msgs/msg/Pose"](position=point(x=0.0, y=0.0, z=0.0),
                                         orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=t["geometry_msgs/msg/Vector3"](x=1.0, y=1.0, z=1.0), color=rgba(r=1.0, g=1.0, b=1.0, a=1.0),
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
        points=[point(x=x, y=y, z=z) for x, y, z in np.asarray(vertices, np.float64).tolist()],
        colors=[rgba(r=r, g=g, b=b, a=1.0) for r, g, b in colours.tolist()],
        texture_resource="",
        texture=t[codec.COMPRESSED_IMAGE](header=codec.header(0, ""), format="", data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
    )
    return encode(msg)


def chunk_message(header: ChunkHeader, data: bytes | memoryview) -> bytes:
    """One chunk of a file (graph/transfer.py) as a std_msgs/UInt8MultiArray: the bytes in `data`, the
    header's JSON as the label of its one layout dimension, so each message describes itself."""
    t = codec.typestore().types
    dim = t["std_msgs/msg/MultiArrayDimension"](label=header.to_json(), size=len(data), stride=len(data))
    return encode(t[CHUNK](layout=t["std_msgs/msg/MultiArrayLayout"](dim=[dim], data_offset=0),
                           data=np.frombuffer(data, np.uint8)))


def decode_chunk(raw: bytes, topic: str) -> tuple[ChunkHeader, memoryview]:
    """(header, bytes) of a chunk message; InputError naming the topic for anything else."""
    msg = decode(raw, CHUNK, topic)
    if len(msg.layout.dim) != 1:
        raise InputError(f"{topic}: a chunk has one layout dimension holding its header, got {len(msg.layout.dim)}")
    try:
        # A memoryview: a bytearray takes no slice assignment from the read-only array rosbags decodes into.
        return ChunkHeader.from_json(msg.layout.dim[0].label), memoryview(msg.data)
    except ValueError as exc:
        raise InputError(f"{topic}: {exc}") from None


class FilePublisher:
    """A file's chunks on a latched topic whose history holds exactly that file: a node that joins late
    (a robot that restarts, or comes into range) gets the whole newest file and nothing older.

    DDS fixes a publisher's history depth when it is made, so every file gets a new publisher as deep
    as its chunk count, and the old one goes with its history."""

    def __init__(self, node: Node, topic: str, chunk_size: int) -> None:
        self._node, self._topic, self._chunk_size = node, topic, chunk_size
        self._pub = None

    def publish(self, path: Path) -> ChunkHeader:
        chunks = list(split(path, self._chunk_size))
        if self._pub is not None:
            self._node.destroy_publisher(self._pub)
        self._pub = self._node.create_publisher(ros_type(CHUNK), self._topic, latched_qos(len(chunks)))
        for header, data in chunks:
            self._pub.publish(chunk_message(header, data))
        return chunks[0][0]


class LabelPublisher:
    """A mono8 label topic and, beside it, the same labels in the NYU40 palette as rgb8 on TOPIC/color.

    The colour image is made only while someone subscribes to it (a viewer, the recorder), so it
    costs nothing otherwise; `color` False leaves the topic out.
    """

    def __init__(self, node: Node, topic: str, qos: QoSProfile, *, color: bool = True) -> None:
        self._mono = node.create_publisher(ros_type(codec.IMAGE), topic, qos)
        self._color = node.create_publisher(ros_type(codec.IMAGE), color_topic(topic), qos) if color else None

    def publish(self, labels: np.ndarray, stamp_ns: int, frame_id: str) -> None:
        self._mono.publish(encode(codec.encode_mono8(labels, stamp_ns, frame_id)))
        if self._color is not None and self._color.get_subscription_count() > 0:
            self._color.publish(encode(codec.encode_color(colorize(labels), stamp_ns, "rgb8", frame_id)))


def stream_qos(depth: int = 10, reliability: str = "reliable") -> QoSProfile:
    """Per-frame topics. best_effort is needed to hear camera drivers that publish best effort."""
    if reliability not in QOS_RELIABILITY:
        raise InputError(f"qos reliability must be reliable or best_effort, got {reliability!r}")
    policy = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=policy)


def latched_qos(depth: int = 1) -> QoSProfile:
    """Last value(s) kept for late joiners and restarted nodes (sequence info, rounds, model updates).

    A subscription that hears several latched publishers (every node's /uda/status) needs a depth of at
    least their number: each delivers its last message at once, and a depth-1 queue keeps only one."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def state_qos() -> QoSProfile:
    """A subscription to a latched state topic (/uda/sequence, /uda/round, ...): each latched publisher it matches
    delivers its last message at once, so with a second one on the domain (a stray or restarted participant) a
    depth of 1 could lose the graph's own message to the other's."""
    return latched_qos(10)


def chunk_qos() -> QoSProfile:
    """A subscription to a FilePublisher: every chunk kept until taken, however many the file has (KEEP_LAST would
    drop the oldest of a burst that outruns the callback, and the transfer would never complete)."""
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def json_object(raw: bytes, topic: str, fields: Mapping[str, type | tuple[type, ...]], *,
                required: tuple[str, ...] = ()) -> dict[str, Any]:
    """A std_msgs/String holding a JSON object, checked (graph.rounds.json_object); InputError naming the topic.

    So a malformed latched state message (e.g. "[1, 2]") is skipped where it arrives instead of breaking
    the timer or worker that reads the state later.
    """
    try:
        return rounds.json_object(decode(raw, codec.STRING, topic).data, fields, required=required)
    except ValueError as exc:
        raise InputError(f"{topic}: {exc}") from None

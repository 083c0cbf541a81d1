"""What every node shares: ROS 2 messages <-> numpy through uda_ros.io.image_codec, QoS, parameters, main().

Nodes subscribe and publish serialized messages (rclpy raw=True / publish(bytes)): the CDR bytes on
the wire are exactly what rosbags reads and writes, so image_codec's decoders and encoders (the
same ones the bag reader and writer use) serve the live topics too, with no second conversion
path and no per-pixel Python. A message that does not decode, or decodes to something invalid,
raises InputError naming the topic; guarded() turns that into a throttled warning and the
message is skipped, so no bad message stops a node.
"""

from __future__ import annotations

import importlib
import json
import re
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.client import Client
from rclpy.executors import SingleThreadedExecutor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import ParameterDescriptor

from uda_ros.constants import NYU40_PALETTE, colorize
from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_DIAGNOSTICS, TOPIC_KEYFRAME_DROP, TOPIC_NODE_STATUS, faults, rounds
from uda_ros.graph.health import NodeHealth
from uda_ros.graph.sync import StampRejected
from uda_ros.graph.transfer import ChunkHeader, split
from uda_ros.io import image_codec as codec

Msg = codec.Msg
HEADER = "std_msgs/msg/Header"
MARKER = "visualization_msgs/msg/Marker"
TRIGGER = "std_srvs/srv/Trigger"
CHUNK = "std_msgs/msg/UInt8MultiArray"


# --- messages ---------------------------------------------------------------------------------------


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


def mesh_marker(vertices: np.ndarray, labels: np.ndarray, stamp_ns: int, frame_id: str, *, ns: str = "semantic_map") -> bytes:
    """TRIANGLE_LIST Marker from (3T, 3) triangle-soup vertices and their NYU40 ids (NYU40 palette colours)."""
    t = codec.typestore().types
    point, rgba = t["geometry_msgs/msg/Point"], t["std_msgs/msg/ColorRGBA"]
    colours = NYU40_PALETTE[np.clip(labels, 0, len(NYU40_PALETTE) - 1)] / 255.0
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


# --- QoS ----------------------------------------------------------------------------------------------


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


def report_progress(node: Node, run_dir: Path, fields: Callable[[], dict[str, Any]],
                    period_s: float = 2.0) -> Callable[[], None]:
    """Every period_s, the node's counters to RUN_DIR/status/<node>.json for run_graph.sh's console line,
    and as JSON {"node": name, ...} on the latched /uda/status, for the trainer's report when it runs on
    another host; a failed write is logged (throttled), never raised. Returns the writer, to call at once on a
    change of state."""
    from uda_ros.graph.progress import write_progress

    warn = WarnOnce(node)
    pub = node.create_publisher(ros_type(codec.STRING), TOPIC_NODE_STATUS, latched_qos())

    def tick() -> None:
        try:
            values = fields()
            health(node).progress(values)
            pub.publish(string(json.dumps({"node": node.get_name(), **values})))
            write_progress(run_dir, node.get_name(), values)
        except Exception as exc:  # noqa: BLE001 - progress is informational; a full disk must not stop the node
            warn("progress", f"{run_dir}: progress not written: {exc}")

    node.create_timer(period_s, tick)
    return tick


def color_topic(label_topic: str) -> str:
    """Where the NYU40-palette image of a label topic goes."""
    return label_topic.rstrip("/") + "/color"


def stream_qos(depth: int = 10, reliability: str = "reliable") -> QoSProfile:
    """Per-frame topics. best_effort is needed to hear camera drivers that publish best effort."""
    if reliability not in ("reliable", "best_effort"):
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


# --- parameters ----------------------------------------------------------------------------------------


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


def declare_fields(node: Node, config_cls: type, descriptions: Mapping[str, str]) -> dict[str, Any]:
    """One parameter per field of the dataclass config_cls named in descriptions, its default the field's
    (so config/uda_ros.yaml, the CLI and the node share one home per default); returns {field: value}
    typed for config_cls: lists as tuples, a path field ("" = none) as a Path or None."""
    defaults = config_cls()
    values: dict[str, Any] = {}
    for name, text in descriptions.items():
        default = getattr(defaults, name)
        if default is None or isinstance(default, Path):
            value = declare(node, name, "" if default is None else str(default), text)
            values[name] = Path(value) if value else None
        elif isinstance(default, tuple):
            values[name] = tuple(declare(node, name, list(default), text))
        else:
            values[name] = declare(node, name, default, text)
    return values


def declare_faults(node: Node, names: tuple[str, ...] = tuple(faults.PARAMETERS)) -> faults.FaultConfig:
    """The FaultConfig fields `names` as parameters (on_time_jump: the player, mapping, render, refine and trainer
    nodes; stall_s: those that watch for stalls); the others keep their defaults."""
    try:
        return faults.FaultConfig(**declare_fields(node, faults.FaultConfig,
                                                   {n: faults.PARAMETERS[n] for n in names}))
    except ValueError as exc:
        raise InputError(str(exc)) from None


def watch_stall(node: Node, stage: str, stall_s: float, counts: Callable[[], tuple[int, int, str]],
                period_s: float = 2.0) -> faults.StallWatch:
    """Checks every period_s whether the stage is stalled (counts: inputs, outputs, why so) and logs when a stall
    starts or ends; the watch's `stalled` is the reason, for the node's progress."""
    watch = faults.StallWatch(stage, stall_s)

    def tick() -> None:
        inputs, outputs, why = counts()
        line = watch.check(inputs, outputs, why)
        health(node).counts(inputs, outputs, watch.stalled)
        if line is None:
            return
        # Separate calls: rclpy refuses one call site logging at two severities.
        if watch.stalled:
            node.get_logger().warning(line)
        else:
            node.get_logger().info(line)

    node.create_timer(period_s, tick)
    return watch


def color_input(transport: str, raw_topic: str, compressed_topic: str) -> tuple[str, str]:
    """(topic, message type) of the colour a node subscribes to, from its color_transport parameter: raw
    (sensor_msgs/Image on raw_topic) or compressed (sensor_msgs/CompressedImage on compressed_topic)."""
    if transport not in ("raw", "compressed"):
        raise InputError(f"color_transport must be raw or compressed, got {transport!r}")
    return (raw_topic, codec.IMAGE) if transport == "raw" else (compressed_topic, codec.COMPRESSED_IMAGE)


def set_torch_threads(threads: int) -> None:
    """torch's intra-op threads from a node's torch_threads parameter; 0 keeps torch's default."""
    if threads > 0:
        import torch

        torch.set_num_threads(threads)


# --- callbacks --------------------------------------------------------------------------------------


class WarnOnce:
    """Throttled warnings: each kind of problem on a topic is logged at once, then once per period with a count.

    A kind is the message with its numbers blanked, so a camera sending the same bad frame at 30 Hz
    gives one line every period, while a different problem on the same topic is still logged at once.
    """

    def __init__(self, node: Node, period_s: float = 5.0) -> None:
        self._node, self._period = node, period_s
        self._last: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.kind_counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._health = health(node)

    def _due(self, topic: str, text: str) -> tuple[bool, int, int]:
        """(log it now, count on the topic, count of this kind) for one more problem."""
        kind = re.sub(r"\d+", "#", text)
        with self._lock:
            n = self.counts[topic] = self.counts.get(topic, 0) + 1
            k = self.kind_counts[kind] = self.kind_counts.get(kind, 0) + 1
            now = time.monotonic()
            if now - self._last.get(kind, -1e9) < self._period:
                return False, n, k
            self._last[kind] = now
        return True, n, k

    def __call__(self, topic: str, text: str) -> None:
        if not text.startswith(topic):
            text = f"{topic}: {text}"
        self._health.warned(text)
        due, n, _ = self._due(topic, text)
        if due:
            self._node.get_logger().warning(f"{text} [{n} skipped on this topic so far]")

    def error(self, topic: str, exc: BaseException, what: str = "message skipped") -> None:
        """An unexpected exception: its traceback the first time this kind happens, then throttled lines."""
        text = f"{topic}: {what} after an unexpected error ({type(exc).__name__}: {exc})"
        self._health.failed(text)
        where = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
        kind = text + "".join(f" {f.filename}:{f.lineno}" for f in where)
        due, n, k = self._due(topic, kind)
        if not due:
            return
        detail = ":\n" + "".join(traceback.format_exception(exc)).rstrip() if k == 1 else ""
        self._node.get_logger().error(f"{text} [{k} times so far, {n} skipped on this topic]{detail}")


def guarded(node: Node, warn: WarnOnce, topic: str, fn: Callable[..., None]) -> Callable[..., None]:
    """A subscription (or timer) callback that skips and reports bad messages instead of raising into the executor.

    Bad input (InputError, StampRejected, ValueError) is a throttled one-line warning; any other exception
    is a throttled error whose traceback is logged the first time only. The message is skipped either way.
    """

    def callback(*msg: Any) -> None:
        try:
            fn(*msg)
        except (InputError, StampRejected, ValueError) as exc:
            warn(topic, str(exc))
        except Exception as exc:  # noqa: BLE001 - one message must never take a robot's node down
            warn.error(topic, exc)

    return callback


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


def forget_dropped_keyframes(node: Node, warn: WarnOnce, *stores) -> None:
    """Subscribes to the render node's dropped keyframes (keyframe_cap): each is deleted from every store."""

    def take(raw: bytes) -> None:
        stamp = stamp_of(decode(raw, HEADER, TOPIC_KEYFRAME_DROP))
        for store in stores:
            store.drop(stamp)

    node.create_subscription(ros_type(HEADER), TOPIC_KEYFRAME_DROP, guarded(node, warn, TOPIC_KEYFRAME_DROP, take),
                             stream_qos(100), raw=True)


# --- diagnostics ------------------------------------------------------------------------------------


def health(node: Node) -> NodeHealth:
    """The node's one NodeHealth, which its WarnOnce, stall watch and progress feed and /diagnostics reports."""
    if (found := getattr(node, "_uda_health", None)) is None:
        found = node._uda_health = NodeHealth(node.get_name())
    return found


def publish_diagnostics(node: Node, period_s: float = 1.0) -> None:
    """Every period_s, the node's health as one DiagnosticStatus (name = node name, hardware_id = host) on
    /diagnostics; run() starts it for every node."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from std_msgs.msg import Header

    pub = node.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, stream_qos())
    state, host = health(node), socket.gethostname()

    def tick() -> None:
        status = DiagnosticStatus(level=bytes([state.level()]), name=node.get_name(), message=state.message(),
                                  hardware_id=host,
                                  values=[KeyValue(key=k, value=v) for k, v in state.values().items()])
        pub.publish(DiagnosticArray(header=Header(stamp=node.get_clock().now().to_msg()), status=[status]))

    node.create_timer(period_s, tick)


# --- services -------------------------------------------------------------------------------------------


def call_trigger(client: Client, wait_s: float, answer_s: float) -> Any:
    """Calls a std_srvs/Trigger service and returns its response; from a worker thread only, since the node's
    executor completes the call. TimeoutError, saying which, when the service is not up within wait_s or does
    not answer within answer_s."""
    if not client.wait_for_service(timeout_sec=wait_s):
        raise TimeoutError(f"service not available after {wait_s:.0f} s")
    done = threading.Event()
    future = client.call_async(ros_type(TRIGGER).Request())
    future.add_done_callback(lambda _: done.set())
    if not done.wait(answer_s) or future.result() is None:
        raise TimeoutError(f"no answer within {answer_s:.0f} s")
    return future.result()


# --- main ----------------------------------------------------------------------------------------------


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """rclpy main loop of one node executable: init, spin until SIGINT/SIGTERM, close, shut down.

    The signals only ask the loop to stop between callbacks (a map update or a file write is never cut
    in half), and the context stays valid until the node's close() (stop workers, write final
    files) has run, so close() can still log and publish.
    Bad parameters (InputError, or a value of the wrong type) end the process with one line and exit status 2,
    like the CLI.
    A callback that raises (one not wrapped in guarded(), e.g. a timer) is logged, throttled, and the
    node goes on. A worker thread that dies of an exception takes the node down: it is logged with its
    traceback and the process exits with status 1 within a fraction of a second, so that
    scripts/run_graph.sh reports the node instead of waiting for its timeout.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    died: list[str] = []
    node = None

    def thread_died(hook: threading.ExceptHookArgs) -> None:
        if hook.exc_type is SystemExit:
            return
        name = hook.thread.name if hook.thread is not None else "thread"
        detail = "".join(traceback.format_exception(hook.exc_type, hook.exc_value, hook.exc_traceback)).rstrip()
        died.append(name)
        text = f"worker thread {name} died ({hook.exc_type.__name__}: {hook.exc_value}); stopping the node:\n{detail}"
        if node is not None:
            node.get_logger().fatal(text)
        else:
            print(text, file=sys.stderr)
        stop.set()

    previous_hook = threading.excepthook
    threading.excepthook = thread_died
    try:
        node = node_factory()
        publish_diagnostics(node)
        warn = WarnOnce(node)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        drain_until = None
        while rclpy.ok():
            if stop.is_set():
                # A node with drain_s (the recorder) goes on taking what is already on the wire that long.
                drain_until = drain_until or time.monotonic() + getattr(node, "drain_s", 0.0)
                if time.monotonic() >= drain_until:
                    break
            try:
                executor.spin_once(timeout_sec=0.1 if drain_until is None else 0.02)
            except Exception as exc:  # noqa: BLE001 - an unguarded callback (timer, service) must not end the node
                warn.error("callback", exc, what="callback skipped")
    except (InputError, InvalidParameterTypeException) as exc:  # e.g. -p deploy:=false where a mode name is due
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        threading.excepthook = previous_hook
    if died:
        sys.exit(1)

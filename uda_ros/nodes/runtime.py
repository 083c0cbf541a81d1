"""What runs every node: warnings and guarded callbacks, progress and /diagnostics, stall watches, service calls, main()."""

from __future__ import annotations

import json
import re
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.client import Client
from rclpy.executors import SingleThreadedExecutor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_DIAGNOSTICS, TOPIC_KEYFRAME_DROP, TOPIC_NODE_STATUS, faults
from uda_ros.graph.health import NodeHealth
from uda_ros.graph.sync import StampRejected
from uda_ros.io import image_codec as codec
from uda_ros.nodes.messages import HEADER, TRIGGER, decode, latched_qos, ros_type, stamp_of, stream_qos, string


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


def forget_dropped_keyframes(node: Node, warn: WarnOnce, *stores) -> None:
    """Subscribes to the render node's dropped keyframes (keyframe_cap): each is deleted from every store."""

    def take(raw: bytes) -> None:
        stamp = stamp_of(decode(raw, HEADER, TOPIC_KEYFRAME_DROP))
        for store in stores:
            store.drop(stamp)

    node.create_subscription(ros_type(HEADER), TOPIC_KEYFRAME_DROP, guarded(node, warn, TOPIC_KEYFRAME_DROP, take),
                             stream_qos(100), raw=True)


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

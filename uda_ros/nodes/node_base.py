"""UdaNode: what every node of the graph repeats, once: parameters from its dataclass, guarded raw subscriptions,
throttled warnings, worker threads and close()."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

from uda_ros.graph.params import NodeParams
from uda_ros.nodes.messages import ros_type, stream_qos
from uda_ros.nodes.parameters import declare_params
from uda_ros.nodes.runtime import WarnOnce, guarded

P = TypeVar("P", bound=NodeParams)


class UdaNode(Node, Generic[P]):
    """A node whose parameters are `params_cls`'s fields (uda_ros.graph.params), read into `self.params`."""

    def __init__(self, name: str, params_cls: type[P]) -> None:
        super().__init__(name)
        self.params: P = declare_params(self, params_cls)
        self.warn = WarnOnce(self)
        self.stopping = threading.Event()
        self._workers: list[threading.Thread] = []

    @property
    def stream_qos(self) -> QoSProfile:
        """The per-frame QoS of the node's qos_depth and qos_reliability parameters."""
        return stream_qos(self.params.qos_depth, self.params.qos_reliability)

    def subscribe(self, msgtype: str, topic: str, callback: Callable[[bytes], None],
                  qos: QoSProfile | None = None) -> Subscription:
        """A raw (serialized) subscription whose bad messages are skipped with a throttled warning naming the topic
        (runtime.guarded); qos: the node's stream_qos unless given."""
        return self.create_subscription(ros_type(msgtype), topic, guarded(self, self.warn, topic, callback),
                                        qos or self.stream_qos, raw=True)

    def wait_until(self, condition: Callable[[], bool], timeout_s: float = float("inf"), poll_s: float = 0.05) -> bool:
        """Polls `condition` from a worker: True once it holds, False when timeout_s passed or the node stops."""
        deadline = time.monotonic() + timeout_s
        while not self.stopping.is_set():
            if condition():
                return True
            if time.monotonic() >= deadline:
                return False
            self.stopping.wait(poll_s)
        return False

    def start_worker(self, target: Callable[[], None], name: str = "worker") -> threading.Thread:
        """A daemon thread for work too long for a callback; one that dies takes the node down (runtime.run)."""
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._workers.append(thread)
        thread.start()
        return thread

    def close(self) -> None:
        """Stops the workers (they watch `stopping`); a node that writes final files does so after calling this."""
        self.stopping.set()
        for thread in self._workers:
            thread.join(timeout=5.0)

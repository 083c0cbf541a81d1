"""The render node's outputs: its keyframes, Y^MC with its hit mask and confidence, and with the instance layer
on, Y^IR3D; and its input at round time, the mapper's snapshot.

Y^IR3D needs the refine node's masks of each keyframe, which come after its Y^MC: InstanceOutput keeps the
round's instance layer (graph/instance_round.py), lifts each mask image as it arrives and, once every
keyframe's masks are in (or none came for masks_timeout_s), publishes Y^IR3D of the round's keyframes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from uda_ros.constants import FRAME_ID_CAMERA, TOPIC_MULTIVIEW_CONFIDENCE
from uda_ros.errors import InputError
from uda_ros.graph import (INSTANCE_LAYER_FILE, SERVICE_MAP_SNAPSHOT, TOPIC_INSTANCE3D_HIT, TOPIC_KEYFRAME,
                           TOPIC_KEYFRAME_DROP, TOPIC_MULTIVIEW_HIT)
from uda_ros.graph.instance_round import InstanceRound
from uda_ros.graph.params.render import RenderParams
from uda_ros.io import image_codec as codec
from uda_ros.mapping.instance_layer import InstanceConfig
from uda_ros.mapping.label_renderer import LabelRenderer, RenderResult
from uda_ros.mapping.semantic_tsdf import SemanticTSDF
from uda_ros.nodes.messages import HEADER, TRIGGER, LabelPublisher, decode, encode, ros_type, stamp_header, stream_qos
from uda_ros.nodes.node_base import UdaNode
from uda_ros.nodes.runtime import call_trigger


class KeyframeAnnouncer:
    """/uda/keyframe for every keyframe selected (the refine and trainer nodes keep its colour), /uda/keyframe/drop
    for every one the render node no longer keeps (keyframe_cap, reset_map: every store forgets it)."""

    def __init__(self, node: UdaNode) -> None:
        self._keyframe = node.create_publisher(ros_type(HEADER), TOPIC_KEYFRAME, stream_qos(100))
        self._drop = node.create_publisher(ros_type(HEADER), TOPIC_KEYFRAME_DROP, stream_qos(100))

    def keyframe(self, stamp: int) -> None:
        self._keyframe.publish(stamp_header(stamp, "adapt"))

    def dropped(self, stamps) -> None:
        for stamp in stamps:
            self._drop.publish(stamp_header(stamp, "drop"))


class MapSnapshots:
    """The map a round renders from: a fresh snapshot from the mapper's service, else the last one on disk."""

    def __init__(self, node: UdaNode, p: RenderParams) -> None:
        self.node, self.timeout_s = node, p.snapshot_timeout_s
        self.path = Path(p.snapshot) if p.snapshot else Path(p.run_dir) / "mapping" / "map.npz"
        self._client = node.create_client(ros_type(TRIGGER), SERVICE_MAP_SNAPSHOT)

    def fetch(self) -> Path:
        log = self.node.get_logger()
        try:
            response = call_trigger(self._client, min(5.0, self.timeout_s), self.timeout_s)
        except TimeoutError as exc:
            log.warning(f"mapper snapshot: {exc}; using {self.path}")
        else:
            if response.success:
                return Path(response.message)
            log.warning(f"mapper snapshot failed ({response.message}); using {self.path}")
        if not self.path.exists():
            raise InputError(f"{self.path}: no map snapshot to render from")
        return self.path


class RoundOutput:
    """A round's labels rendered from its map snapshot and published keyframe by keyframe: Y^MC (and its hit mask
    and confidence), and with the instance layer on, Y^IR3D once the refine node's masks are in."""

    def __init__(self, node: UdaNode, p: RenderParams) -> None:
        self.node, self.render_config = node, p.render
        self._multiview = MultiviewOutput(node, p)
        self.instances = InstanceOutput(node, p) if p.instance_layer else None
        self.rendered = 0  # Y^MC published, over all rounds
        self.render_s = 0.0  # summed ray-casting time, as `uda-ros adapt` times its render stage

    def progress(self) -> dict:
        return {"rendered": self.rendered, "render_s": round(self.render_s, 2),
                **(self.instances.progress() if self.instances is not None else {})}

    def publish_mc(self, tsdf: SemanticTSDF, keyframes, view: Callable[[int], tuple]) -> bool:
        """Y^MC of every keyframe (view(stamp) -> (intrinsics, pose or None)); False when the node stopped first."""
        renderer = LabelRenderer(tsdf, self.render_config)
        if self.instances is not None:
            self.instances.start(tsdf)
        for stamp in keyframes:
            if self.node.stopping.is_set():
                return False
            # No pose: all unlabeled, published so the round is complete; the trainer skips it (rnd.unposed).
            camera, pose = view(stamp)
            t0 = time.perf_counter()
            out = renderer.render(camera, pose)
            self.render_s += time.perf_counter() - t0
            if self.instances is not None:
                self.instances.view(stamp, out, camera, pose)
            self._multiview.publish(out, stamp)
            self.rendered += 1
        return True

    def publish_instances(self, index: int) -> None:
        if self.instances is not None:
            self.instances.finish(index)


def _mono8_publisher(node: UdaNode, topic: str):
    return node.create_publisher(ros_type(codec.IMAGE), topic, stream_qos(1000))


class MultiviewOutput:
    """Y^MC, its hit mask (TOPIC_MULTIVIEW_HIT) and its confidence per keyframe, stamped like the keyframe."""

    def __init__(self, node: UdaNode, p: RenderParams) -> None:
        self._labels = LabelPublisher(node, p.multiview_topic, stream_qos(1000), color=p.color_labels)
        self._hit = _mono8_publisher(node, TOPIC_MULTIVIEW_HIT)
        self._confidence = _mono8_publisher(node, TOPIC_MULTIVIEW_CONFIDENCE)

    def publish(self, out: RenderResult, stamp: int) -> None:
        self._labels.publish(out.labels, stamp, FRAME_ID_CAMERA)
        self._hit.publish(encode(codec.encode_mono8(out.hit.astype(np.uint8), stamp, FRAME_ID_CAMERA)))
        self._confidence.publish(encode(codec.encode_mono8(out.confidence, stamp, FRAME_ID_CAMERA)))


class InstanceOutput:
    """The round's 3D instance layer over the refine node's masks, and Y^IR3D with its painted pixels."""

    def __init__(self, node: UdaNode, p: RenderParams) -> None:
        self.node, self.timeout_s = node, p.masks_timeout_s
        self.layer_file = Path(p.run_dir) / INSTANCE_LAYER_FILE
        self._labels = LabelPublisher(node, p.instance3d_topic, stream_qos(1000), color=p.color_labels)
        self._hit = _mono8_publisher(node, TOPIC_INSTANCE3D_HIT)
        self._round: InstanceRound | None = None
        self.cfg = InstanceConfig()  # the layer's rules: the last round's once one ran (its map's voxel)
        self._last_mask = 0.0  # monotonic time of the last mask image lifted
        self._lock = threading.Lock()
        self.lifted = 0
        self.seconds = 0.0  # summed lifting time (bench/bench_instances.py measures it offline)
        node.subscribe(codec.IMAGE, p.masks_topic, self._on_masks(p.masks_topic), stream_qos(1000))

    def progress(self) -> dict:
        """The render node's status fields of the instance layer (report.json timing_s.instances and config)."""
        return {"instances_s": round(self.seconds, 2), "instances_lifted": self.lifted,
                "instance_layer": self.cfg.to_dict()}

    def start(self, tsdf: SemanticTSDF) -> None:
        """A new round's layer on the round's map snapshot; masks of an earlier round are refused from now on."""
        with self._lock:
            self._round = InstanceRound(tsdf)
            self.cfg = self._round.layer.cfg
            self._last_mask = time.monotonic()

    def view(self, stamp: int, out: RenderResult, camera, pose) -> None:
        """A keyframe as rendered, before its Y^MC goes out (its masks may come back at once)."""
        with self._lock:
            self._round.view(stamp, camera, pose, out.depth, out.labels)

    def _on_masks(self, topic: str):
        def take(raw: bytes) -> None:
            msg = decode(raw, codec.IMAGE, topic)
            stamp, masks = codec.stamp_ns(msg), codec.decode_instance(msg, topic)
            t0 = time.perf_counter()
            with self._lock:
                if self._round is None:
                    raise ValueError(f"{topic}: masks at {stamp} ns arrived outside a round; skipped")
                self._round.lift(stamp, masks)
                self._last_mask = time.monotonic()
            self.lifted += 1
            self.seconds += time.perf_counter() - t0
        return take

    def _masks_done(self) -> bool:
        with self._lock:
            return self._round.waiting == 0 or time.monotonic() - self._last_mask > self.timeout_s

    def finish(self, index: int) -> None:
        """Waits for the round's masks (until all are in, none came for timeout_s, or the node stops), then
        publishes Y^IR3D of every keyframe of the round."""
        if not self.node.wait_until(self._masks_done):
            return
        with self._lock:
            rnd, self._round = self._round, None
        if rnd.waiting:
            self.node.warn("instance layer", f"round {index}: no masks for {rnd.waiting} keyframes in "
                                             f"{self.timeout_s:.0f} s; their Y^IR3D is their Y^MC")
        for painted in rnd.paint():
            self._labels.publish(painted.labels, painted.stamp, FRAME_ID_CAMERA)
            self._hit.publish(encode(codec.encode_mono8(painted.hit.astype(np.uint8), painted.stamp,
                                                        FRAME_ID_CAMERA)))
        rnd.layer.save(self.layer_file)  # after every round, for the mapper's mesh coloured by instance
        self.node.get_logger().info(f"round {index}: Y^IR3D published, {rnd.layer.num_instances} 3D instances "
                                    f"(saved to {self.layer_file})")

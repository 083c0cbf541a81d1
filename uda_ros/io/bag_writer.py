"""Write Frames as a rosbag2 (MCAP) sensor bag in the contract layout (docs/CONTRACT.md section 1)."""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Mapping
from types import TracebackType

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from uda_ros.errors import InputError
from uda_ros.frames import Frame
from uda_ros.io import image_codec as codec
from uda_ros.io.atomic import atomic_path
from uda_ros.io.outputs import BAG, BAG_MARKER, owned_by, write_marker
from uda_ros.io.topics import BagTopics

# What ROS 2 Jazzy's own rosbag2 writes: metadata version 9 (QoS profiles as a YAML list), ros_distro jazzy.
BAG_VERSION = 9
ROS_DISTRO = "jazzy"
COMPRESSIONS = ("none", "zstd")


def _jazzy(metadata: str) -> str:
    text, n = re.subn(r"^(\s*)ros_distro: \S+$", rf"\1ros_distro: {ROS_DISTRO}", metadata, flags=re.M)
    if n != 1:
        raise RuntimeError("rosbags' rosbag2 metadata has no single ros_distro line to set")
    return text


class Rosbag2Writer(Writer):
    """rosbags' MCAP rosbag2 writer, writing what Jazzy's rosbag2 writes.

    compression "zstd" compresses the MCAP chunks (rosbag2's storage-level compression, as
    `ros2 bag record --storage-preset-profile zstd_fast`): the file stays an ordinary .mcap that
    Foxglove, the mcap reader and rosbags open directly, unlike rosbag2's file mode (.mcap.zstd).
    """

    def __init__(self, path: str | os.PathLike, compression: str = "none") -> None:
        if compression not in COMPRESSIONS:
            raise InputError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")
        super().__init__(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)

    def close(self) -> None:
        # rosbags names itself as ros_distro, both in metadata.yaml and in the copy inside the MCAP file.
        storage = self.storage
        assert storage is not None, "Rosbag2Writer.close before open"
        close_storage = storage.close
        storage.close = lambda version, metadata: close_storage(version, _jazzy(metadata))
        super().close()
        metadata = _jazzy(self.metapath.read_text())
        with atomic_path(self.metapath) as tmp:
            tmp.write_text(metadata)


class BagWriter:
    """Context manager writing a rosbag2 directory (metadata.yaml + one .mcap) atomically.

    The directory appears at `path` only when the block exits without an exception, with this
    project's mark (uda_ros.io.outputs.BAG_MARKER); what is at `path` already is replaced only when it
    is a bag this project wrote (or an empty directory), or with force=True. Every message
    of a frame carries the frame's stamp in header.stamp and as its bag log time. Frames must be
    written in non-decreasing stamp order. custom_data goes into metadata.yaml (rosbag2's
    key/value strings, e.g. where the frames came from).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        topics: BagTopics = BagTopics(),
        *,
        color_format: str = "rgb8",
        depth_encoding: str = "16UC1",
        custom_data: Mapping[str, str] | None = None,
        force: bool = False,
    ) -> None:
        if color_format not in codec.COLOR_FORMATS:
            raise ValueError(f"color_format must be one of {codec.COLOR_FORMATS}, got {color_format!r}")
        if depth_encoding not in codec.DEPTH_ENCODINGS:
            raise ValueError(f"depth_encoding must be one of {codec.DEPTH_ENCODINGS}, got {depth_encoding!r}")
        self.path = os.fspath(path)
        self.topics = topics
        self.color_format = color_format
        self.depth_encoding = depth_encoding
        self.custom_data = dict(custom_data or {})
        self.force = force
        self._tmp = None
        self._stack: contextlib.ExitStack | None = None
        self._writer: Rosbag2Writer | None = None
        self._connections: dict[str, Connection] = {}
        self._last_stamp = -1
        self.frames_written = 0

    def __enter__(self) -> BagWriter:
        stack = contextlib.ExitStack()
        tmp = stack.enter_context(atomic_path(self.path, owned=owned_by(BAG, self.force)))
        try:
            writer = Rosbag2Writer(tmp)
            writer.open()
            for key, value in self.custom_data.items():
                writer.set_custom_data(key, value)
        except BaseException:
            stack.close()
            raise
        self._stack, self._writer, self._tmp = stack, writer, tmp
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        writer, stack = self._writer, self._stack
        self._writer = self._stack = None
        assert writer is not None and stack is not None, "BagWriter used outside its with-block"
        if exc is None:
            try:
                writer.close()
                write_marker(self._tmp, BAG_MARKER, kind="bag")
            except BaseException as close_error:
                stack.__exit__(type(close_error), close_error, close_error.__traceback__)
                raise
        else:
            writer.abort()
        stack.__exit__(exc_type, exc, tb)

    # --- writing ----------------------------------------------------------------------------------

    def _write(self, topic: str, msg: codec.Msg, stamp_ns: int) -> None:
        if self._writer is None:
            raise RuntimeError("BagWriter is not open: use it as a context manager")
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msg.__msgtype__, typestore=codec.typestore())
            self._connections[topic] = conn
        elif conn.msgtype != msg.__msgtype__:
            raise ValueError(f"{topic}: already holds {conn.msgtype}, cannot also write {msg.__msgtype__}")
        self._writer.write(conn, stamp_ns, codec.serialize(msg))

    def write_frame(self, frame: Frame) -> None:
        """Colour, depth, camera_info, pose (when valid), ground truth and label topics of one frame."""
        stamp = int(frame.stamp_ns)
        if stamp < self._last_stamp:
            raise ValueError(f"frames must be written in stamp order: {stamp} ns after {self._last_stamp} ns")
        h, w = frame.rgb.shape[:2]
        images = {"depth": frame.depth, "semantic_gt": frame.semantic_gt, "instance_gt": frame.instance_gt}
        for name, image in {**images, **frame.labels}.items():
            if image is not None and image.shape[:2] != (h, w):
                raise ValueError(f"frame {stamp}: {name} is {image.shape[:2]}, colour is {(h, w)}")
        if (frame.intrinsics.width, frame.intrinsics.height) != (w, h):
            k = frame.intrinsics
            raise ValueError(f"frame {stamp}: intrinsics are for {k.width}x{k.height}, colour is {w}x{h}")

        t = self.topics
        color_topic = t.color_compressed if self.color_format in ("jpeg", "png") else t.color
        self._write(color_topic, codec.encode_color(frame.rgb, stamp, self.color_format), stamp)
        self._write(t.depth, codec.encode_depth(frame.depth, stamp, self.depth_encoding), stamp)
        self._write(t.camera_info, codec.encode_camera_info(frame.intrinsics, stamp), stamp)
        if frame.pose is not None:
            self._write(t.pose, codec.encode_pose(frame.pose, stamp), stamp)
        if frame.semantic_gt is not None:
            self._write(t.semantic_gt, codec.encode_mono8(frame.semantic_gt, stamp), stamp)
        if frame.instance_gt is not None:
            self._write(t.instance_gt, codec.encode_instance(frame.instance_gt, stamp), stamp)
        for topic, labels in frame.labels.items():
            self._write(topic, codec.encode_mono8(labels, stamp), stamp)
        self._last_stamp = stamp
        self.frames_written += 1

    def write_label(self, topic: str, stamp_ns: int, labels: np.ndarray) -> None:
        """A mono8 NYU40 label image (e.g. /uda/labels/*) in the camera frame."""
        self._write(topic, codec.encode_mono8(labels, int(stamp_ns)), int(stamp_ns))

    def write_string(self, topic: str, stamp_ns: int, text: str) -> None:
        """A std_msgs/String (e.g. /uda/model/update) logged at stamp_ns."""
        self._write(topic, codec.encode_string(text), int(stamp_ns))

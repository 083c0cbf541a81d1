"""What the Foxglove bridge shows, with no ROS: graph messages -> Foxglove messages, and the shipped layout.

The bridge (uda_ros/nodes/foxglove_bridge_node.py) serves each stream on a channel named like the ROS
topic it comes from, so the one layout (config/foxglove_layout.json, made by layout()) works live
over the bridge and on a recording from `run_graph.sh --record`, where Foxglove reads the ROS
messages of the same topics (sensor_msgs/Image, visualization_msgs/Marker, geometry_msgs/PoseStamped,
std_msgs/String). `python -m uda_ros.graph.foxglove_view` prints the layout.
"""

from __future__ import annotations

import json
import struct
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from foxglove import messages as fm
from foxglove.messages import Timestamp

from uda_ros.constants import (FRAME_ID_MAP, TOPIC_COLOR, TOPIC_MULTIVIEW, TOPIC_POSE, TOPIC_PREDICTION,
                               TOPIC_REFINED_GRID, TOPIC_REFINED_INFORMED, TOPIC_REFINED_INSTANCE3D)
from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_DIAGNOSTICS, TOPIC_MAP_MESH, TOPIC_ROUND_STATUS
from uda_ros.graph.progress import read_progress, round_line, status_line
from uda_ros.io.image_codec import matrix_to_quaternion, quaternion_to_matrix

#: Where the label streams' NYU40-palette images are (uda_ros.graph.color_topic of each label topic).
LABEL_COLOR_TOPICS = {"Y* (prediction)": TOPIC_PREDICTION + "/color", "Y^MC (multiview)": TOPIC_MULTIVIEW + "/color",
                      "Y^IR grid": TOPIC_REFINED_GRID + "/color", "Y^IR informed": TOPIC_REFINED_INFORMED + "/color",
                      "Y^IR3D (instance layer)": TOPIC_REFINED_INSTANCE3D + "/color"}
#: The camera pose as a transform (map -> camera optical frame), live only: a recording has the PoseStamped.
TOPIC_TF = "/tf"
#: The nodes' own counters (RUN_DIR/status, uda_ros.graph.progress) as JSON, live only.
TOPIC_PROGRESS = "/uda/progress"
MESH_ENTITY = "semantic_map"


def timestamp(stamp_ns: int) -> Timestamp:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def raw_image(rgb: np.ndarray, stamp_ns: int, frame_id: str) -> fm.RawImage:
    """(H, W, 3) uint8 RGB -> rgb8 RawImage."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) RGB image, got shape {rgb.shape}")
    h, w = rgb.shape[:2]
    return fm.RawImage(timestamp=timestamp(stamp_ns), frame_id=frame_id, width=w, height=h, encoding="rgb8",
                       step=3 * w, data=rgb.tobytes())


def pose_parts(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: N803
    """4x4 rigid transform -> (translation xyz, rotation quaternion xyzw)."""
    T = np.asarray(T, dtype=np.float64)
    return T[:3, 3].copy(), matrix_to_quaternion(T[:3, :3])


def _vector(v: np.ndarray) -> fm.Vector3:
    x, y, z = v.tolist()
    return fm.Vector3(x=x, y=y, z=z)


def _quaternion(q: np.ndarray) -> fm.Quaternion:
    x, y, z, w = q.tolist()
    return fm.Quaternion(x=x, y=y, z=z, w=w)


def _pose(T: np.ndarray) -> fm.Pose:  # noqa: N803
    t, q = pose_parts(T)
    return fm.Pose(position=_vector(t), orientation=_quaternion(q))


def frame_transform(T_parent_child: np.ndarray, stamp_ns: int, parent: str, child: str) -> fm.FrameTransform:  # noqa: N803
    t, q = pose_parts(T_parent_child)
    return fm.FrameTransform(timestamp=timestamp(stamp_ns), parent_frame_id=parent, child_frame_id=child,
                             translation=_vector(t), rotation=_quaternion(q))


def pose_in_frame(T: np.ndarray, stamp_ns: int, frame_id: str) -> fm.PoseInFrame:  # noqa: N803
    return fm.PoseInFrame(timestamp=timestamp(stamp_ns), frame_id=frame_id, pose=_pose(T))


# --- the semantic mesh ------------------------------------------------------------------------------


@dataclass
class MeshArrays:
    """A TRIANGLE_LIST Marker's triangle soup: (3T, 3) vertices in frame_id, (3T, 4) RGBA in 0..1."""

    frame_id: str
    stamp_ns: int
    pose: np.ndarray  # 4x4, the marker's pose in frame_id
    points: np.ndarray
    colors: np.ndarray


_TRIANGLE_LIST = 11  # visualization_msgs/Marker.TRIANGLE_LIST


def marker_arrays(raw: bytes, topic: str = TOPIC_MAP_MESH) -> MeshArrays:
    """Serialized visualization_msgs/Marker (CDR, as on the wire) -> numpy arrays, without a Python object per vertex.

    The mesh is ~10^5 vertices every few seconds: decoding it into message objects takes about half
    a second of the CPU the graph needs, reading the two arrays straight from the buffer takes
    microseconds. Marker's fields up to `colors` are fixed in Jazzy; CDR aligns each primitive to
    its size, counted from the end of the 4-byte encapsulation header.
    """
    buf = memoryview(raw)
    try:
        if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
            raise ValueError("no CDR encapsulation header")
        end = "<" if buf[1] == 1 else ">"
        pos = 4

        def align(n: int) -> None:
            nonlocal pos
            pos += -(pos - 4) % n

        def take(fmt: str, size: int) -> tuple:
            nonlocal pos
            align(size)
            values = struct.unpack_from(end + fmt, buf, pos)
            pos += struct.calcsize(end + fmt)
            return values

        def string() -> str:
            nonlocal pos
            (n,) = take("I", 4)
            text = bytes(buf[pos:pos + n]).rstrip(b"\0").decode()
            pos += n
            return text

        sec, nsec = take("iI", 4)
        frame_id = string()
        string()  # ns
        _, kind, _ = take("iii", 4)
        pose = take("7d", 8)
        take("3d", 8)  # scale
        take("4f", 4)  # colour of the whole marker; the mesh has one per vertex
        take("iI", 4)  # lifetime
        take("?", 1)  # frame_locked
        (n,) = take("I", 4)
        align(8)
        points = np.frombuffer(buf, dtype=end + "f8", count=3 * n, offset=pos).reshape(n, 3)
        pos += 24 * n
        (m,) = take("I", 4)
        colors = np.frombuffer(buf, dtype=end + "f4", count=4 * m, offset=pos).reshape(m, 4)
    except (ValueError, struct.error, UnicodeDecodeError) as exc:
        raise InputError(f"{topic}: not a valid visualization_msgs/Marker ({exc})") from None
    if kind != _TRIANGLE_LIST:
        raise InputError(f"{topic}: Marker type {kind}, expected TRIANGLE_LIST ({_TRIANGLE_LIST})")
    if n % 3 or m not in (0, n):
        raise InputError(f"{topic}: {n} points and {m} colours do not make a triangle list")
    T = np.eye(4)
    T[:3, 3] = pose[:3]
    q = np.asarray(pose[3:])
    if np.linalg.norm(q) > 1e-12:  # an all-zero quaternion (unset) means no rotation, as RViz reads it
        T[:3, :3] = quaternion_to_matrix(q)
    return MeshArrays(frame_id, sec * 1_000_000_000 + nsec, T, points.astype(np.float64),
                      colors.astype(np.float64))


def scene_update(mesh: MeshArrays, entity_id: str = MESH_ENTITY) -> fm.SceneUpdate:
    """The mesh as one SceneEntity with a per-vertex-coloured TriangleListPrimitive (replacing the last one)."""
    points = [fm.Point3(x=x, y=y, z=z) for x, y, z in mesh.points.tolist()]
    colors = [fm.Color(r=r, g=g, b=b, a=a) for r, g, b, a in mesh.colors.tolist()]
    triangles = fm.TriangleListPrimitive(pose=_pose(mesh.pose), points=points, colors=colors)
    entity = fm.SceneEntity(timestamp=timestamp(mesh.stamp_ns), frame_id=mesh.frame_id, id=entity_id,
                            triangles=[triangles])
    return fm.SceneUpdate(entities=[entity])


# --- progress ---------------------------------------------------------------------------------------


def round_status(text: str) -> dict[str, Any]:
    """The trainer's /uda/round/status JSON as a JSON channel message (text that is not a JSON object is kept)."""
    try:
        data = json.loads(text)
    except ValueError:
        return {"text": text}
    return data if isinstance(data, dict) else {"value": data}


def progress_message(run_dir: Path) -> dict[str, Any]:
    """The console's status line and every node's counters (RUN_DIR/status), as `uda-ros graph` prints them."""
    nodes = read_progress(Path(run_dir))
    return {"status": status_line(nodes), "round": round_line(nodes), "nodes": nodes}


# --- layout -----------------------------------------------------------------------------------------


def layout():
    """The Foxglove layout of config/foxglove_layout.json: the colour image and the five label streams, the 3D
    scene (mesh, camera pose, map frame), the trainer's progress and the nodes' /diagnostics. Topic names are the
    ROS topics'."""
    import foxglove.layouts as fl

    def image(title: str, topic: str):
        return fl.SplitItem(content=fl.ImagePanel(title=title, config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(image_topic=topic))))

    images = [image("colour", TOPIC_COLOR)] + [image(title, topic) for title, topic in LABEL_COLOR_TOPICS.items()]
    scene = fl.ThreeDeePanel(title="semantic map and camera", config=fl.ThreeDeeConfig(
        follow_tf=FRAME_ID_MAP, fixed_frame=FRAME_ID_MAP, follow_mode="follow-none",
        topics={TOPIC_MAP_MESH: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                TOPIC_POSE: fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=0.5)}))
    status = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=fl.RawMessagesPanel(title="trainer round", config=fl.RawMessagesConfig(
            topic_path=TOPIC_ROUND_STATUS, expansion="all"))),
        fl.SplitItem(content=fl.RawMessagesPanel(title="graph progress (live)", config=fl.RawMessagesConfig(
            topic_path=TOPIC_PROGRESS + ".status"))),
        fl.SplitItem(content=fl.DiagnosticsSummaryPanel(title="node health", config=fl.DiagnosticsSummaryConfig(
            topic_to_render=TOPIC_DIAGNOSTICS, sort_by_level=True))),
    ])
    bottom = fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=2, content=scene),
                                                       fl.SplitItem(proportion=1, content=status)])
    return fl.Layout(content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="row", items=images)),
        fl.SplitItem(proportion=2, content=bottom)]))


def layout_json() -> str:
    """layout() as the indented JSON committed in config/foxglove_layout.json."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())

"""The Foxglove view without ROS: graph messages -> Foxglove messages (read back through their own schemas), and the layout."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from foxglove_proto import decode
from uda_ros.constants import NYU40_PALETTE, TOPIC_COLOR, TOPIC_POSE
from uda_ros.errors import InputError
from uda_ros.graph import TOPIC_DIAGNOSTICS, TOPIC_MAP_MESH, TOPIC_ROUND_STATUS
from uda_ros.graph import foxglove_view as fv
from uda_ros.io.image_codec import quaternion_to_matrix

ROOT = Path(__file__).resolve().parents[1]
STAMP = 1_700_000_012_345_678_901


def _pose(angle: float, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    T[:3, 3] = t
    return T


def test_raw_image_carries_the_pixels_size_and_stamp():
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    msg = decode(fv.raw_image(rgb, STAMP, "camera_color_optical_frame"))
    assert (msg["width"], msg["height"], msg["step"], msg["encoding"]) == (7, 5, 21, "rgb8")
    assert msg["timestamp"] == {"seconds": 1_700_000_012, "nanos": 345_678_901}
    assert msg["frame_id"] == "camera_color_optical_frame"
    np.testing.assert_array_equal(np.frombuffer(msg["data"], np.uint8).reshape(5, 7, 3), rgb)
    with pytest.raises(ValueError, match="RGB"):
        fv.raw_image(rgb[..., 0], STAMP, "x")


def test_camera_pose_as_transform_and_pose_gives_back_the_matrix():
    T = _pose(0.7, (1.0, -2.0, 0.5))
    tf = decode(fv.frame_transform(T, STAMP, "map", "camera_color_optical_frame"))
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "camera_color_optical_frame")
    q = [tf["rotation"].get(k, 0.0) for k in "xyzw"]
    np.testing.assert_allclose(quaternion_to_matrix(q), T[:3, :3], atol=1e-12)
    np.testing.assert_allclose([tf["translation"].get(k, 0.0) for k in "xyz"], T[:3, 3])
    pose = decode(fv.pose_in_frame(T, STAMP, "map"))
    assert pose["frame_id"] == "map" and pose["timestamp"]["seconds"] == 1_700_000_012
    np.testing.assert_allclose([pose["pose"]["orientation"].get(k, 0.0) for k in "xyzw"], q)
    np.testing.assert_allclose([pose["pose"]["position"].get(k, 0.0) for k in "xyz"], T[:3, 3])


def test_mesh_marker_becomes_one_scene_entity_with_per_vertex_colours():
    from uda_ros.nodes.messages import mesh_marker

    rng = np.random.default_rng(1)
    vertices, labels = rng.normal(size=(30, 3)), rng.integers(0, 41, 30)
    raw = mesh_marker(vertices, labels, STAMP, "map")
    mesh = fv.marker_arrays(raw)
    assert (mesh.frame_id, mesh.stamp_ns) == ("map", STAMP)
    np.testing.assert_array_equal(mesh.points, vertices)
    np.testing.assert_allclose(mesh.colors[:, :3], NYU40_PALETTE[labels] / 255.0, atol=1e-6)
    np.testing.assert_array_equal(mesh.colors[:, 3], 1.0)
    np.testing.assert_array_equal(mesh.pose, np.eye(4))

    update = decode(fv.scene_update(mesh))
    (entity,) = update["entities"]
    assert (entity["id"], entity["frame_id"]) == (fv.MESH_ENTITY, "map")
    (triangles,) = entity["triangles"]
    points = np.array([[p.get(k, 0.0) for k in "xyz"] for p in triangles["points"]])
    colours = np.array([[c.get(k, 0.0) for k in "rgba"] for c in triangles["colors"]])
    np.testing.assert_array_equal(points, vertices)
    np.testing.assert_allclose(colours, mesh.colors)


def test_a_bad_mesh_message_is_one_input_error_naming_the_topic():
    from uda_ros.nodes.messages import mesh_marker

    raw = mesh_marker(np.zeros((3, 3)), np.zeros(3, int), STAMP, "map")
    with pytest.raises(InputError, match=f"^{TOPIC_MAP_MESH}: not a valid visualization_msgs/Marker"):
        fv.marker_arrays(raw[:60])
    with pytest.raises(InputError, match=f"^{TOPIC_MAP_MESH}: not a valid"):
        fv.marker_arrays(b"\x07\x07\x00\x00" + raw[4:])
    cube = bytearray(mesh_marker(np.zeros((3, 3)), np.zeros(3, int), STAMP, "map", ns=""))
    # type sits after the stamp, "map" and the empty namespace: 4 + 8 + (4 + 4) + (4 + 1, aligned to 4 = 8) + id 4
    offset = 4 + 8 + 8 + 8 + 4
    assert int.from_bytes(cube[offset:offset + 4], "little") == 11
    cube[offset:offset + 4] = (1).to_bytes(4, "little")
    with pytest.raises(InputError, match="type 1, expected TRIANGLE_LIST"):
        fv.marker_arrays(bytes(cube))


def test_round_status_and_progress_messages(tmp_path):
    from uda_ros.graph.progress import write_progress

    assert fv.round_status('{"round": 0, "state": "training"}') == {"round": 0, "state": "training"}
    assert fv.round_status("not json") == {"text": "not json"}
    write_progress(tmp_path, "bag_player_node", {"played": 3, "frames": 10})
    msg = fv.progress_message(tmp_path)
    assert msg["status"] == "played 3/10" and msg["round"] is None and msg["nodes"]["bag_player_node"]["played"] == 3


def test_shipped_layout_is_the_generated_one_and_names_the_bridge_channels():
    text = (ROOT / "config" / "foxglove_layout.json").read_text()
    assert text == fv.layout_json(), "regenerate: python -m uda_ros.graph.foxglove_view > config/foxglove_layout.json"

    def strings(node):
        if isinstance(node, dict):
            for k, v in node.items():
                yield k
                yield from strings(v)
        elif isinstance(node, list):
            for v in node:
                yield from strings(v)
        elif isinstance(node, str):
            yield node

    found = set(strings(json.loads(text)))
    for topic in [TOPIC_COLOR, *fv.LABEL_COLOR_TOPICS.values(), TOPIC_MAP_MESH, TOPIC_POSE, TOPIC_ROUND_STATUS,
                  TOPIC_DIAGNOSTICS]:
        assert topic in found, topic

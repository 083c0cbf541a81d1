"""The Foxglove bridge node live: a WebSocket client (as Foxglove is) connects, subscribes, and is shown the graph."""

from __future__ import annotations

import base64
import json
import re
import struct
import time

import numpy as np
import pytest

from foxglove_proto import Proto
from graph_helpers import Graph
from uda_ros.constants import NYU40_PALETTE, TOPIC_COLOR, TOPIC_PREDICTION
from uda_ros.graph import TOPIC_MAP_MESH
from uda_ros.graph import foxglove_view as fv

SUBPROTOCOL = "foxglove.sdk.v1"  # foxglove-sdk 0.30's server refuses the older foxglove.websocket.v1
MESSAGE_DATA = 0x01


def _palette_only(rgb: np.ndarray) -> bool:
    colours = {tuple(c) for c in rgb.reshape(-1, 3).tolist()}
    return colours <= {tuple(c) for c in NYU40_PALETTE.tolist()}


@pytest.mark.ros
def test_a_websocket_client_sees_images_the_mesh_and_the_pose_while_a_bag_plays(tmp_path, sim_bag, random_model):
    from websockets.sync.client import connect

    run = tmp_path / "run"
    g = Graph(tmp_path)
    received: dict[str, list[dict]] = {}
    try:
        g.start("segmentation_node", f"model:={random_model}", f"run_dir:={run}")
        g.start("mapping_node", f"run_dir:={run}", "mesh_period_s:=1.0")
        g.start("foxglove_bridge_node", "port:=0", f"run_dir:={run}", "progress_period_s:=0.5")
        g.wait_log("foxglove_bridge_node", "Foxglove WebSocket server on ws://127.0.0.1:", timeout=60)
        port = int(re.search(r"ws://127\.0\.0\.1:(\d+)", g.log("foxglove_bridge_node")).group(1))
        assert "subscribed" not in g.log("foxglove_bridge_node"), "no viewer yet: the bridge must not subscribe"

        with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            channels: dict[int, dict] = {}
            deadline = time.monotonic() + 20
            wanted = {TOPIC_COLOR, *fv.LABEL_COLOR_TOPICS.values(), TOPIC_MAP_MESH, fv.TOPIC_TF, fv.TOPIC_PROGRESS}
            while not wanted <= {c["topic"] for c in channels.values()}:
                assert time.monotonic() < deadline, f"advertised only {sorted(c['topic'] for c in channels.values())}"
                msg = json.loads(ws.recv(timeout=10))
                if msg["op"] == "advertise":
                    channels.update({c["id"]: c for c in msg["channels"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": cid, "channelId": cid} for cid in channels]}))
            g.wait_log("foxglove_bridge_node", f"a viewer watches {TOPIC_COLOR}: subscribed", timeout=20)
            g.wait_log("foxglove_bridge_node", f"a viewer watches {TOPIC_MAP_MESH}: subscribed", timeout=20)
            g.start("bag_player_node", f"bag:={sim_bag}", f"run_dir:={run}", "adapt_at_end:=false",
                    "wait_for_nodes:=[segmentation_node,mapping_node,foxglove_bridge_node]")

            protos = {cid: Proto(base64.b64decode(c["schema"])) for cid, c in channels.items() if c["encoding"] == "protobuf"}
            needed = {TOPIC_COLOR, TOPIC_PREDICTION + "/color", TOPIC_MAP_MESH, fv.TOPIC_TF, fv.TOPIC_PROGRESS}
            deadline = time.monotonic() + 80

            def complete() -> bool:  # the progress channel also reports the segmentation node's counter by then
                return needed <= set(received) and any("segmented" in m["status"] for m in received[fv.TOPIC_PROGRESS])

            while not complete():
                assert time.monotonic() < deadline, f"only received {sorted(received)}"
                try:
                    data = ws.recv(timeout=2)
                except TimeoutError:
                    continue
                if isinstance(data, str) or data[0] != MESSAGE_DATA:
                    continue
                (cid,) = struct.unpack_from("<I", data, 1)
                c, payload = channels[cid], data[13:]
                decoded = (protos[cid].decode(c["schemaName"], payload) if cid in protos else json.loads(payload))
                received.setdefault(c["topic"], []).append(decoded)
        g.wait_log("foxglove_bridge_node", f"no viewer watches {TOPIC_COLOR}: unsubscribed", timeout=20)
    finally:
        codes = g.stop()
    assert codes == {n: 0 for n in codes}, {n: g.log(n)[-2000:] for n in codes}

    colour = received[TOPIC_COLOR][0]
    assert (colour["width"], colour["height"], colour["encoding"]) == (160, 120, "rgb8")
    labels = received[TOPIC_PREDICTION + "/color"][0]
    rgb = np.frombuffer(labels["data"], np.uint8).reshape(labels["height"], labels["width"], 3)
    assert labels["frame_id"] == "camera_color_optical_frame" and _palette_only(rgb)

    (entity,) = received[TOPIC_MAP_MESH][-1]["entities"]
    (triangles,) = entity["triangles"]
    assert entity["frame_id"] == "map" and len(triangles["points"]) % 3 == 0 and triangles["points"]
    rgb = np.array([[round(255 * c.get(k, 0.0)) for k in "rgb"] for c in triangles["colors"]], np.uint8)
    assert len(rgb) == len(triangles["points"]) and _palette_only(rgb)

    tf = received[fv.TOPIC_TF][0]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "camera_color_optical_frame")
    assert any("segmented" in m["status"] for m in received[fv.TOPIC_PROGRESS])

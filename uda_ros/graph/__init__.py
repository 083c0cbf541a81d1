"""Node-graph core (no ROS imports): message sync, worker slots, adaptation rounds, on-disk frame store.

The ROS 2 nodes in uda_ros/nodes are thin adapters over these and over the pipeline stages. The
topics below are the graph's own protocol, beside the contract topics of uda_ros.constants;
docs/ROBOT.md describes each.
"""

#: std_msgs/String JSON, latched: the player's description of the sequence (test split, ground truth).
TOPIC_SEQUENCE = "/uda/sequence"
#: std_msgs/Header per adapt keyframe (stamp = the keyframe's), from the render node.
TOPIC_KEYFRAME = "/uda/keyframe"
#: std_msgs/Header per keyframe the render node no longer keeps (RoundConfig.keyframe_cap): every store forgets it.
TOPIC_KEYFRAME_DROP = "/uda/keyframe/drop"
#: std_msgs/String JSON, latched: the round the render node has started (index, keyframe stamps, final).
TOPIC_ROUND = "/uda/round"
#: sensor_msgs/Image mono8 per keyframe of a round, stamped like its Y^MC: 1 where the Y^MC pixel came
#: from a real map hit, 0 where it was filled (report.json coverage.mc_hit).
TOPIC_MULTIVIEW_HIT = "/uda/labels/multiview/hit"
#: sensor_msgs/Image mono16 per keyframe of a round, from the refine node when the instance layer is on: the informed
#: prompts' disjoint masks (k = mask k, 0 = none; instance_layer.mask_image), which the render node lifts into 3D.
TOPIC_REFINED_MASKS = "/uda/labels/refined/masks"
#: sensor_msgs/Image mono8 per keyframe, stamped like its Y^IR3D: 1 where a 3D instance painted the pixel
#: (report.json coverage.ir_3d).
TOPIC_INSTANCE3D_HIT = "/uda/labels/refined/instance3d/hit"
#: The render node's instance layer after every round (InstanceLayer.save), relative to the run directory: the
#: mapper colours its mesh by it (mesh_color instance).
INSTANCE_LAYER_FILE = "render/instances.npz"
#: std_msgs/String JSON, latched: the trainer's state of the latest round (collecting, training, done).
TOPIC_ROUND_STATUS = "/uda/round/status"
#: std_msgs/Header per synced frame from the mapper: frame_id "integrated" or "skipped" (flow control).
TOPIC_MAP_INTEGRATED = "/uda/map/integrated"
#: visualization_msgs/Marker TRIANGLE_LIST of the semantic map, NYU40 colours.
TOPIC_MAP_MESH = "/uda/map/mesh"
#: std_msgs/UInt8MultiArray, latched (the newest file's chunks): the deployed checkpoint's bytes, beside its path on
#: /uda/model/update, for a segmentation node on another host (graph/transfer.py, nodes/messages.FilePublisher).
TOPIC_MODEL_CHUNKS = "/uda/model/update/chunks"
#: std_msgs/String JSON {"node": name, ...its counters}, latched per node: what RUN_DIR/status/<node>.json holds,
#: for the trainer's report (the other nodes' settings and busy seconds) when they run on other hosts.
TOPIC_NODE_STATUS = "/uda/status"
#: diagnostic_msgs/DiagnosticArray, one status a node about once a second (graph/health.py): the ROS convention
#: rqt_robot_monitor and Foxglove's Diagnostics panels read.
TOPIC_DIAGNOSTICS = "/diagnostics"
#: std_srvs/Trigger on the render node: start an end-of-sequence round now.
SERVICE_ADAPT = "/uda/adapt"
#: std_srvs/Trigger on the mapper: write a map snapshot now; the response message is its path (the render node
#: reads it, so the two run on one host: docs/ROBOT.md).
SERVICE_MAP_SNAPSHOT = "/uda/map/snapshot"


def color_topic(label_topic: str) -> str:
    """Where the NYU40-palette image of a label topic goes (nodes/messages.LabelPublisher)."""
    return label_topic.rstrip("/") + "/color"

# Parameters of the uda_ros node graph (ROS 2 parameter-file format). `uda-ros graph` (scripts/run_graph.sh) passes
# this file to every node (--ros-args --params-file) and sets run_dir, bag and output itself.
# Each node documents its parameters: `<node> --ros-args -p ...`, or see docs/ROBOT.md.
# Topic names are the contract defaults; remap them (--ros-args -r) or set the *_topic parameters.

segmentation_node:
# Colour -> Y* on /uda/labels/prediction, the weights hot-swapped from the trainer's checkpoints.
  ros__parameters:
    # subscription queue depth
    qos_depth: 10
    # reliable or best_effort (for camera drivers that publish best effort)
    qos_reliability: reliable
    # seconds between progress lines
    log_period_s: 10.0
    # raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)
    color_transport: raw
    # raw colour topic (rgb8 or bgr8)
    color_topic: /camera/color/image_raw
    # compressed colour topic (jpeg or png)
    color_compressed_topic: /camera/color/image_raw/compressed
    # source checkpoint to start with (empty: the committed default model, or the paper's: docs/ADAPTATION.md)
    model: ''
    # run directory (progress in RUN_DIR/status); uda-ros graph sets it
    run_dir: runs/graph
    # torch device: cpu or cuda
    device: cpu
    # mono8 NYU40 prediction, same header as the colour image
    prediction_topic: /uda/labels/prediction
    # std_msgs/String checkpoint paths to hot-swap
    model_update_topic: /uda/model/update
    # the checkpoints' bytes in chunks (std_msgs/UInt8MultiArray), from a trainer on another host
    model_chunks_topic: /uda/model/update/chunks
    # largest checkpoint accepted over model_chunks_topic (MiB)
    model_transfer_max_mb: 1024.0
    # a checkpoint transfer that gets no chunk for this long is dropped (the current model stays)
    model_transfer_timeout_s: 30.0
    # torch intra-op threads (0: torch's default)
    torch_threads: 0
    # also publish the labels in the NYU40 palette (rgb8) on <label topic>/color while subscribed
    color_labels: true

mapping_node:
# Depth + pose + Y* (exact stamps) -> the semantic TSDF, its snapshots and the RViz mesh.
  ros__parameters:
    # subscription queue depth
    qos_depth: 10
    # reliable or best_effort (for camera drivers that publish best effort)
    qos_reliability: reliable
    # seconds between progress lines
    log_period_s: 10.0
    # after the clock goes back (a bag played again, a new walk, a reset clock: every synced topic behind the frames
    # matched): keep_map (go on with the map and keyframes) or reset_map (an empty map; earlier keyframes dropped); the
    # same in every node (docs/ROBOT.md "Faults and restarts")
    on_time_jump: keep_map
    # seconds of input without output after which the node logs that it is stalled, and why
    stall_s: 30.0
    # depth image (16UC1 mm or 32FC1 m), registered to colour
    depth_topic: /camera/depth/image_raw
    # geometry_msgs/PoseStamped T_world_camera (optical frame)
    pose_topic: /camera/pose
    # Y* mono8 labels to fuse
    prediction_topic: /uda/labels/prediction
    # camera intrinsics (the latest is used)
    camera_info_topic: /camera/color/camera_info
    # run directory (snapshot default: RUN_DIR/mapping/map.npz); uda-ros graph sets it
    run_dir: runs/graph
    # map snapshot file (empty: RUN_DIR/mapping/map.npz), read by the render node, which runs on this host
    snapshot: ''
    # voxel size in metres (a restored snapshot keeps its own)
    voxel_size: 0.05
    # hard cap on the map's voxel storage
    memory_budget_mb: 2048.0
    # resume from the snapshot file when it exists (a restarted mapper goes on where it was)
    restore: true
    # integrated frames between periodic snapshots (0: only on request and shutdown)
    snapshot_every: 50
    # seconds between mesh markers (visualization_msgs/Marker on /uda/map/mesh; 0: off)
    mesh_period_s: 5.0
    # triangles per mesh marker at most
    mesh_max_triangles: 30000
    # mesh vertex colours: class (NYU40 palette) or instance (a colour per 3D instance of the render node's instance
    # layer; by class until its first round)
    mesh_color: class
    # instance layer file for mesh_color instance (empty: RUN_DIR/render/instances.npz), written by the render node
    # after every round
    instances_file: ''
    # messages buffered per topic while waiting for the rest of a frame
    sync_capacity: 30

render_node:
# Keyframe selection, the adaptation rounds and Y^MC rendered from the map's snapshot.
  ros__parameters:
    # after the clock goes back (a bag played again, a new walk, a reset clock: every synced topic behind the frames
    # matched): keep_map (go on with the map and keyframes) or reset_map (an empty map; earlier keyframes dropped); the
    # same in every node (docs/ROBOT.md "Faults and restarts")
    on_time_jump: keep_map
    # seconds of input without output after which the node logs that it is stalled, and why
    stall_s: 30.0
    # subscription queue depth
    qos_depth: 10
    # reliable or best_effort (for camera drivers that publish best effort)
    qos_reliability: reliable
    # seconds between progress lines
    log_period_s: 10.0
    # geometry_msgs/PoseStamped T_world_camera (optical frame)
    pose_topic: /camera/pose
    # camera intrinsics (the latest is used)
    camera_info_topic: /camera/color/camera_info
    # Y^MC mono8 per keyframe, stamped like the keyframe
    multiview_topic: /uda/labels/multiview
    # run directory (state in RUN_DIR/render)
    run_dir: runs/graph
    # map snapshot to render from when the mapper's snapshot service does not answer (empty: RUN_DIR/mapping/map.npz)
    snapshot: ''
    # Y^MC pixels without a map hit: nearest (the class of the nearest pixel with a hit: dense, as the paper) or none
    # (left 0)
    mc_fill: nearest
    # end_of_sequence or every_n_keyframes (online rounds; run_graph.sh --rounds-every N)
    mode: end_of_sequence
    # every_n_keyframes: new keyframes per round
    every_n: 50
    # every_n_keyframes: previous (each round fine-tunes the round before's models on its new keyframes + the replay
    # memory) or cumulative (the source model on every keyframe kept)
    continual: previous
    # previous: earlier keyframes replayed per round, balanced over the rooms seen (0: none)
    replay: 100
    # keyframes kept at most, the oldest not in the replay memory dropped first (0: all)
    keyframe_cap: 0
    # every n-th posed adapt frame is a keyframe candidate (1 and no thresholds: every adapt frame, as `uda-ros adapt`)
    keyframe_stride: 1
    # candidate needs this much motion since the last keyframe (0: off)
    min_translation_m: 0.0
    # ... or this much rotation (0: off)
    min_rotation_deg: 0.0
    # lift the refine node's masks of each round's keyframes into a 3D instance layer and publish Y^IR3D (strategies
    # ir_3d, ir_g3d: uda-ros graph sets it)
    instance_layer: false
    # the refine node's mask images, with instance_layer
    masks_topic: /uda/labels/refined/masks
    # Y^IR3D mono8 per keyframe, with instance_layer
    instance3d_topic: /uda/labels/refined/instance3d
    # with instance_layer: a round paints Y^IR3D once no mask image came for this long (a keyframe without masks keeps
    # its Y^MC)
    masks_timeout_s: 120.0
    # seconds to wait for the mapper's snapshot
    snapshot_timeout_s: 60.0
    # seconds to wait for the trainer to collect a round
    handshake_timeout_s: 30.0
    # seconds a due round waits for the trainer's previous round
    round_wait_s: 3600.0
    # also publish the labels in the NYU40 palette (rgb8) on <label topic>/color while subscribed
    color_labels: true

refine_node:
# Colour + Y^MC (+ depth and intrinsics for the geometric segmenter) -> Y^IR grid / informed.
  ros__parameters:
    # subscription queue depth
    qos_depth: 10
    # reliable or best_effort (for camera drivers that publish best effort)
    qos_reliability: reliable
    # seconds between progress lines
    log_period_s: 10.0
    # after the clock goes back (a bag played again, a new walk, a reset clock: every synced topic behind the frames
    # matched): keep_map (go on with the map and keyframes) or reset_map (an empty map; earlier keyframes dropped); the
    # same in every node (docs/ROBOT.md "Faults and restarts")
    on_time_jump: keep_map
    # seconds of input without output after which the node logs that it is stalled, and why
    stall_s: 30.0
    # raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)
    color_transport: raw
    # raw colour topic (rgb8 or bgr8)
    color_topic: /camera/color/image_raw
    # compressed colour topic (jpeg or png)
    color_compressed_topic: /camera/color/image_raw/compressed
    # depth image registered to colour
    depth_topic: /camera/depth/image_raw
    # camera intrinsics (the latest is used)
    camera_info_topic: /camera/color/camera_info
    # 16UC1 instance ids (segmenter oracle only)
    instance_topic: /camera/instance/ground_truth
    # Y^MC input
    multiview_topic: /uda/labels/multiview
    # Y^IR from grid prompts
    grid_topic: /uda/labels/refined/grid
    # Y^IR from informed prompts
    informed_topic: /uda/labels/refined/informed
    # refined sets to produce: ir_g (grid), ir_i (informed)
    label_sets: [ir_g, ir_i]
    # also publish the informed prompts' masks of every Y^MC on masks_topic, for the render node's 3D instance layer
    # (strategies ir_3d, ir_g3d: uda-ros graph sets it)
    instance_masks: false
    # mono16 mask images (k = mask k, 0 = none) per keyframe
    masks_topic: /uda/labels/refined/masks
    # promptable segmenter: geometric (no weights), sam (sam_checkpoint) or oracle (instance ground truth)
    segmenter: geometric
    # Ultralytics SAM checkpoint for segmenter sam
    sam_checkpoint: ''
    # torch device for segmenter sam
    device: cpu
    # grid prompt spacing d in pixels
    grid_spacing: 32
    # informed prompts: smallest Y^MC component a, fraction of the image
    min_area_frac: 0.001
    # run directory (keyframe cache in RUN_DIR/refine); uda-ros graph sets it
    run_dir: runs/graph
    # messages buffered per topic while waiting for the rest of a frame
    sync_capacity: 30
    # Y^MC images queued for refinement
    queue_capacity: 1000
    # also publish the labels in the NYU40 palette (rgb8) on <label topic>/color while subscribed
    color_labels: true

trainer_node:
# Collects the training pairs, fine-tunes per round, hands the deployed model over, writes the report.
  ros__parameters:
    # strategy whose model the segmentation node gets (when `deploy` says): mc, ir_g, ir_i, ir_gi, ir_3d, ir_g3d
    strategy: ir_gi
    # strategies trained (pt: the source model as is) and evaluated in every round (report.json)
    strategies: [pt, mc, ir_g, ir_i, ir_gi]
    # fine-tuning epochs (ir_gi runs half)
    epochs: 10
    # learning rate (Adam)
    lr: 1.0e-05
    # batch size
    batch_size: 4
    # keep BatchNorm statistics frozen while fine-tuning (batch 4 of one room is one view's)
    freeze_batchnorm: true
    # fine-tuning loss: ce or softmax_ce (the paper's code)
    loss: ce
    # training seed
    seed: 0
    # torch device: cpu or cuda
    device: cpu
    # processes fine-tuning strategies side by side (0: one per strategy up to one per CPU core)
    train_workers: 0
    # rows per figure of the report
    figure_rows: 4
    # none (every pseudo-label pixel counts) or confidence (pixels whose map confidence on
    # /uda/labels/multiview/confidence is below pseudo_threshold are ignored; docs/ADAPTATION.md)
    pseudo_weight: none
    # with pseudo_weight confidence: the confidence (0..1) a pixel needs
    pseudo_threshold: 0.5
    # raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)
    color_transport: raw
    # raw colour topic (rgb8 or bgr8)
    color_topic: /camera/color/image_raw
    # compressed colour topic (jpeg or png)
    color_compressed_topic: /camera/color/image_raw/compressed
    # after the clock goes back (a bag played again, a new walk, a reset clock: every synced topic behind the frames
    # matched): keep_map (go on with the map and keyframes) or reset_map (an empty map; earlier keyframes dropped); the
    # same in every node (docs/ROBOT.md "Faults and restarts")
    on_time_jump: keep_map
    # seconds of input without output after which the node logs that it is stalled, and why
    stall_s: 30.0
    # subscription queue depth
    qos_depth: 10
    # reliable or best_effort (for camera drivers that publish best effort)
    qos_reliability: reliable
    # seconds between progress lines
    log_period_s: 10.0
    # run directory: report.json, report.md; state in RUN_DIR/trainer
    run_dir: runs/graph
    # source checkpoint every strategy is fine-tuned from (empty: the committed default)
    model: ''
    # Y* of the current model
    prediction_topic: /uda/labels/prediction
    # mono8 ground truth (evaluation only)
    semantic_gt_topic: /camera/semantic/ground_truth
    # 16UC1 instance ids (evaluation only: report.json instance_purity)
    instance_gt_topic: /camera/instance/ground_truth
    # Y^MC
    multiview_topic: /uda/labels/multiview
    # Y^IR grid
    grid_topic: /uda/labels/refined/grid
    # Y^IR informed
    informed_topic: /uda/labels/refined/informed
    # Y^IR3D (strategies ir_3d, ir_g3d)
    instance3d_topic: /uda/labels/refined/instance3d
    # where new checkpoint paths are published
    model_update_topic: /uda/model/update
    # where new checkpoints' bytes go, in chunks (for segmentation nodes on other hosts)
    model_chunks_topic: /uda/model/update/chunks
    # bytes per chunk on model_chunks_topic, in KiB
    model_chunk_kb: 1024
    # messages buffered per topic while waiting for the rest of a frame
    sync_capacity: 30
    # a round trains once no label arrived for this long
    label_timeout_s: 60.0
    # after this long a round stops waiting for keyframes whose colour/Y* were never stored
    frame_grace_s: 5.0
    # score every round on this bag read from disk, with its rooms (an experiment's second walk, run_graph.sh --rounds-
    # every: BAG2; empty: the test frames received so far)
    test_bag: ''
    # source-domain bags every round's models are also scored on, their frames pooled (forgetting: run_graph.sh makes
    # them; empty: none)
    source_test_bags: []
    # labelled source-domain frames every round also fine-tunes on, against forgetting (0: none; picked evenly from
    # source_replay_bags; run_graph.sh --source-replay)
    source_replay: 0
    # bags of labelled source-domain frames (e.g. rooms the source model was trained on) to rehearse with
    source_replay_bags: []
    # when the deployed strategy's model goes to the segmentation node: final (after the final round: the map takes Y*
    # of the source model all along), every_round (later Y* come from adapted models: a self-training loop) or never
    deploy: final
    # torch intra-op threads (0: torch's default)
    torch_threads: 0

bag_player_node:
# Plays a contract bag frame by frame (`bag` is required), marks its test split, starts the final round.
  ros__parameters:
    # after the clock goes back (a bag played again, a new walk, a reset clock: every synced topic behind the frames
    # matched): keep_map (go on with the map and keyframes) or reset_map (an empty map; earlier keyframes dropped); the
    # same in every node (docs/ROBOT.md "Faults and restarts")
    on_time_jump: keep_map
    # contract bag to play (rosbag2 directory or .mcap)
    bag: ''
    # real-time factor (0: as fast as flow control allows)
    rate: 0.0
    # real-time factor of the test frames, which are only evaluated (-1: rate; 0: as fast as flow control allows)
    test_rate: -1.0
    # wait for the graph's acknowledgements of each frame
    flow_control: true
    # pause while a round announced on /uda/round is not done (an experiment's lockstep: no round is coalesced)
    pause_for_rounds: false
    # seconds to wait for one frame's acknowledgements
    ack_timeout_s: 30.0
    # times an unacknowledged frame is sent again (flow control), e.g. to a node restarted mid-run
    resend_attempts: 3
    # topics that must echo every frame's stamp
    wait_for: [/uda/labels/prediction]
    # topics that must echo the stamp of frames with a pose
    wait_for_posed: [/uda/map/integrated]
    # node names whose subscriptions must be up before playing (run_graph.sh passes the nodes it started)
    wait_for_nodes: []
    # seconds to wait for those nodes
    startup_timeout_s: 300.0
    # pause after they are up, for DDS matching
    start_delay_s: 1.0
    # leading fraction of the frames that adapt; the rest test
    adapt_fraction: 0.8
    # second sequence to test on, played after the bag (then every frame of bag adapts), as `uda-ros adapt --test-bag`
    # (run_graph.sh --test-bag)
    test_bag: ''
    # colour encoding: rgb8, bgr8, jpeg or png (lossy jpeg changes Y* against uda-ros adapt)
    color_format: rgb8
    # depth encoding: 32FC1 (lossless) or 16UC1
    depth_encoding: 32FC1
    # call /uda/adapt after the last frame
    adapt_at_end: true
    # seconds between the last frame and /uda/adapt
    settle_s: 2.0
    # seconds to wait for the /uda/adapt service
    adapt_timeout_s: 60.0
    # run directory (progress in RUN_DIR/player)
    run_dir: runs/graph
    # skip the frames a previous run of this player already sent
    resume: true
    # publisher queue depth
    qos_depth: 10
    # times the bag is played in a row; each pass after the first goes back in time, which the nodes handle as
    # on_time_jump says (a resumed player resumes the first)
    passes: 1

bag_recorder_node:
# Chosen topics into an MCAP rosbag2 directory, renamed into place when the node shuts down cleanly.
  ros__parameters:
    # rosbag2 directory to write (must not exist yet); uda-ros graph sets it
    output: ''
    # topics to record; the palette images, /camera/pose, /uda/round/status and /diagnostics too, so that
    # config/foxglove_layout.json shows the recording. The colour image is in the input bag (open both in Foxglove); add
    # /uda/map/mesh to record the mesh, which makes the mapper build one every mesh_period_s (CPU it otherwise spends on
    # mapping)
    topics: [/uda/labels/prediction, /uda/labels/multiview, /uda/labels/refined/grid, /uda/labels/refined/informed,
             /uda/labels/refined/instance3d, /uda/labels/multiview/confidence, /uda/model/update,
             /uda/labels/prediction/color, /uda/labels/multiview/color, /uda/labels/refined/grid/color,
             /uda/labels/refined/informed/color, /uda/labels/refined/instance3d/color, /camera/pose, /uda/round/status,
             /diagnostics]
    # subscription queue depth (recording should not lose messages)
    qos_depth: 1000
    # MCAP chunk compression: none or zstd (run_graph.sh --record-compression zstd)
    compression: none

pose_relay_node:
# run_graph.sh --pose-relay, or on a robot: body poses -> /camera/pose (docs/ROBOT.md).
  ros__parameters:
    # subscription and publisher queue depth
    qos_depth: 100
    # reliable or best_effort (for camera drivers that publish best effort)
    qos_reliability: reliable
    # seconds between progress lines
    log_period_s: 10.0
    # body poses of the robot (odometry or SLAM)
    input_topic: /odom
    # odometry (nav_msgs/Odometry) or pose_stamped (geometry_msgs/PoseStamped)
    input_type: odometry
    # topic whose stamps the camera poses get
    stamp_topic: /camera/color/camera_info
    # camera_info, image or compressed_image
    stamp_type: camera_info
    # geometry_msgs/PoseStamped T_world_camera (optical frame)
    output_topic: /camera/pose
    # camera optical frame origin in the body frame (m)
    extrinsic_translation: [0.0, 0.0, 0.0]
    # body -> camera optical frame rotation, quaternion x, y, z, w (default: the REP-103 body -> optical rotation, no
    # offset)
    extrinsic_rotation: [-0.5, 0.5, -0.5, 0.5]
    # a body pose farther than this from an image stamp is not used
    tolerance_s: 0.05
    # an image stamp waits this long (in image time) for a body pose after it
    wait_s: 1.0
    # frame_id of the published poses (empty: the body poses' own)
    world_frame: ''

foxglove_bridge_node:
# The graph live in Foxglove over WebSocket: run_graph.sh --foxglove [PORT]; layout: config/foxglove_layout.json.
  ros__parameters:
    # image and pose subscription queue depth
    qos_depth: 2
    # best_effort (a slow viewer never holds a publisher up) or reliable
    qos_reliability: best_effort
    # seconds between progress lines
    log_period_s: 10.0
    # raw (sensor_msgs/Image) or compressed (sensor_msgs/CompressedImage)
    color_transport: raw
    # raw colour topic (rgb8 or bgr8)
    color_topic: /camera/color/image_raw
    # compressed colour topic (jpeg or png)
    color_compressed_topic: /camera/color/image_raw/compressed
    # address to serve on (127.0.0.1: this host only)
    host: 127.0.0.1
    # WebSocket port (0: any free port, logged)
    port: 8765
    # run directory whose RUN_DIR/status is served on /uda/progress; uda-ros graph sets it
    run_dir: runs/graph
    # rgb8 NYU40-palette label topics (<label topic>/color) to serve
    label_color_topics: [/uda/labels/prediction/color, /uda/labels/multiview/color, /uda/labels/refined/grid/color,
                         /uda/labels/refined/informed/color, /uda/labels/refined/instance3d/color]
    # geometry_msgs/PoseStamped T_world_camera
    pose_topic: /camera/pose
    # child frame of the camera transform on /tf
    camera_frame: camera_color_optical_frame
    # visualization_msgs/Marker TRIANGLE_LIST of the semantic map
    mesh_topic: /uda/map/mesh
    # the trainer's std_msgs/String JSON round status
    round_status_topic: /uda/round/status
    # seconds between /uda/progress messages (0: off)
    progress_period_s: 2.0

graph_launcher:                    # `uda-ros graph` (scripts/run_graph.sh) itself; no node reads this section
  ros__parameters:
    timeout_s: 7200.0              # --timeout's default
    status_period_s: 10.0          # between two status lines
    stop_timeout_s: 30.0           # after SIGINT, before a node is killed
    deploy_wait_s: 60.0            # for the segmentation node to run the last model, after the report
    forgetting_seeds: [50, 51, 52, 53, 54]   # --rounds-every: held-out source rooms every round is scored on
    forgetting_frames: 20
    forgetting_frame_period_s: 1.0 # 20 frames 1 s apart: the room, not one corner of it
    rehearsal_seeds: [0, 1, 2, 3, 4]         # --source-replay K: source rooms the K frames are picked from, evenly
    rehearsal_frame_factor: 3      # frames simulated per frame picked: those picked lie 0.3 s apart
    rehearsal_frame_period_s: 0.1

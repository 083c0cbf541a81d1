#!/usr/bin/env bash
# Runs the uda_ros node graph on a bag, every node its own process, until the adaptation round(s)
# are done; leaves RUNDIR/report.json + report.md as `uda-ros adapt` does.
#
#   scripts/run_graph.sh BAG [--test-bag BAG2] [--rounds-every N [--replay M] [--continual previous|cumulative]]
#                            [--source-replay K]
#                            [--record OUTBAG [--record-compression zstd]] [--config FILE] [--name NAME]
#                            [--out RUNDIR] [--timeout SECONDS] [--resume] [--quiet] [--foxglove [PORT]] [--pose-relay]
#                            [--nodes all|trainer|robot|NODE,...] [--domain ID] [--discovery RANGE] [--peers ADDRESSES]
#                            [-p NODE:PARAM:=VALUE ...]
#
# --test-bag: cross-sequence protocol (all of BAG adapts, BAG2 is the test set), as `uda-ros adapt`.
# --rounds-every N: a round every N keyframes while mapping (and the final one), continual: each fine-tunes the
#   round before's models on its new keyframes plus a replay memory of M earlier ones balanced over the rooms
#   (--replay, default 100; 0: none); --continual cumulative: each from the source model on every keyframe. Every
#   round's models are scored on BAG2 read from disk (rooms seen / not yet entered) and on 100 source-domain frames
#   of the 5 held-out source rooms (RUNDIR/source_test, forgetting): report.json "rounds" and rounds.png (docs/ROBOT.md).
# --source-replay K: every round also fine-tunes on K labelled source-domain frames, picked evenly from 5 rooms the
#   default model was trained on (one of each type, written into RUNDIR/source_replay); against forgetting.
# RUNDIR defaults to runs/NAME (NAME: the bag's name); it must not exist unless --resume is given.
# --record-compression zstd: the recording's MCAP chunks zstd-compressed (Foxglove, rosbags and the mcap reader open it).
# --foxglove: also serve the graph to Foxglove on ws://127.0.0.1:PORT (default 8765; layout config/foxglove_layout.json).
# --pose-relay: the bag's poses are of the robot's body: played on /body/pose, pose_relay_node makes /camera/pose
#   (its extrinsic: the pose_relay_node section of the parameter file, or -p pose_relay_node:extrinsic_translation:=[..]).
# -p sets one node's parameter, e.g. -p trainer_node:epochs:=1 -p render_node:mode:=every_n_keyframes.
# --nodes: only these nodes, for a graph over two hosts with no shared filesystem (docs/ROBOT.md): `--nodes trainer`
#   on the GPU workstation, `--nodes robot` (every other node, the player with BAG included) on the robot, each with
#   its own RUNDIR and the same options otherwise. mapping_node and render_node always run on one host. Where the
#   trainer runs, the run ends with its report once the segmentation node runs the last model; elsewhere once the
#   trainer has finished the final round and the segmentation node here runs its model. BAG only with the player.
# --domain, --discovery LOCALHOST|SUBNET|SYSTEM_DEFAULT, --peers "ADDR;ADDR": ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE
#   and ROS_STATIC_PEERS for the nodes. --nodes other than all needs the same domain on every host (--domain or
#   ROS_DOMAIN_ID) and discovers over SUBNET unless told otherwise (LOCALHOST with --peers: only those hosts).
# Every 10 s a status line from the nodes' own counters (RUN/status), and a line per finished round; --quiet: none.
# DDS traffic stays on this host in a private domain (scripts/ros_env.sh) unless ROS_DOMAIN_ID /
# ROS_AUTOMATIC_DISCOVERY_RANGE are set. Exit status: 0 when the run ended as above and every node
# ran and stopped cleanly; 1 when a node died, the timeout passed or a node had to be killed; 2 for bad usage.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

usage() { sed -n '2,37p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; exit 2; }
die() { echo "run_graph: error: $*" >&2; exit 2; }

ALL_NODES="segmentation_node mapping_node render_node refine_node trainer_node bag_recorder_node pose_relay_node foxglove_bridge_node bag_player_node"
BAG="" TEST_BAG="" ROUNDS_EVERY="" REPLAY="" CONTINUAL="" SOURCE_REPLAY=0 RECORD="" RECORD_COMPRESSION="" CONFIG="$ROOT/config/uda_ros.yaml" NAME="" OUT="" TIMEOUT=7200 RESUME=0 QUIET=0 FOXGLOVE="" POSE_RELAY=0
SELECT=all DOMAIN="" DISCOVERY="" PEERS=""
declare -A EXTRA=()
while [ $# -gt 0 ]; do
  case "$1" in
    --test-bag) TEST_BAG="${2:?--test-bag needs BAG2}"; shift 2 ;;
    --rounds-every) ROUNDS_EVERY="${2:?--rounds-every needs N}"; shift 2 ;;
    --replay) REPLAY="${2:?--replay needs M}"; shift 2 ;;
    --continual) CONTINUAL="${2:?--continual needs previous or cumulative}"; shift 2 ;;
    --source-replay) SOURCE_REPLAY="${2:?--source-replay needs K}"; shift 2 ;;
    --record) RECORD="${2:?--record needs OUTBAG}"; shift 2 ;;
    --record-compression) RECORD_COMPRESSION="${2:?--record-compression needs none or zstd}"; shift 2 ;;
    --config) CONFIG="${2:?--config needs FILE}"; shift 2 ;;
    --name) NAME="${2:?--name needs NAME}"; shift 2 ;;
    --out) OUT="${2:?--out needs RUNDIR}"; shift 2 ;;
    --timeout) TIMEOUT="${2:?--timeout needs SECONDS}"; shift 2 ;;
    --resume) RESUME=1; shift ;;
    --quiet) QUIET=1; shift ;;
    --pose-relay) POSE_RELAY=1; shift ;;
    --nodes) SELECT="${2:?--nodes needs all, trainer, robot or NODE,...}"; shift 2 ;;
    --domain) DOMAIN="${2:?--domain needs ID}"; shift 2 ;;
    --discovery) DISCOVERY="${2:?--discovery needs LOCALHOST, SUBNET or SYSTEM_DEFAULT}"; shift 2 ;;
    --peers) PEERS="${2:?--peers needs ADDR;ADDR}"; shift 2 ;;
    --foxglove) FOXGLOVE=8765; shift
                if [ $# -gt 0 ] && [[ "$1" =~ ^[0-9]+$ ]]; then FOXGLOVE="$1"; shift; fi ;;
    -p) spec="${2:?-p needs NODE:PARAM:=VALUE}"; node="${spec%%:*}"
        [ "$node" != "$spec" ] || die "-p $spec: expected NODE:PARAM:=VALUE"
        case " $ALL_NODES " in *" $node "*) ;; *) die "-p $spec: no node $node (nodes: $ALL_NODES)" ;; esac
        EXTRA[$node]="${EXTRA[$node]:-}"$'\n'"${spec#*:}"; shift 2 ;;
    -h|--help) usage ;;
    -*) die "unknown option $1" ;;
    *) [ -z "$BAG" ] || die "one BAG only (got $BAG and $1)"; BAG="$1"; shift ;;
  esac
done
NODES=(segmentation_node mapping_node render_node refine_node trainer_node)
[ -z "$RECORD" ] || NODES+=(bag_recorder_node)
[ "$POSE_RELAY" = 0 ] || NODES+=(pose_relay_node)
# The player waits for every node of the graph, on this host or another (DDS discovery sees them all).
waited="$(IFS=,; echo "${NODES[*]}")"
[ -z "$FOXGLOVE" ] || NODES+=(foxglove_bridge_node)  # a viewer, not waited for: the graph runs the same without it
NODES+=(bag_player_node)
case "$SELECT" in
  all) ;;
  trainer) NODES=(trainer_node) ;;
  robot) NODES=("${NODES[@]/trainer_node}") ;;
  *) IFS=, read -ra wanted <<< "$SELECT"
     for node in "${wanted[@]}"; do
       case " ${NODES[*]} " in *" $node "*) ;; *) die "--nodes: $node is not a node these options start (${NODES[*]})" ;; esac
     done
     chosen=(); for node in "${NODES[@]}"; do case ",$SELECT," in *",$node,"*) chosen+=("$node") ;; esac; done
     NODES=("${chosen[@]}") ;;
esac
read -ra NODES <<< "${NODES[*]}"  # drop the blank that robot's removal leaves
# source_bags DIR SEEDS FRAMES PERIOD: one source-domain bag RUN/DIR/seedN per seed of uda_ros.sim.seeds.SEEDS
# (an expression such as 'SOURCE_TRAIN_SEEDS[:5]'), kept when current; prints their paths joined by commas, for a
# string-array parameter (in $(...), so a failure prints the error and returns 1 for the caller to exit).
source_bags() {
  local seed seeds bags=()
  seeds="$("$ROOT/.venv/bin/python" -c "from uda_ros.sim import seeds; print(*seeds.$2)")" \
    || { echo "run_graph: error: no seeds uda_ros.sim.seeds.$2" >&2; return 1; }
  for seed in $seeds; do
    "$ROOT/.venv/bin/uda-ros" sim --domain source --seed "$seed" --frames "$3" --frame-period "$4" \
      --out "$RUN/$1/seed$seed" --keep-current >/dev/null 2>&1 \
      || { echo "run_graph: error: could not write the source-domain frames $RUN/$1/seed$seed" >&2; return 1; }
    bags+=("$RUN/$1/seed$seed")
  done
  (IFS=,; echo "${bags[*]}")
}
has() { case " ${NODES[*]} " in *" $1 "*) return 0 ;; esac; return 1; }
if { has mapping_node && ! has render_node; } || { has render_node && ! has mapping_node; }; then
  die "--nodes: mapping_node and render_node run on one host (the render node reads the mapper's map snapshot file; docs/ROBOT.md)"
fi

if has bag_player_node; then
  [ -n "$BAG" ] || usage
  [ -e "$BAG" ] || die "$BAG: no such bag"
  [ -z "$TEST_BAG" ] || [ -e "$TEST_BAG" ] || die "$TEST_BAG: no such bag"
else
  [ -z "$BAG" ] || die "$BAG: the bag is played by bag_player_node, which --nodes $SELECT does not start"
  [ -n "$OUT$NAME" ] || die "--nodes $SELECT: give --out RUNDIR or --name NAME (there is no bag to name the run after)"
fi
[ -f "$CONFIG" ] || die "$CONFIG: no such parameter file"
[ -z "$ROUNDS_EVERY" ] || [[ "$ROUNDS_EVERY" =~ ^[1-9][0-9]*$ ]] || die "--rounds-every $ROUNDS_EVERY: expected a keyframe count >= 1"
[ -z "$REPLAY" ] || [[ "$REPLAY" =~ ^[0-9]+$ ]] || die "--replay $REPLAY: expected a keyframe count >= 0"
case "$CONTINUAL" in ""|previous|cumulative) ;; *) die "--continual $CONTINUAL: expected previous or cumulative" ;; esac
[ -n "$ROUNDS_EVERY" ] || [ -z "$REPLAY$CONTINUAL" ] || die "--replay and --continual need --rounds-every N"
[ -z "$RECORD" ] || [ ! -e "$RECORD" ] || die "$RECORD: already exists"
case "$RECORD_COMPRESSION" in ""|none|zstd) ;; *) die "--record-compression $RECORD_COMPRESSION: expected none or zstd" ;; esac
[ -z "$RECORD_COMPRESSION" ] || [ -n "$RECORD" ] || die "--record-compression needs --record OUTBAG"
[ -z "$DOMAIN" ] || [[ "$DOMAIN" =~ ^[0-9]+$ && "$DOMAIN" -le 232 ]] || die "--domain $DOMAIN: expected 0..232"
case "$DISCOVERY" in ""|LOCALHOST|SUBNET|SYSTEM_DEFAULT) ;; *) die "--discovery $DISCOVERY: expected LOCALHOST, SUBNET or SYSTEM_DEFAULT" ;; esac
[ -z "$DOMAIN" ] || export ROS_DOMAIN_ID="$DOMAIN"
[ -z "$DISCOVERY" ] || export ROS_AUTOMATIC_DISCOVERY_RANGE="$DISCOVERY"
[ -z "$PEERS" ] || export ROS_STATIC_PEERS="$PEERS"
if [ "$SELECT" != all ]; then
  [ -n "${ROS_DOMAIN_ID:-}" ] || die "--nodes $SELECT: the hosts must share a domain: give the same --domain ID on each"
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-SUBNET}"
  [ "$ROS_AUTOMATIC_DISCOVERY_RANGE" != LOCALHOST ] || [ -n "${ROS_STATIC_PEERS:-}" ] \
    || die "--nodes $SELECT with LOCALHOST discovery reaches no other host: use --discovery SUBNET or --peers"
fi
[ -z "$BAG" ] || BAG="$(cd "$(dirname "$BAG")" && pwd)/$(basename "$BAG")"
[ -z "$TEST_BAG" ] || TEST_BAG="$(cd "$(dirname "$TEST_BAG")" && pwd)/$(basename "$TEST_BAG")"
NAME="${NAME:-$(basename "${BAG%.mcap}")}"
RUN="${OUT:-$ROOT/runs/$NAME}"
if [ -e "$RUN" ] && [ -n "$(ls -A "$RUN" 2>/dev/null)" ] && [ "$RESUME" = 0 ]; then
  die "$RUN already holds a run; choose another --name/--out or pass --resume"
fi

"$ROOT/scripts/setup.sh"
# shellcheck source=ros_env.sh
source "$ROOT/scripts/ros_env.sh"
export PYTHONUNBUFFERED=1
mkdir -p "$RUN/logs"
RUN="$(cd "$RUN" && pwd)"
# The mark of a run directory of this project (uda_ros/io/outputs.py), written before any node starts, so
# `uda-ros adapt --out` may later replace this directory even when the run stops before its report.
[ -f "$RUN/.uda_ros_run" ] || { printf '{"written_by": "uda_ros", "kind": "run", "command": "run_graph.sh"}\n' \
  > "$RUN/.uda_ros_run.tmp" && mv -f "$RUN/.uda_ros_run.tmp" "$RUN/.uda_ros_run"; }
if [ -n "$ROUNDS_EVERY" ]; then  # before the user's -p, which come later on the command line and so win
  rounds="mode:=every_n_keyframes"$'\n'"every_n:=$ROUNDS_EVERY"
  [ -z "$REPLAY" ] || rounds+=$'\n'"replay:=$REPLAY"
  [ -z "$CONTINUAL" ] || rounds+=$'\n'"continual:=$CONTINUAL"
  EXTRA[render_node]="$rounds${EXTRA[render_node]:-}"
  if has trainer_node; then
    trainer=""
    [ -z "$TEST_BAG" ] || trainer+=$'\n'"test_bag:=$TEST_BAG"
    # The forgetting set: the 5 held-out source rooms (one of each type), 20 frames 1 s apart in each, as the
    # model card measures the source model (20 frames 0.1 s apart would be 2 s of one corner of a room).
    list="$(source_bags source_test SOURCE_EVAL_SEEDS 20 1.0)" || exit 2
    EXTRA[trainer_node]="$trainer"$'\n'"source_test_bags:=[$list]${EXTRA[trainer_node]:-}"
  fi
fi
if [ "$SOURCE_REPLAY" != 0 ] && has trainer_node; then
  [[ "$SOURCE_REPLAY" =~ ^[0-9]+$ ]] || die "--source-replay needs a frame count, got '$SOURCE_REPLAY'"
  # Three times the frames picked, so that those picked are 0.3 s apart along each walk (as pre-training samples).
  list="$(source_bags source_replay 'SOURCE_TRAIN_SEEDS[:5]' $(( (SOURCE_REPLAY + 4) / 5 * 3 )) 0.1)" || exit 2
  EXTRA[trainer_node]="source_replay:=$SOURCE_REPLAY"$'\n'"source_replay_bags:=[$list]${EXTRA[trainer_node]:-}"
fi
rm -f "$RUN/report.json" "$RUN/report.md" "$RUN/failed.json"
rm -rf "$RUN/status"
echo "[run_graph] ${BAG:-no bag} -> $RUN (ROS_DOMAIN_ID=$ROS_DOMAIN_ID, $ROS_AUTOMATIC_DISCOVERY_RANGE${ROS_STATIC_PEERS:+, peers $ROS_STATIC_PEERS}); logs in $RUN/logs"
[ "$SELECT" = all ] || echo "[run_graph] nodes on this host: ${NODES[*]}"
declare -A PIDS=()
start() {
  local node="$1"; shift
  local args=(--ros-args --params-file "$CONFIG" -p "run_dir:=$RUN")
  local line
  while IFS= read -r line; do [ -z "$line" ] || args+=(-p "$line"); done <<< "${EXTRA[$node]:-}"
  "$ROOT/.venv/bin/python" -m "uda_ros.nodes.$node" "${args[@]}" "$@" >>"$RUN/logs/$node.log" 2>&1 &
  PIDS[$node]=$!
}
for node in "${NODES[@]}"; do
  case "$node" in
    bag_player_node) relay=()
                     [ "$POSE_RELAY" = 0 ] || relay=(-r "/camera/pose:=/body/pose")  # the bag's body poses, for the relay
                     start "$node" -p "bag:=$BAG" ${TEST_BAG:+-p "test_bag:=$TEST_BAG"} -p "wait_for_nodes:=[$waited]" "${relay[@]}" ;;
    pose_relay_node) start "$node" -p "input_topic:=/body/pose" -p "input_type:=pose_stamped" ;;
    bag_recorder_node) start "$node" -p "output:=$RECORD" ${RECORD_COMPRESSION:+-p "compression:=$RECORD_COMPRESSION"} ;;
    foxglove_bridge_node) start "$node" -p "port:=$FOXGLOVE"
                          echo "[run_graph] Foxglove: open ws://127.0.0.1:$FOXGLOVE with the layout $ROOT/config/foxglove_layout.json" ;;
    *) start "$node" ;;
  esac
done

stop_nodes() {  # SIGINT to the nodes named, then up to 30 s, then SIGKILL; returns 1 when one exited non-zero or was killed
  local node status=0 deadline
  for node in "$@"; do kill -INT "${PIDS[$node]}" 2>/dev/null || true; done
  deadline=$(( SECONDS + 30 ))
  for node in "$@"; do
    while kill -0 "${PIDS[$node]}" 2>/dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.2; done
    if kill -0 "${PIDS[$node]}" 2>/dev/null; then
      echo "[run_graph] $node did not stop after SIGINT: killed" >&2
      kill -KILL "${PIDS[$node]}" 2>/dev/null || true
      status=1
    fi
    if ! wait "${PIDS[$node]}"; then
      [ "$status" = 1 ] || echo "[run_graph] $node exited with an error (see $RUN/logs/$node.log)" >&2
      status=1
    fi
  done
  return $status
}
stop_all() {  # the recorder last: what the others sent before they stopped is still taken off the wire and written
  local node others=() status=0
  for node in "${NODES[@]}"; do [ "$node" = bag_recorder_node ] || others+=("$node"); done
  stop_nodes "${others[@]}" || status=1
  if [ -n "${PIDS[bag_recorder_node]:-}" ]; then stop_nodes bag_recorder_node || status=1; fi
  return $status
}
trap 'echo "[run_graph] interrupted" >&2; stop_all || true; exit 1' INT TERM

result=0
t_end=$(( SECONDS + TIMEOUT ))
t_status=$(( SECONDS + 10 )) last_round=""
status() {  # the nodes' counters as one line; a finished round's line once
  local lines
  lines="$("$ROOT/.venv/bin/python" -m uda_ros.graph.progress "$RUN" 2>/dev/null)" || return 0
  echo "[run_graph] ${SECONDS} s: $(head -n1 <<< "$lines")"
  local round; round="$(sed -n 2p <<< "$lines")"
  if [ -n "$round" ] && [ "$round" != "$last_round" ]; then echo "[run_graph] $round"; last_round="$round"; fi
}
progress() { "$ROOT/.venv/bin/python" -m uda_ros.graph.progress "$RUN" "$@" 2>/dev/null || true; }
while true; do
  if [ "$QUIET" = 0 ] && [ $SECONDS -ge $t_status ]; then status; t_status=$(( SECONDS + 10 )); fi
  if has trainer_node; then
    if [ -f "$RUN/report.json" ] && [ -f "$RUN/report.md" ]; then
      break
    fi
    if [ -f "$RUN/failed.json" ]; then
      echo "[run_graph] the final round failed: $(cat "$RUN/failed.json")" >&2; result=1; break
    fi
  elif has render_node; then  # the trainer runs on another host: its state as the render node heard it
    final="$(progress --final)"
    if [ "$final" = done ]; then
      echo "[run_graph] the trainer finished the final round$(has segmentation_node && echo "; the segmentation node runs its model")"
      break
    fi
    if [ "$final" = failed ]; then echo "[run_graph] the final round failed on the trainer's host" >&2; result=1; break; fi
  fi
  dead=""
  for node in "${NODES[@]}"; do kill -0 "${PIDS[$node]}" 2>/dev/null || dead="$dead $node"; done
  if [ -n "$dead" ]; then
    echo "[run_graph] node(s) died:$dead (see $RUN/logs/)" >&2; result=1; break
  fi
  if [ $SECONDS -ge $t_end ]; then
    echo "[run_graph] no $(has trainer_node && echo report || echo "end of the final round") after ${TIMEOUT} s" >&2
    result=1; break
  fi
  sleep "$(has trainer_node && echo 1 || echo 2)"
done
# The last model's bytes go out after the report: the trainer stays until the segmentation node, on this host
# or another, runs it (its latched chunks go with it), or for 60 s.
if has trainer_node && [ -f "$RUN/report.json" ]; then
  t_deployed=$(( SECONDS + 60 ))
  while [ "$(progress --deployed)" != yes ] && [ $SECONDS -lt $t_deployed ] && kill -0 "${PIDS[trainer_node]}" 2>/dev/null; do
    sleep 1
  done
  [ "$(progress --deployed)" = yes ] || echo "[run_graph] warning: no segmentation node reported the last model within 60 s" >&2
fi
# The final round's closing line: the trainer reports "done" a moment after it wrote the report.
if [ "$QUIET" = 0 ] && [ -f "$RUN/report.json" ]; then
  for _ in 1 2 3 4 5 6 7 8 9 10; do
    round="$(progress | sed -n 2p)"
    if [ -n "$round" ] && [ "$round" != "$last_round" ]; then echo "[run_graph] $round"; last_round="$round"; break; fi
    sleep 0.5
  done
fi
trap - INT TERM
[ "$QUIET" = 1 ] || status
stop_all || result=1
if [ -f "$RUN/report.json" ]; then
  echo "[run_graph] report: $RUN/report.json"
  "$ROOT/.venv/bin/python" -c 'import json, sys; r = json.load(open(sys.argv[1])); print(json.dumps({k: r[k] for k in ("pseudo_labels", "adapted") if k in r}, indent=2))' "$RUN/report.json"
fi
[ -z "$RECORD" ] || [ -d "$RECORD" ] || { echo "[run_graph] recording $RECORD was not written" >&2; result=1; }
exit $result

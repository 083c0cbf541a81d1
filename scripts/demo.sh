#!/usr/bin/env bash
# The main job on the embedded default model: a synthetic target-domain scene (or the bag you
# give), adapted online by the ROS 2 node graph (scripts/run_graph.sh), then the table printed.
#
#   scripts/demo.sh [BAG] [run_graph.sh options...]     e.g. --foxglove: watch it live in Foxglove
#
# Results: runs/demo-<time>/report.json, report.md and figures (rgb | Y* | Y^MC | Y^IR | GT).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
UDA="$ROOT/.venv/bin/uda-ros"
BAG=""
if [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; then BAG="$1"; shift; fi
if [ -z "$BAG" ]; then
  # A held-out target room (uda_ros/sim/seeds.py): never seen by the source model.
  BAG="$ROOT/bags/demo_target_seed100_${UDA_ROS_DEMO_FRAMES:=150}f"
  "$UDA" sim --domain target --seed 100 --frames "$UDA_ROS_DEMO_FRAMES" --out "$BAG" --keep-current
fi
"$UDA" info "$BAG"
RUN="$ROOT/runs/demo-$(date +%Y%m%d-%H%M%S)"
"$ROOT/scripts/run_graph.sh" "$BAG" --out "$RUN" --record "$RUN/graph_topics" "$@"
"$UDA" table "$RUN" --out "$RUN/table"
echo "[demo] report: $RUN/report.md"

#!/usr/bin/env bash
# Continual adaptation over the evaluation buildings (uda_ros/sim/seeds.py BUILDING_EVAL_SEEDS): the node
# graph at config/uda_ros.yaml's defaults with a round every 80 keyframes, against the same walk adapted
# offline once at the end; one README.md a building (scripts/building_table.py). The building part of
# `uda-ros tables` (uda_ros/eval/published.py BuildingTables says how long a walk and how many rooms).
#
#   scripts/building_eval.sh [--dry-run] [--lock FILE] [--out docs/results/evaluation]
#
# Resumable as scripts/paper_tables.sh. Development studies (other replay sizes, cumulative rounds) run
# scripts/run_graph.sh on a development building (BUILDING_DEV_SEEDS) with their options.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
exec "$ROOT/scripts/paper_tables.sh" --tables building "$@"

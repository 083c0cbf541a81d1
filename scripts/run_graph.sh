#!/usr/bin/env bash
# Runs the uda_ros node graph on a bag, every node its own process, until the adaptation round(s) are done;
# leaves RUNDIR/report.json + report.md as `uda-ros adapt` does. `uda-ros graph --help` lists the options:
#
#   scripts/run_graph.sh BAG [--test-bag BAG2] [--rounds-every N [--replay M] [--continual previous|cumulative]]
#                            [--source-replay K] [--record OUTBAG [--record-compression zstd]] [--config FILE]
#                            [--name NAME] [--out RUNDIR] [--timeout SECONDS] [--resume] [--quiet] [--foxglove [PORT]]
#                            [--pose-relay] [--nodes all|trainer|robot|NODE,...] [--domain ID] [--discovery RANGE]
#                            [--peers ADDRESSES] [-p NODE:PARAM:=VALUE ...]
#
# The launcher (uda_ros/graph/launcher.py) chooses and locks a private ROS_DOMAIN_ID and keeps DDS on this host
# (as scripts/ros_env.sh does) unless ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE or --domain / --discovery say
# otherwise; it does so itself, so that `--nodes trainer|robot` can tell a domain the caller chose from one it chose.
# Exit status: 0 when the run ended and every node ran and stopped cleanly; 1 when a node died, the timeout
# passed or a node had to be killed; 2 for bad usage.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
# This checkout's package, also where .venv holds another one (an editable install of a sibling checkout).
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
exec "$ROOT/.venv/bin/python" -m uda_ros.cli.main graph "$@"

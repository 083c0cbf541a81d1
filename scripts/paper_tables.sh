#!/usr/bin/env bash
# Every published result, from bags to tables, at today's defaults: `uda-ros tables` (uda_ros/eval/published.py
# says which rooms, buildings, training seeds and strategies, IR_3D and the confidence-weighted tables
# included; uda_ros/sim/seeds.py declares the seeds).
#
#   scripts/paper_tables.sh [--all | --tables same,cross,pseudo_labels,building] [--dry-run] [--lock FILE]
#                           [--out docs/results/evaluation]
#
# Without --all or --tables: --all. Resumable: a bag, run or graph run whose provenance records this code,
# configuration and inputs is kept, so an interrupted invocation continues where it stopped (for example
# `nohup scripts/paper_tables.sh > runs/tables.log 2>&1 &`). The lock (default runs/tables.lock) keeps a
# second invocation from running beside the first. --dry-run prints every command.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
mkdir -p "$ROOT/runs"
case " $* " in *" --all "*|*" --tables "*) ;; *) set -- --all "$@" ;; esac
# This checkout's package, whichever checkout the venv's editable install points to.
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
exec "$ROOT/.venv/bin/python" -m uda_ros.cli.main tables --lock "$ROOT/runs/tables.lock" "$@"

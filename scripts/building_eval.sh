#!/usr/bin/env bash
# Building-scale continual adaptation on a building: one walk through K rooms with a
# round every N keyframes, against the same walk adapted offline at the end, and the per-round curves.
#
#   scripts/building_eval.sh [--seed 200] [--rooms 4] [--frames 400] [--rounds-every 80] [--replay 100]
#                            [--epochs 10] [--round-epochs 2] [--strategies pt,mc,ir_gi]
#                            [--runs "previous replay0 cumulative offline"] [--source-replay 200] [--out docs/results/building]
#
# Runs (each into runs/building/<seed>/<run>, skipped when its report.json is newer than the bags):
#   previous   continual rounds: each fine-tunes the round before's models on its new keyframes + the replay memory
#   replay0    the same without the replay memory (--replay 0) and without source rehearsal
#   every_round previous, but each round's model goes to the segmentation node (trainer deploy every_round), so
#              later Y* for the map come from adapted models: against previous (deploy final, the default: the
#              map takes the source model's Y* all along) it shows what that self-training loop does
#   cumulative each round from the source model on every keyframe so far
#   offline    `uda-ros adapt` once on the whole walk (the paper's protocol)
# --epochs: the offline run's (the paper's 10); --round-epochs: each graph round's. A continual round trains
#   on its new keyframes, the replay memory and the source frames, so 2 epochs a round over 5 rounds take about as
#   many steps as the offline run's 10 on the whole walk; 2 was chosen over 10 on development building 210
#   (docs/results/building/README.md).
# --source-replay K: the previous and cumulative rounds also fine-tune on K labelled source-domain frames
#   (run_graph.sh --source-replay), against forgetting; 200 was chosen over 50 on development building 210
#   (docs/results/building/README.md).
# The graph runs play the walk in lockstep with the rounds (bag_player_node pause_for_rounds): a round never
# waits for, or is coalesced with, another, so the figures do not depend on this machine's speed. Every run
# tests on the building's second walk. OUT/<seed>/ gets README.md (the table, scripts/building_table.py)
# and each graph run's rounds.png.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
UDA="$ROOT/.venv/bin/uda-ros"
SEED=200 ROOMS=4 FRAMES=400 EVERY=80 REPLAY=100 EPOCHS=10 ROUND_EPOCHS=2 STRATEGIES=pt,mc,ir_gi SOURCE_REPLAY=200
RUNS_WANTED="previous replay0 cumulative offline" OUT="$ROOT/docs/results/building"
while [ $# -gt 0 ]; do
  case "$1" in
    --seed) SEED="$2"; shift 2 ;;
    --rooms) ROOMS="$2"; shift 2 ;;
    --frames) FRAMES="$2"; shift 2 ;;
    --rounds-every) EVERY="$2"; shift 2 ;;
    --replay) REPLAY="$2"; shift 2 ;;
    --epochs) EPOCHS="$2"; shift 2 ;;
    --round-epochs) ROUND_EPOCHS="$2"; shift 2 ;;
    --strategies) STRATEGIES="$2"; shift 2 ;;
    --runs) RUNS_WANTED="$2"; shift 2 ;;
    --source-replay) SOURCE_REPLAY="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    *) echo "building_eval.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
BAGS="$ROOT/bags/building$SEED"
RUNS="$ROOT/runs/building/$SEED"
"$UDA" sim --domain target --seed "$SEED" --rooms "$ROOMS" --frames "$FRAMES" --sequences 2 --out "$BAGS" --keep-current
mkdir -p "$RUNS"
fresh() { [ -f "$1/report.json" ] && [ "$1/report.json" -nt "$BAGS/seq0/sim.json" ]; }
deployed="${STRATEGIES##*,}"
for run in $RUNS_WANTED; do
  dir="$RUNS/$run"
  if fresh "$dir"; then echo "[building_eval] $run: kept ($dir)"; continue; fi
  echo "[building_eval] $run -> $dir"
  case "$run" in
    previous|replay0|cumulative|every_round)
      replay="$REPLAY" continual=previous rehearse="$SOURCE_REPLAY" deploy=final
      [ "$run" != every_round ] || deploy=every_round
      [ "$run" != replay0 ] || replay=0 rehearse=0
      [ "$run" != cumulative ] || continual=cumulative
      rm -rf "$dir"
      "$ROOT/scripts/run_graph.sh" "$BAGS/seq0" --test-bag "$BAGS/seq1" --rounds-every "$EVERY" --replay "$replay" \
        --continual "$continual" --source-replay "$rehearse" --out "$dir" --quiet --timeout 36000 \
        -p "trainer_node:strategies:=[$STRATEGIES]" -p "trainer_node:strategy:=$deployed" \
        -p "trainer_node:epochs:=$ROUND_EPOCHS" -p "trainer_node:deploy:=$deploy" -p bag_player_node:pause_for_rounds:=true \
        -p bag_player_node:test_rate:=0.0 ;;
    offline)
      "$UDA" adapt "$BAGS/seq0" --test-bag "$BAGS/seq1" --strategies "$STRATEGIES" --epochs "$EPOCHS" --out "$dir" ;;
    *) echo "building_eval.sh: unknown run $run (previous, replay0, cumulative, every_round, offline)" >&2; exit 2 ;;
  esac
done
"$ROOT/.venv/bin/python" "$ROOT/scripts/building_table.py" "$RUNS" --out "$OUT/$SEED" \
  --command "scripts/building_eval.sh --seed $SEED --rooms $ROOMS --frames $FRAMES --rounds-every $EVERY --replay $REPLAY --epochs $EPOCHS --round-epochs $ROUND_EPOCHS --strategies $STRATEGIES --source-replay $SOURCE_REPLAY"
echo "[building_eval] $OUT/$SEED/README.md"

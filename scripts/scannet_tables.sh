#!/usr/bin/env bash
# The paper's evaluation on ScanNet: target environments 1-10 (scene0000 .. scene0009), every
# strategy, same and cross sequence, one `uda-ros adapt` per (protocol, voxel size, environment),
# then one table per (protocol, voxel size).
#
#   scripts/scannet_tables.sh --scannet DIR --model CKPT [--segmenter {geometric,sam,oracle}]
#       [--sam-checkpoint PT] [--every N] [--voxels "0.05 0.03"] [--protocols "same cross"]
#       [--epochs 10] [--size 320x240] [--scenes "scene0000 ... scene0009"] [--adapt-args "..."]
#       [--bags DIR] [--out DIR]
#
# DIR is a ScanNet download: DIR/scans/<scene>_<seq>/<scene>_<seq>.sens and
# <scene>_<seq>_2d-label-filt.zip, and DIR/scannetv2-labels.combined.tsv.
# same:  adapt on the first 80 % of <scene>_00, test on its last 20 %.
# cross: adapt on all of <scene>_00, test on <scene>_01, for the environments that have a _01.
# Leaves OUT/<protocol>_<N>cm/table.md (one row per environment, named by the scene id of its _00
# sequence) with each environment's run, OUT/<protocol>_<N>cm/<scene>_00/report.json, beside it.
# Each sequence is converted once (`uda-ros scannet2bag --every N --keep-current`) into
# BAGS/every<N>/<scene>_<seq> and reused while its source files (size, mtime) and settings are unchanged.
# A run is kept when its report's provenance records this code, configuration and inputs (`uda-ros adapt
# --keep-current`), so an interrupted invocation continues where it stopped and a change of code, settings
# or bags runs it again. --adapt-args (split on whitespace) go to every `uda-ros adapt`, e.g. "--device
# cuda" or "--strategies pt,mc".
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$ROOT/.venv/bin/python"
die() { echo "scannet_tables.sh: $*" >&2; exit 2; }
say() { echo "[scannet_tables] $*"; }

SCANNET="" MODEL="" SEGMENTER="geometric" SAM="" EVERY=1 VOXELS="0.05 0.03" PROTOCOLS="same cross"
EPOCHS=10 SIZE="320x240" SCENES="" ADAPT_ARGS="" BAGS="" OUT="$ROOT/runs/scannet_tables"
for i in 0 1 2 3 4 5 6 7 8 9; do SCENES+="scene000$i "; done
while [ $# -gt 0 ]; do
  case "$1" in
    --scannet|--model|--segmenter|--sam-checkpoint|--every|--voxels|--protocols|--epochs|--size|--scenes|--adapt-args|--bags|--out)
      [ $# -ge 2 ] || die "$1 needs a value" ;;&
    --scannet) SCANNET="$2" ;;
    --model) MODEL="$2" ;;
    --segmenter) SEGMENTER="$2" ;;
    --sam-checkpoint) SAM="$2" ;;
    --every) EVERY="$2" ;;
    --voxels) VOXELS="$2" ;;
    --protocols) PROTOCOLS="$2" ;;
    --epochs) EPOCHS="$2" ;;
    --size) SIZE="$2" ;;
    --scenes) SCENES="$2" ;;
    --adapt-args) ADAPT_ARGS="$2" ;;
    --bags) BAGS="$2" ;;
    --out) OUT="$2" ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown option $1" ;;
  esac
  shift 2
done

[ -n "$SCANNET" ] || die "--scannet DIR is required (a ScanNet download with scans/ and scannetv2-labels.combined.tsv)"
[ -n "$MODEL" ] || die "--model CKPT is required (the source-trained checkpoint to adapt)"
[ -d "$SCANNET/scans" ] || die "$SCANNET/scans: no such directory (expected a ScanNet download)"
TSV="$SCANNET/scannetv2-labels.combined.tsv"
[ -f "$TSV" ] || die "$TSV: no such file (the label map of the ScanNet download)"
[ -f "$MODEL" ] || die "$MODEL: no such checkpoint (--model)"
case "$SEGMENTER" in geometric|sam|oracle) ;; *) die "--segmenter must be geometric, sam or oracle, got $SEGMENTER" ;; esac
if [ "$SEGMENTER" = sam ]; then
  [ -n "$SAM" ] || die "--segmenter sam needs --sam-checkpoint PT (no weights are downloaded)"
  [ -f "$SAM" ] || die "$SAM: no such SAM checkpoint (--sam-checkpoint)"
fi
[[ "$EVERY" =~ ^[1-9][0-9]*$ ]] || die "--every must be a positive integer, got $EVERY"
[[ "$EPOCHS" =~ ^[1-9][0-9]*$ ]] || die "--epochs must be a positive integer, got $EPOCHS"
[[ "$SIZE" =~ ^[1-9][0-9]*x[1-9][0-9]*$ ]] || die "--size must be WIDTHxHEIGHT such as 320x240, got $SIZE"
[ -n "${VOXELS// /}" ] || die "--voxels is empty"
for voxel in $VOXELS; do
  [[ "$voxel" =~ ^(0|[1-9][0-9]*)?(\.[0-9]+)?$ && "$voxel" =~ [1-9] ]] || die "--voxels: $voxel is not a voxel size in metres such as 0.05"
done
[ -n "${PROTOCOLS// /}" ] || die "--protocols is empty"
for protocol in $PROTOCOLS; do
  case "$protocol" in same|cross) ;; *) die "--protocols: must be same or cross, got $protocol" ;; esac
done
for scene in $SCENES; do
  [[ "$scene" =~ ^scene[0-9]{4}$ ]] || die "--scenes: $scene is not a ScanNet scene such as scene0000"
done
read -ra EXTRA <<< "$ADAPT_ARGS"
abspath() { realpath -m -- "$1"; }
MODEL="$(abspath "$MODEL")"
[ -z "$SAM" ] || SAM="$(abspath "$SAM")"
OUT="$(abspath "$OUT")"
BAGS="$(abspath "${BAGS:-$OUT/bags}")/every$EVERY"

"$ROOT/scripts/setup.sh"
# This checkout's package, whichever checkout the venv's editable install points to.
export PYTHONPATH="$ROOT${PYTHONPATH:+:$PYTHONPATH}"
UDA=("$PY" -m uda_ros.cli.main)

# A sequence is there when its .sens and its label zip are; the reason it is not, otherwise.
missing() {  # missing SCENE_SEQ
  local d="$SCANNET/scans/$1"
  if [ ! -f "$d/$1.sens" ]; then echo "no $d/$1.sens"
  elif [ ! -f "$d/$1_2d-label-filt.zip" ]; then echo "no $d/$1_2d-label-filt.zip"
  fi
}
environments=() seconds=()
n=0
for scene in $SCENES; do
  n=$((n + 1))
  why="$(missing "${scene}_00")"
  if [ -n "$why" ]; then
    say "environment $n ($scene): skipped, $why"
    continue
  fi
  environments+=("$scene")
  if [[ " $PROTOCOLS " == *" cross "* ]]; then
    why="$(missing "${scene}_01")"
    if [ -n "$why" ]; then
      say "cross sequence: environment $n ($scene) skipped, no second sequence ($why)"
    else
      seconds+=("$scene")
    fi
  fi
done
[ ${#environments[@]} -gt 0 ] || die "$SCANNET/scans: none of the scenes asked has <scene>_00/<scene>_00.sens and <scene>_00_2d-label-filt.zip"
say "environments: ${environments[*]}${seconds[0]+; with a second sequence (cross): ${seconds[*]}}"

convert() {  # convert SCENE_SEQ: the bag, converted unless a current one is there
  local d="$SCANNET/scans/$1"
  "${UDA[@]}" scannet2bag --sens "$d/$1.sens" --labels "$d/$1_2d-label-filt.zip" --label-map "$TSV" \
    --size "$SIZE" --every "$EVERY" --keep-current --out "$BAGS/$1"
}
for scene in "${environments[@]}"; do convert "${scene}_00"; done
for scene in "${seconds[@]+"${seconds[@]}"}"; do convert "${scene}_01"; done

tables=()
for protocol in $PROTOCOLS; do
  if [ "$protocol" = same ]; then scenes=("${environments[@]}"); else scenes=("${seconds[@]+"${seconds[@]}"}"); fi
  if [ ${#scenes[@]} -eq 0 ]; then
    say "cross sequence: no environment has a second sequence (<scene>_01), no cross tables"
    continue
  fi
  for VOXEL in $VOXELS; do
    name="${protocol}_$(awk "BEGIN { print $VOXEL * 100 }")cm"
    dirs=()
    for scene in "${scenes[@]}"; do
      bags=("$BAGS/${scene}_00") test=()
      if [ "$protocol" = cross ]; then bags+=("$BAGS/${scene}_01"); test=(--test-bag "$BAGS/${scene}_01"); fi
      run="$OUT/$name/${scene}_00"
      say "$protocol, voxel $VOXEL m, $scene -> $run"
      sam=()
      [ "$SEGMENTER" != sam ] || sam=(--sam-checkpoint "$SAM")
      "${UDA[@]}" adapt "${bags[0]}" "${test[@]+"${test[@]}"}" --voxel-size "$VOXEL" --epochs "$EPOCHS" \
        --segmenter "$SEGMENTER" "${sam[@]+"${sam[@]}"}" --model "$MODEL" --out "$run" --keep-current \
        "${EXTRA[@]+"${EXTRA[@]}"}"
      dirs+=("$run")
    done
    "${UDA[@]}" table "${dirs[@]}" --out "$OUT/$name"
    tables+=("$OUT/$name/table.md")
  done
done
say "tables: ${tables[*]}"

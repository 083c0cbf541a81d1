#!/usr/bin/env bash
# The main job on the embedded default: a synthetic target-domain scene (or the bag you give),
# then the adaptation run. Usage: scripts/demo.sh [BAG]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
UDA="$ROOT/.venv/bin/uda-ros"
BAG="${1:-}"
if [ -z "$BAG" ]; then
  BAG="$ROOT/bags/demo_target_seed100"
  [ -d "$BAG" ] || "$UDA" sim --domain target --seed 100 --out "$BAG"
fi
"$UDA" info "$BAG"

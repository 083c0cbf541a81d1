#!/usr/bin/env bash
# Sets up .venv if needed, then runs the test suite. Slow end-to-end tests are skipped unless
# --all (or UDA_ROS_SLOW=1) is given; extra arguments go to pytest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/scripts/setup.sh"
# shellcheck source=ros_env.sh
source "$ROOT/scripts/ros_env.sh"
cd "$ROOT"
marker=(-m "not slow")
args=()
for a in "$@"; do
  if [ "$a" = "--all" ]; then marker=(); else args+=("$a"); fi
done
[ "${UDA_ROS_SLOW:-0}" = "1" ] && marker=()
echo "[test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"
exec "$ROOT/.venv/bin/python" -m pytest "${marker[@]}" "${args[@]}"

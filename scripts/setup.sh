#!/usr/bin/env bash
# Creates .venv at the repo root (Python 3.11) with the pinned dependencies and the package
# (editable). Idempotent: when requirements and setup files are unchanged it returns at once.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.uda_ros_setup"

log() { echo "[setup] $*" >&2; }

find_python() {
  local c
  for c in "${UDA_ROS_PYTHON:-}" python3.11 "$HOME/.pyenv/versions/3.11.7/bin/python3.11" /usr/bin/python3.11; do
    [ -n "$c" ] || continue
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      command -v "$c"; return 0
    fi
  done
  # pyenv may keep 3.11 under another patch version
  for c in "$HOME"/.pyenv/versions/3.11.*/bin/python3.11; do
    [ -x "$c" ] && { echo "$c"; return 0; }
  done
  return 1
}

# open3d's wheel links libusb-1.0 and libGL at import time.
ensure_debian_libs() {
  local missing=() libs
  # Read the cache once: `ldconfig -p | grep -q` fails under pipefail when grep exits early (SIGPIPE).
  libs="$(ldconfig -p 2>/dev/null || true)"
  [[ "$libs" == *libusb-1.0.so.0* ]] || missing+=(libusb-1.0-0)
  [[ "$libs" == *libGL.so.1* ]] || missing+=(libgl1)
  [[ "$libs" == *libgomp.so.1* ]] || missing+=(libgomp1)
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    log "installing Debian libraries for open3d: ${missing[*]}"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    log "error: open3d needs the Debian packages ${missing[*]}; install them (sudo apt-get install ${missing[*]}) and rerun"
    exit 1
  fi
}

ensure_debian_libs

want="$(cat "$ROOT/requirements.txt" "$ROOT/requirements-sam.txt" "$ROOT/setup.py" "$ROOT/setup.cfg" | sha256sum | cut -d' ' -f1)"
if [ -x "$VENV/bin/python" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/uda-ros" ]; then
  exit 0
fi

PY="$(find_python)" || { log "error: Python 3.11 not found (set UDA_ROS_PYTHON=/path/to/python3.11)"; exit 1; }
if [ ! -x "$VENV/bin/python" ]; then
  log "creating $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
log "installing pinned dependencies (first run takes several minutes: torch is large)"
PIPLOG="$VENV/setup-pip.log"
: > "$PIPLOG"
pipq() {  # quiet pip; its full output is shown only when it fails
  "$VENV/bin/python" -m pip install --disable-pip-version-check "$@" >>"$PIPLOG" 2>&1 \
    || { grep -v '^WARNING: Location' "$PIPLOG" | tail -30 >&2; log "error: pip install $* failed (log: $PIPLOG)"; exit 1; }
}
pipq --upgrade pip setuptools wheel
pipq -r "$ROOT/requirements.txt"
# The optional SAM backend (AGPL ultralytics) is installed for the test suite's plumbing test;
# UDA_ROS_NO_SAM=1 leaves it out.
[ "${UDA_ROS_NO_SAM:-0}" = "1" ] || pipq -r "$ROOT/requirements-sam.txt"
pipq --no-deps -e "$ROOT"
"$VENV/bin/python" -c 'import torch, torchvision, open3d, rosbags, rclpy, uda_ros' \
  || { log "error: the environment in $VENV does not import; see the pip output above"; exit 1; }
[ -x "$VENV/bin/uda-ros" ] || { log "error: console script $VENV/bin/uda-ros missing"; exit 1; }
echo "$want" > "$STAMP"
log "environment ready: $VENV"

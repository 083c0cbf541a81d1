# Sourced by scripts: keeps ROS 2 traffic of this project on this host and in a private domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# A domain id per invocation, so parallel runs (tests, demos, graphs) never hear each other's latched
# topics: each domain 1..100 (0 is the default) has a lock file, UDA_ROS_LOCK_DIR/uda_ros_domain_<id>.lock,
# and the sourcing shell keeps the first free one locked (flock) until it exits; the processes it starts
# inherit the lock, so a domain stays taken while any of them runs. A ROS_DOMAIN_ID set by the caller is
# kept, and locked too when it is free (a warning says when another run of this project holds it).
_uda_lock_dir="${UDA_ROS_LOCK_DIR:-/tmp}"
_uda_take_domain() {  # _uda_take_domain ID: lock domain ID for this shell; status 1 when another run holds it
  local fd
  { exec {fd}>>"$_uda_lock_dir/uda_ros_domain_$1.lock"; } 2>/dev/null || return 1
  if flock -n "$fd"; then
    export UDA_ROS_DOMAIN_LOCK_FD="$fd"
    return 0
  fi
  exec {fd}>&-
  return 1
}
if [ -n "${ROS_DOMAIN_ID:-}" ]; then
  if [ "${UDA_ROS_DOMAIN_LOCKED:-}" != "$ROS_DOMAIN_ID" ] && ! _uda_take_domain "$ROS_DOMAIN_ID"; then
    echo "ros_env: warning: ROS_DOMAIN_ID=$ROS_DOMAIN_ID is in use by another run of this project ($_uda_lock_dir/uda_ros_domain_$ROS_DOMAIN_ID.lock is locked)" >&2
  fi
elif [ ! -d "$_uda_lock_dir" ] || [ ! -w "$_uda_lock_dir" ]; then
  export ROS_DOMAIN_ID=$(( ($$ % 100) + 1 ))
  echo "ros_env: warning: $_uda_lock_dir is not a writable directory: ROS_DOMAIN_ID=$ROS_DOMAIN_ID from the process id, unchecked" >&2
else
  _uda_start=$(( $$ % 100 ))
  for _uda_i in $(seq 0 99); do
    _uda_id=$(( (_uda_start + _uda_i) % 100 + 1 ))
    if _uda_take_domain "$_uda_id"; then
      export ROS_DOMAIN_ID="$_uda_id"
      break
    fi
  done
  if [ -z "${ROS_DOMAIN_ID:-}" ]; then
    echo "ros_env: error: no free ROS_DOMAIN_ID in 1..100 (all locked in $_uda_lock_dir); set ROS_DOMAIN_ID" >&2
    return 1 2>/dev/null || exit 1
  fi
fi
# A script sourced again below this shell (run_graph.sh from demo.sh) keeps the domain it inherited.
export UDA_ROS_DOMAIN_LOCKED="$ROS_DOMAIN_ID"
unset -f _uda_take_domain
unset _uda_lock_dir _uda_start _uda_i _uda_id

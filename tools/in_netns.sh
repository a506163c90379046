#!/usr/bin/env sh
# Run a command inside a new network namespace that has only loopback, with a
# random ROS_DOMAIN_ID and the ROS logs in a temporary folder: DDS never
# leaves this machine. Root uses `unshare -n`, others `unshare -rn`.
set -eu
export VABH_NETNS=1
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $(od -An -N2 -tu2 /dev/urandom) % 100 + 1 ))}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$(mktemp -d)}"
if [ "$(id -u)" = 0 ]; then flag=-n; else flag=-rn; fi
exec unshare "$flag" sh -c 'ip link set lo up && exec "$@"' _ "$@"

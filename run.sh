#!/usr/bin/env bash
# Main job: bootstrap (first run installs everything), then run the graph and score it.
#   ./run.sh [--scenario S ...] [--controller NAME] [--mode lockstep|realtime]
#            [--layout composed|composed_control|processes] [--out DIR]   (all passed to the launcher)
set -euo pipefail
cd "$(dirname "$0")"
source scripts/bootstrap.sh
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
exec python -m drillarm_bringup.launcher "$@"

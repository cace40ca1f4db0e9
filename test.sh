#!/usr/bin/env bash
# Whole test suite: bootstrap, lint (ruff, import contract), pytest. Extra arguments go to pytest (e.g. -k plant).
set -euo pipefail
cd "$(dirname "$0")"
source scripts/bootstrap.sh
# Each run gets its own DDS domain so parallel runs on one host never cross-talk.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 101 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
ruff check ros2_ws/src test scripts
# Import contract of the package split (.importlinter; the packages are importable from ros2_ws/install).
lint-imports --no-logo --no-cache .importlinter
set +e
python -m pytest test "$@"
rc=$?
set -e
if [[ $rc -eq 5 ]]; then echo "test.sh: pytest collected no tests" >&2; exit 1; fi
exit $rc

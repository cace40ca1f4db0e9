#!/usr/bin/env bash
# Whole test suite: bootstrap, lint (ruff, import contract), pytest. Extra arguments go to pytest (e.g. -k plant).
set -euo pipefail
cd "$(dirname "$0")"
source scripts/bootstrap.sh
# Each run gets its own DDS domain so parallel runs on one host never cross-talk.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 101 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# ... and a pool of ten for the tests that run at once on the two workers (test/rosgraph.py leases them)
export DRILLARM_TEST_DOMAINS="${DRILLARM_TEST_DOMAINS:-${ROS_DOMAIN_ID}-$((ROS_DOMAIN_ID + 9))}"
export MPLBACKEND=Agg
ruff check ros2_ws/src test scripts
# Import contract of the package split (.importlinter; the packages are importable from ros2_ws/install).
lint-imports --no-logo --no-cache .importlinter
set +e
if [[ $# -gt 0 ]]; then
  python -m pytest test "$@"
  rc=$?
else
  # The whole suite in two phases (README "Tests"): everything that does not run on the wall clock
  # on two workers (a test file stays on one worker, so module fixtures run once; each test leases
  # its own ROS domain), then the realtime tests alone, so their loops get the machine to themselves.
  # (--no-loadscope-reorder: hand the files out in collection order, slow ones first (conftest SLOW_FIRST);
  # xdist's default reorders them by test count, which put the slow few-test files last)
  python -m pytest test -n 2 --dist loadfile --no-loadscope-reorder -m "not realtime"
  rc=$?
  python -m pytest test -m realtime
  rc2=$?
  [[ $rc -eq 0 ]] && rc=$rc2
fi
set -e
if [[ $rc -eq 5 ]]; then echo "test.sh: pytest collected no tests" >&2; exit 1; fi
exit $rc

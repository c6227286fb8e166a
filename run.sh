#!/usr/bin/env bash
# granular_fem's two commands:  ./run.sh demo   (the reference scenes)
#                               ./run.sh test   (the test suite, serial then 2 MPI ranks)
# Each performs the set-up (scripts/setup.sh) first when it is needed.
set -euo pipefail
cd "$(dirname "$0")"
case "${1:-}" in
  demo)
    bash scripts/setup.sh
    shift
    exec .venv/bin/python demos/run_all.py "$@" ;;
  test)
    bash scripts/setup.sh
    shift
    exec bash scripts/run_tests.sh .venv/bin/python mpirun "$@" ;;
  test-lane2)
    shift
    PY=$(bash scripts/setup_lane2.sh) || exit $?
    exec bash scripts/run_tests.sh "$PY" "$(dirname "$PY")/mpiexec" "$@" ;;
  *)
    echo "usage: ./run.sh demo | test | test-lane2" >&2; exit 2 ;;
esac

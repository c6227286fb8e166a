#!/usr/bin/env bash
# granular_fem's two commands:  ./run.sh demo   (the reference scenes)
#                               ./run.sh test   (the test suite, serial then 2 MPI ranks)
# Each performs the set-up (scripts/setup.sh) first when it is needed. ./run.sh --help lists them.
set -euo pipefail
cd "$(dirname "$0")"
usage() {
  cat <<'TEXT'
usage: ./run.sh COMMAND [ARGS...]

  demo [--quick]        the reference scenes (demos/run_all.py: calibrate_3d.py, then
                        shear_channel_2d.py) on built-in meshes, serially; results/ holds
                        their outputs; --quick: the short versions
  test [PYTEST ARGS]    the test suite: serially, then the MPI tests on 2 ranks
                        (scripts/run_tests.sh); about 5 minutes on an idle 2-core machine;
                        GRANULAR_FEM_TESTS="tests/a.py tests/b.py" narrows it; Ctrl-C stops
                        every process it started, MPI ranks included
  test-lane2 [ARGS]     the same suite on the PyPI dolfinx 0.11 wheel (dolfinx-solver-real,
                        its own PETSc and MPICH; needs a Python >= 3.12): .venv-lane2
  help, -h, --help      this text

demo and test run the set-up first when it is needed (scripts/setup.sh: Debian's dolfinx,
.venv with granular_fem installed editable); a second run skips it. See README.md.
TEXT
}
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
  help | -h | --help)
    usage ;;
  *)
    [ -n "${1:-}" ] && echo "./run.sh: unknown command '$1'" >&2
    usage >&2; exit 2 ;;
esac

#!/usr/bin/env bash
# Run the test suite with one interpreter: serially, then the MPI-marked tests
# on 2 ranks. Usage: scripts/run_tests.sh PYTHON MPIEXEC [pytest args...]
# GRANULAR_FEM_TESTS="tests/a.py tests/b.py" narrows the run. pytest's exit code 5 (no test collected) counts as a failure.
# An interrupt (SIGINT, SIGTERM) stops every process the run started, the MPI ranks included.
set -u
cd "$(dirname "$0")/.."
PY=$1; MPIEXEC=$2; shift 2
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export OMPI_MCA_rmaps_base_oversubscribe=1 PRTE_MCA_rmaps_default_mapping_policy=:oversubscribe
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
# a dolfinx that fails to import must fail the suite, not skip the FE tests
export GRANULAR_FEM_REQUIRE_FEM=1
# the launcher of this lane, for tests that start MPI jobs of their own
GRANULAR_FEM_MPIEXEC=$(realpath "$(command -v "$MPIEXEC" || echo "$MPIEXEC")")  # absolute: tests launch from other folders
export GRANULAR_FEM_MPIEXEC
echo "== lane: $("$PY" -c 'from mpi4py import MPI; import dolfinx; from granular_fem import _compat as C; v = C.versions(); print(", ".join(f"{k} {x}" for k, x in v.items()))')"
echo "== lane: MPI $("$PY" -c 'from mpi4py import MPI; print(MPI.Get_library_version().replace(chr(0), "").splitlines()[0])')"

# Each stage runs in a process group of its own (job control on), so that an interrupt
# (Ctrl-C, or SIGTERM to this script or to ./run.sh test) can end all of it: the pytest
# processes, timeout, mpirun and the MPI ranks. SIGTERM first (mpirun passes it on to its
# ranks), SIGKILL to what is left after 10 s.
set -m
stage=
stop() {  # signal name
  trap - INT TERM
  if [ -n "$stage" ]; then
    echo "== interrupted ($1): stopping the running stage (process group $stage)" >&2
    kill -TERM -- "-$stage" 2>/dev/null
    for _ in $(seq 50); do kill -0 -- "-$stage" 2>/dev/null || break; sleep 0.2; done
    kill -KILL -- "-$stage" 2>/dev/null
  fi
  [ "$1" = INT ] && exit 130
  exit 143
}
trap 'stop INT' INT
trap 'stop TERM' TERM
run_stage() {  # command...: run it in its own process group and return its exit code
  "$@" &
  stage=$!
  wait "$stage"
  local rc=$?
  stage=
  return $rc
}

check() {  # name rc
  case "$2" in
    0) echo "== $1: passed" ;;
    5) echo "== $1: FAILED: pytest collected no test (exit 5)"; return 1 ;;
    *) echo "== $1: FAILED (exit $2)"; return 1 ;;
  esac
}

run_stage "$PY" -m pytest -q "$@" ${GRANULAR_FEM_TESTS:-tests}
rc=$?
check "serial tests" $rc || exit 1

# -m mpi4py aborts every rank when one raises, so a fault cannot hang the run.
run_stage timeout 1800 "$MPIEXEC" -n 2 "$PY" -m mpi4py -m pytest -q --color=no -m mpi "$@" ${GRANULAR_FEM_TESTS:-tests}
rc=$?
check "MPI tests (2 ranks)" $rc || exit 1

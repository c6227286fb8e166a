"""An interrupted test run (`./run.sh test`, i.e. scripts/run_tests.sh) leaves no MPI rank behind.

The runner is started on a one-test selection whose MPI stage sleeps on both
ranks, after they wrote their process ids; then it is interrupted as a user
would: Ctrl-C (SIGINT to its whole foreground process group) or `kill`
(SIGTERM to the runner alone). Before the runner trapped them, the ranks ran
on: GNU timeout, which launches mpirun, puts itself in a process group of its
own, which neither the terminal's SIGINT nor the runner's death reaches.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

SLEEPER = """
import os, pathlib, time
import pytest

@pytest.mark.mpi
def test_sleep_on_every_rank():
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    if comm.size > 1:  # the MPI stage: report, then outlive any reasonable test
        pathlib.Path(os.environ["SLEEPER_DIR"], f"rank{comm.rank}.pid").write_text(str(os.getpid()))
        time.sleep(300)
"""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead: it only waits for its parent to reap it
    stat = pathlib.Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split(") ")[-1].startswith("Z"))


@pytest.mark.parametrize("how", ["ctrl-c", "kill"])
def test_interrupted_run_stops_its_mpi_ranks(tmp_path, how):
    mpiexec = os.environ.get("GRANULAR_FEM_MPIEXEC") or shutil.which("mpirun") or shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("no MPI launcher (mpirun, or GRANULAR_FEM_MPIEXEC)")
    (tmp_path / "test_sleeper.py").write_text(SLEEPER)
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    mpi: an MPI test\n")
    env = os.environ | {"GRANULAR_FEM_TESTS": str(tmp_path / "test_sleeper.py"), "SLEEPER_DIR": str(tmp_path)}
    runner = subprocess.Popen(
        ["bash", str(ROOT / "scripts" / "run_tests.sh"), sys.executable, mpiexec, "-p", "no:cacheprovider"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # its own process group, as a terminal's foreground job has
    )
    pids = []
    try:
        deadline = time.monotonic() + 240
        while len(pids) < 2:
            assert runner.poll() is None, runner.communicate()[0].decode()
            assert time.monotonic() < deadline, "the MPI stage did not start"
            time.sleep(0.5)
            pids = [int(p.read_text()) for p in tmp_path.glob("rank*.pid") if p.read_text()]
        assert all(alive(p) for p in pids)
        if how == "ctrl-c":
            os.killpg(runner.pid, signal.SIGINT)
        else:
            runner.send_signal(signal.SIGTERM)
        output = runner.communicate(timeout=60)[0].decode()
        assert runner.returncode == (130 if how == "ctrl-c" else 143), output
        assert "== interrupted" in output, output
        deadline = time.monotonic() + 20
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in pids if alive(p)], f"MPI ranks left running: {pids}\n{output}"
    finally:
        for pid in pids:  # never leave them behind, even when the test fails
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGKILL)

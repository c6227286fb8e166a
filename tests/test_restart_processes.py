"""A run killed while it writes a checkpoint restarts, in a new process, to the uninterrupted answer.

Each job is a new process (a 2-rank job through the launcher in GRANULAR_FEM_MPIEXEC),
so the restarted run has its own partition and dof layout. The shear channel saves a
checkpoint every 2 steps; the fault hook of granular_fem.fem.checkpoint ends one rank's
process at the second save (step 4): before its piece (between the ranks' writes),
half-way through its piece, or half-way through the manifest. The restart must read
the checkpoint of step 2 and reach, at step 6, the state of a run never interrupted.
The states are compared row by row of the input cell numbering (round-off between
partitions here: 4e-16), so a restart on another number of ranks is checked too.
These tests start MPI jobs themselves and so are not marked ``mpi``.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.fem]

pytest.importorskip("dolfinx")

_DRIVER = """
import sys
import warnings

from granular_fem.fem.transient import TimeStepping
from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

warnings.simplefilter("ignore")
checkpoints, out, mode = sys.argv[1:4]
flow = build_shear_channel(ShearChannel(r_g=0.5, ny=6, nx=1, start="rest"), TimeStepping(dt=0.05, t_end=0.3))
if mode == "restart":
    flow.load_checkpoint(checkpoints)
    print(f"restarted at step {flow.step_count}", flush=True)


def every_second_step(f, info):
    if checkpoints != "-" and f.step_count % 2 == 0:
        f.save_checkpoint(checkpoints)


flow.run(callback=every_second_step)
flow.save_checkpoint(out)
"""

_FAULT_EXIT = 86  # granular_fem.fem.checkpoint's exit code for an injected fault
_REPO = pathlib.Path(__file__).resolve().parents[1]


def _launcher() -> str:
    mpiexec = os.environ.get("GRANULAR_FEM_MPIEXEC") or shutil.which("mpirun")
    if not mpiexec:
        pytest.skip("no MPI launcher (set GRANULAR_FEM_MPIEXEC)")
    return mpiexec


def _run(tmp: pathlib.Path, ranks: int, checkpoints: str, out: str, mode: str, fault: str = ""):
    script = tmp / "driver.py"
    if not script.exists():
        script.write_text(_DRIVER)
    env = dict(
        os.environ,
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
        OMPI_MCA_rmaps_base_oversubscribe="1",
        OMP_NUM_THREADS="1",
        PYTHONPATH=os.pathsep.join([str(_REPO), os.environ.get("PYTHONPATH", "")]),
        GRANULAR_FEM_CHECKPOINT_FAULT=fault,
    )
    command = [sys.executable, "-m", "mpi4py", str(script), checkpoints, out, mode]
    if ranks > 1:
        command = [_launcher(), "-n", str(ranks), *command]
    return subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=tmp)


def _ok(proc) -> None:
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The final states (step 6) of runs never interrupted, on 1 and on 2 ranks."""
    tmp = tmp_path_factory.mktemp("uninterrupted")
    out = {}
    for ranks in (1, 2):
        _ok(_run(tmp, ranks, "-", f"full{ranks}", "run"))
        out[ranks] = tmp / f"full{ranks}"
    return out


def _assert_same_state(path, reference) -> None:
    from granular_fem.fem.checkpoint import read_checkpoint

    m, got = read_checkpoint(path)
    m_ref, want = read_checkpoint(reference)
    assert (m.step, m.t) == (m_ref.step, m_ref.t) == (6, pytest.approx(0.3))
    assert sorted(got) == sorted(want)
    for name in want:
        assert np.abs(got[name] - want[name]).max() < 1e-12, name


@pytest.mark.parametrize(
    ("ranks", "fault", "restart_ranks"),
    [
        (1, "piece:0:2", 1),  # serial, killed before its piece of step 4
        (2, "piece:1:2", 2),  # between the ranks' writes (rank 0's piece of step 4 may be on disk)
        (2, "mid-piece:1:2", 1),  # during rank 1's write; restarted on another number of ranks
        (2, "manifest:0:2", 2),  # during the manifest: every piece of step 4 is on disk
    ],
)
def test_a_killed_run_restarts_in_a_new_process_to_the_uninterrupted_answer(
    tmp_path, uninterrupted, ranks, fault, restart_ranks
):
    from granular_fem.fem.checkpoint import read_checkpoint

    killed = _run(tmp_path, ranks, "ck", "never", "run", fault=fault)
    assert killed.returncode != 0 and not (tmp_path / "never").exists()
    if ranks == 1:  # (a launcher reports the rank's exit code in its own way)
        assert killed.returncode == _FAULT_EXIT
    manifest, _ = read_checkpoint(tmp_path / "ck")
    assert manifest.step == 2 and manifest.ranks == ranks  # the last complete checkpoint
    pieces_of_step_4 = [p for p in (tmp_path / "ck").iterdir() if p.name.startswith("00000004")]
    if fault.startswith("manifest"):
        assert len(pieces_of_step_4) == ranks  # every piece written, the manifest not
    if ranks == 1:
        assert not pieces_of_step_4

    restarted = _run(tmp_path, restart_ranks, "ck", "out", "restart")
    _ok(restarted)
    assert "restarted at step 2" in restarted.stdout
    _assert_same_state(tmp_path / "out", uninterrupted[ranks])

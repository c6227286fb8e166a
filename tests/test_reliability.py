"""Reliability: bad input is refused early and clearly, killed runs keep their output.

The list of every input and fault tried, with what the user sees, is
docs/reliability.md.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from granular_fem.friction import ConstantFriction, JopFriction
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: GrainShape(1.2), "r_g"),
        (lambda: GrainShape(float("nan")), "r_g"),
        (lambda: StressLaw(ConstantFriction(0.4), phi=-1.0), "phi"),
        (lambda: StressLaw(ConstantFriction(0.4), eta=-0.8), "eta"),
        (lambda: StressLaw(ConstantFriction(0.4), delta=0.0), "delta"),
        (lambda: StressLaw(ConstantFriction(0.4), d_g=-1.0), "d_g"),
        (lambda: StressLaw(ConstantFriction(0.4), rho_s=float("inf")), "rho_s"),
        (lambda: StressLaw(ConstantFriction(0.4), nu_weight="speed"), "nu_weight"),
        (lambda: JopFriction(0.5, 0.4, 0.3), "mu_2"),
    ],
)
def test_bad_parameters_are_refused_with_the_name(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_misspelt_option_is_refused():
    with pytest.raises(TypeError):
        StressLaw(ConstantFriction(0.4), etaa=-0.2)


@pytest.mark.fem
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": 0.0, "t_end": 1.0}, "dt"),
        ({"dt": 0.1, "t_end": -1.0}, "t_end"),
        ({"dt": 0.1, "t_end": 1.0, "scheme": "bdf3"}, "scheme"),
        ({"dt": 0.1, "t_end": 1.0, "fabric_method": "rk45"}, "fabric_method"),
        ({"dt": float("nan"), "t_end": 1.0}, "dt"),
    ],
)
def test_bad_time_stepping_is_refused(kwargs, match):
    pytest.importorskip("dolfinx")
    from granular_fem.fem.transient import TimeStepping

    with pytest.raises(ValueError, match=match):
        TimeStepping(**kwargs)


@pytest.mark.fem
def test_scene_errors_come_before_any_solve():
    pytest.importorskip("dolfinx")
    from granular_fem.fem import NormalStress
    from granular_fem.scenes.shear_channel import ShearChannel

    with pytest.raises(ValueError, match="P"):
        NormalStress("top", -0.1)
    with pytest.raises(ValueError, match="P_wall"):
        ShearChannel(P_wall=0.0)
    with pytest.raises(ValueError, match="phi and eta"):
        ShearChannel(r_g=0.7)


@pytest.mark.fem
def test_nan_initial_fields_are_refused():
    pytest.importorskip("dolfinx")
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    flow = build_shear_channel(ShearChannel(ny=2, nx=1), TimeStepping(dt=0.1, t_end=0.2))
    with pytest.raises(ValueError, match="NaN"):
        flow.set_initial(velocity=lambda x: np.vstack([np.full(x.shape[1], np.nan), 0 * x[0]]))
    with pytest.raises(ValueError, match="NaN"):
        flow.set_initial(fabric=np.array([[np.nan, 0], [0, 0.5]]))


@pytest.mark.fem
def test_anisotropic_law_without_shape_is_refused():
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from granular_fem.fem import SteadyFlow, Velocity, rectangle

    dom = rectangle(MPI.COMM_SELF, 1, 1, 1, 1)
    law = StressLaw.thesis_2d(ConstantFriction(0.4), 2.0, -0.2)
    with pytest.raises(ValueError, match="shape"):
        SteadyFlow(dom, law, [Velocity("bottom", (0.0, 0.0))])


_KILL_SCRIPT = textwrap.dedent(
    """
    import sys, ufl
    from granular_fem.fem.output import XDMFSeries, FIELD_NAMES
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel
    flow = build_shear_channel(ShearChannel(r_g=0.5, ny=4, nx=1), TimeStepping(dt=0.05, t_end=100.0))
    v, p = ufl.split(flow.w)
    fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["fabric"]: flow.fabric.A}
    out = XDMFSeries(sys.argv[1], flow.domain.mesh, fields)
    def write(f, info):
        out.write(f.t)
        print("written", out.steps_written, flush=True)
    flow.run(callback=write)
    """
)


@pytest.mark.fem
def test_a_killed_run_keeps_every_finished_step(tmp_path):
    pytest.importorskip("dolfinx")
    h5py = pytest.importorskip("h5py")
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT)
    target = tmp_path / "out.xdmf"
    proc = subprocess.Popen([sys.executable, str(script), str(target)], stdout=subprocess.PIPE, text=True)
    written = 0
    deadline = time.time() + 120
    try:
        for line in proc.stdout:
            if line.startswith("written"):
                written = int(line.split()[1])
            if written >= 4 or time.time() > deadline:
                break
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert written >= 4
    text = target.read_text()
    times = text.count('<Time Value="')
    # every step reported as written is in the file (one Time per step, all fields in it)
    assert times >= written
    with h5py.File(target.with_suffix(".h5"), "r") as h5:
        steps = list(h5["Function"][FIELD("fabric")].keys())
        assert len(steps) >= written
        data = h5["Function"][FIELD("fabric")][steps[written - 1]][()]
    assert np.all(np.isfinite(data))
    # 2-D tensors are written as 3 x 3 (XDMFSeries pads them the same way on every version)
    assert data.shape[1] == 9
    trace = data[:, 0] + data[:, 4]
    assert math.isclose(float(np.mean(trace)), 1.0, abs_tol=1e-12)  # tr A = 1


def FIELD(name):
    from granular_fem.fem.output import FIELD_NAMES

    return FIELD_NAMES[name]


_FAULT_SCRIPT = textwrap.dedent(
    """
    from mpi4py import MPI
    from granular_fem.fem import abort_on_error
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel
    comm = MPI.COMM_WORLD
    abort_on_error()
    flow = build_shear_channel(ShearChannel(ny=4, nx=1), TimeStepping(dt=0.1, t_end=10.0))
    def fault(f, info):
        if comm.rank == 1 and f.step_count == 2:
            raise RuntimeError("injected fault on rank 1")
    flow.run(callback=fault)
    """
)


@pytest.mark.fem
def test_an_exception_on_one_rank_aborts_all_ranks(tmp_path):
    """With `abort_on_error()` a fault on one rank ends the job, with its message, without a hang."""
    pytest.importorskip("dolfinx")
    import shutil

    mpiexec = os.environ.get("GRANULAR_FEM_MPIEXEC") or shutil.which("mpirun")
    if not mpiexec:
        pytest.skip("no MPI launcher")
    script = tmp_path / "fault.py"
    script.write_text(_FAULT_SCRIPT)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    t0 = time.time()
    proc = subprocess.run(
        [mpiexec, "-n", "2", sys.executable, "-m", "mpi4py", str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert proc.returncode != 0
    assert "injected fault on rank 1" in proc.stdout + proc.stderr
    assert time.time() - t0 < 300


@pytest.mark.fem
def test_many_problems_in_one_process():
    """PETSc's options database holds 512 entries: problems must not leave theirs behind."""
    pytest.importorskip("dolfinx")
    from petsc4py import PETSc

    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    before = len(PETSc.Options().getAll())
    flows = [
        build_shear_channel(ShearChannel(ny=2, nx=1), TimeStepping(dt=0.1, t_end=0.1)) for _ in range(60)
    ]
    flows[0].run()
    flows[-1].run()
    assert len(PETSc.Options().getAll()) == before


@pytest.mark.fem
def test_a_2d_law_on_a_3d_mesh_is_refused():
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from granular_fem.fem import SteadyFlow, Velocity, box

    dom = box(MPI.COMM_SELF, (1.0, 1.0, 1.0), (1, 1, 1))
    law = StressLaw.thesis_2d(ConstantFriction(0.4), 2.0, -0.2)
    with pytest.raises(ValueError, match="made for 2-D"):
        SteadyFlow(dom, law, [Velocity("bottom", (0.0, 0.0, 0.0))], shape=GrainShape(0.5))


@pytest.mark.fem
@pytest.mark.mpi
def test_output_written_in_parallel_equals_serial_output(mpi_tmp_path):
    """The XDMF of a run on all ranks holds the same values as the serial run's (sorted by position)."""
    pytest.importorskip("dolfinx")
    h5py = pytest.importorskip("h5py")
    import ufl
    from mpi4py import MPI

    from granular_fem.fem.output import FIELD_NAMES, XDMFSeries
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    def run(comm, name):
        flow = build_shear_channel(
            ShearChannel(r_g=0.5, ny=6, nx=2), TimeStepping(dt=0.1, t_end=0.3), comm=comm
        )
        v, _ = ufl.split(flow.w)
        out = XDMFSeries(mpi_tmp_path / name, flow.domain.mesh, {FIELD_NAMES["velocity"]: v})
        flow.run(callback=lambda f, i: out.write(f.t))

    world = MPI.COMM_WORLD
    run(world, "parallel.xdmf")
    if world.rank == 0:
        run(MPI.COMM_SELF, "serial.xdmf")
    world.barrier()
    if world.rank == 0:
        rows = []
        for name in ("parallel.h5", "serial.h5"):
            with h5py.File(mpi_tmp_path / name, "r") as h5:
                x = h5["Mesh/mesh/geometry"][()]
                steps = sorted(h5["Function"][FIELD_NAMES["velocity"]].keys())
                u = h5["Function"][FIELD_NAMES["velocity"]][steps[-1]][()]
            order = np.lexsort((x[:, 1], x[:, 0]))
            rows.append((x[order], u[order]))
        (xp, up), (xs, us) = rows
        assert xp.shape == xs.shape and np.allclose(xp, xs)
        assert np.abs(up - us).max() < 1e-10

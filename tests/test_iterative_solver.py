"""The iterative linear solver: the same solutions as MUMPS, for steady and transient problems.

* The steady 3-D sheared box (the calibration's r_g = 0.5 law, fabric fixed
  point, a perturbed Newton start) and one transient step of the 2-D shear
  channel from rest (periodic sides, so Newton runs on the reduced unknowns):
  ``linear_solver="iterative"`` and ``"direct"`` converge to the same solution,
  to the Krylov tolerance (relative 1e-7 per Newton step).
* The transient problem really runs the Krylov solver when asked (PETSc's KSP
  is FGMRES, not preonly, and it iterates): it used to drop the option and
  run MUMPS.
* The velocity block's AMG gets the vector structure: block size d and the
  rigid-body modes as near null space, read back from PETSc's sub-matrix;
  each attached mode is a rigid motion (∫ |sym grad z|² = 0) and they are
  orthonormal.

Serially and under ``mpirun -n 2``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = [pytest.mark.fem, pytest.mark.mpi]

pytest.importorskip("dolfinx")

# ksp_rtol of ITERATIVE_OPTIONS: the last Newton correction is accurate to it
KRYLOV_RTOL = 1e-7


def _box(linear_solver: str, n: int = 3):
    from mpi4py import MPI

    from granular_fem.fem import SolverOptions
    from granular_fem.friction import PowerLawFriction
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw

    law = StressLaw.thesis_3d(
        PowerLawFriction(0.1, 0.6, 0.4), 1.5, -0.45 * math.tanh(1.5), d_g=0.01, delta=1e-6
    )
    cfg = ShearedLayer(dim=3, gamma_dot=1.0, P_wall=1.0, n=n, periodic=False)
    problem = build_sheared_layer(
        cfg, law, GrainShape(0.5), SolverOptions(linear_solver=linear_solver), MPI.COMM_WORLD
    )
    problem.set_initial(
        velocity=lambda x: np.vstack(
            [
                x[1] + 0.3 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]) * np.sin(np.pi * x[2]),
                0.1 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]),
                0 * x[0],
            ]
        )
    )
    return problem


def _relative_difference(a, b) -> float:
    """‖a - b‖/‖b‖ over the nodes, matched by position (a and b may be on different partitions)."""
    from granular_fem.fem.fields import nodal_values

    na, nb = nodal_values(a, gather=True), nodal_values(b, gather=True)
    comm = a.function_space.mesh.comm
    value = None
    if comm.rank == 0:
        ia = np.lexsort(np.round(na.x, 12).T[::-1])
        ib = np.lexsort(np.round(nb.x, 12).T[::-1])
        assert np.allclose(na.x[ia], nb.x[ib])
        va, vb = np.asarray(na.values)[ia], np.asarray(nb.values)[ib]
        value = float(np.linalg.norm(va - vb) / np.linalg.norm(vb))
    return comm.bcast(value, root=0)


def _counting(solver) -> list[int]:
    """Record the Krylov iterations of every solve of ``solver``."""
    counts, inner = [], solver.solve

    def counted():
        try:
            return inner()
        finally:
            counts.append(solver.snes.getLinearSolveIterations())

    solver.solve = counted
    return counts


def test_steady_box_iterative_equals_direct():
    direct = _box("direct").solve()
    problem = _box("iterative")
    krylov = _counting(problem.solver)
    iterative = problem.solve()
    assert problem.solver.snes.getKSP().getType() == "fgmres"
    assert sum(krylov) > 0
    assert iterative.fabric_iterations == direct.fabric_iterations
    assert _relative_difference(iterative.velocity, direct.velocity) < KRYLOV_RTOL
    assert _relative_difference(iterative.pressure, direct.pressure) < KRYLOV_RTOL
    assert _relative_difference(iterative.fabric, direct.fabric) < KRYLOV_RTOL


def test_velocity_block_has_the_rigid_body_modes_as_near_null_space():
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    problem = _box("iterative")
    problem.solve()
    ksp_u = problem.solver.snes.getKSP().getPC().getFieldSplitSubKSP()[0]
    assert ksp_u.getPC().getType() == "gamg"
    _, Puu = ksp_u.getOperators()
    assert Puu.getBlockSize() == 3
    nsp = Puu.getNearNullSpace()
    modes = nsp.getVecs()
    assert len(modes) == 6  # 3 translations, 3 rotations
    gram = np.array([[zi.dot(zj) for zj in modes] for zi in modes])
    assert np.allclose(gram, np.eye(6), atol=1e-12)

    # each mode, put back into a velocity field, is a rigid motion: sym grad z = 0
    W = problem.W
    im = W.dofmap.index_map
    local = problem.solver.split_is["u"].getIndices() - im.local_range[0] * W.dofmap.index_map_bs
    z = fem.Function(W)
    zv, _ = ufl.split(z)
    strain = C.form(ufl.inner(ufl.sym(ufl.grad(zv)), ufl.sym(ufl.grad(zv))) * ufl.dx)
    length = C.form(ufl.inner(zv, zv) * ufl.dx)
    comm = MPI.COMM_WORLD
    for mode in modes:
        z.x.array[:] = 0.0
        z.x.array[local] = mode.array_r
        z.x.scatter_forward()
        size = comm.allreduce(fem.assemble_scalar(length), op=MPI.SUM)
        assert size > 1e-6
        assert comm.allreduce(fem.assemble_scalar(strain), op=MPI.SUM) < 1e-20 * size


def _channel_step(linear_solver: str):
    from mpi4py import MPI

    from granular_fem.fem import SolverOptions
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, start="rest", ny=8, nx=2)
    flow = build_shear_channel(
        cfg,
        TimeStepping(dt=0.02, t_end=0.02, scheme="bdf1"),
        SolverOptions(linear_solver=linear_solver),
        comm=MPI.COMM_WORLD,
    )
    krylov = _counting(flow.solver)
    flow.step()
    return flow, krylov


def test_transient_iterative_runs_krylov_and_equals_direct():
    direct, _ = _channel_step("direct")
    assert direct.solver.snes.getKSP().getType() == "preonly"
    flow, krylov = _channel_step("iterative")
    ksp = flow.solver.snes.getKSP()
    assert ksp.getType() == "fgmres"
    assert ksp.getPC().getType() == "fieldsplit"
    assert sum(krylov) > 0
    assert flow.solver.near_nullspace is not None
    assert len(flow.solver.near_nullspace.getVecs()) == 3  # 2-D: 2 translations, 1 rotation
    assert _relative_difference(flow.velocity(), direct.velocity()) < KRYLOV_RTOL
    assert _relative_difference(flow.pressure(), direct.pressure()) < KRYLOV_RTOL


def test_petsc_options_from_command_line_words():
    from granular_fem.fem.solver import parse_petsc_options

    assert parse_petsc_options(["ksp_rtol=1e-8", "-ksp_monitor", "fieldsplit_u_pc_gamg_threshold=0.05"]) == {
        "ksp_rtol": "1e-8",
        "ksp_monitor": "",
        "fieldsplit_u_pc_gamg_threshold": "0.05",
    }
    with pytest.raises(ValueError, match="key=value"):
        parse_petsc_options(["=3"])


def test_the_iterative_jacobian_applied_from_p_equals_the_assembled_jacobian():
    """The iterative solver applies J as P minus P's pressure block; it must equal assembled J.

    On the steady box (no constraint) and the periodic channel (the reduced
    operator PᵀJP), at a flowing state, for a random vector: the relative
    difference is at round-off.
    """
    from petsc4py import PETSc

    from granular_fem import _compat as C
    from granular_fem.fem import SolverOptions
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    box = _box("iterative")
    channel = build_shear_channel(
        ShearChannel(r_g=0.5, start="linear", ny=8, nx=2),
        TimeStepping(dt=0.02, t_end=0.02, scheme="bdf1"),
        SolverOptions(linear_solver="iterative"),
    )
    for solver in (box.solver, channel.solver):
        assert (solver.A_red if solver.constraint else solver.A).getType() == "python"
        J = C.create_matrix(solver._J)
        C.assemble_matrix(J, solver._J, solver.bcs)
        if solver.constraint is None:
            solver._jacobian(None, solver.x, solver.A, solver.Pmat)
            A, J_ref = solver.A, J
        else:
            solver._jacobian_reduced(None, solver.x_red, solver.A_red, solver.Pmat_red)
            A, J_ref = solver.A_red, J.ptap(solver.constraint.P)
        x = J_ref.createVecRight()
        x.setRandom(PETSc.Random().create(x.comm))
        y, y_ref = J_ref.createVecLeft(), J_ref.createVecLeft()
        A.mult(x, y)
        J_ref.mult(x, y_ref)
        y.axpy(-1.0, y_ref)
        assert y.norm() <= 1e-12 * y_ref.norm()

"""Platform smoke test: the same code runs on every supported dolfinx.

Taylor-Hood P2/P1 Stokes through granular_fem._compat on Poiseuille flow,
whose exact solution (u = (y(1 - y), 0), p = 2(1 - x)) lies in the discrete
space, so the error is round-off; an XDMF file is written and read back; a
UFL tensor expression is interpolated into a DG tensor space.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.fem, pytest.mark.mpi]

dolfinx = pytest.importorskip("dolfinx")


def _stokes_poiseuille(n: int):
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI
    from petsc4py import PETSc

    from granular_fem import _compat as C

    comm = MPI.COMM_WORLD
    msh = mesh.create_unit_square(comm, n, n)
    P2 = C.element("Lagrange", msh, 2, (2,))
    P1 = C.element("Lagrange", msh, 1)
    W = C.functionspace(msh, C.mixed_element([P2, P1]))
    V, _ = C.collapse(W.sub(0))
    (u, p), (v, q) = ufl.TrialFunctions(W), ufl.TestFunctions(W)
    a = (ufl.inner(ufl.grad(u), ufl.grad(v)) - p * ufl.div(v) - q * ufl.div(u)) * ufl.dx
    zero = fem.Constant(msh, C.ScalarType(0.0))
    L = zero * q * ufl.dx

    u_exact = fem.Function(V)
    u_exact.interpolate(lambda x: np.vstack([x[1] * (1 - x[1]), np.zeros_like(x[0])]))
    fdim = msh.topology.dim - 1
    facets = mesh.locate_entities_boundary(
        msh, fdim, lambda x: np.isclose(x[0], 0) | np.isclose(x[1], 0) | np.isclose(x[1], 1)
    )
    dofs = fem.locate_dofs_topological((W.sub(0), V), fdim, facets)
    bcs = [fem.dirichletbc(u_exact, dofs, W.sub(0))]

    a_c, L_c = C.form(a), C.form(L)
    A = C.create_matrix(a_c)
    C.assemble_matrix(A, a_c, bcs)
    w = fem.Function(W)
    b = C.petsc_vec(w).duplicate()
    C.assemble_vector(b, L_c)
    C.apply_lifting(b, [a_c], [bcs])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    C.set_bc(b, bcs)
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    ksp.solve(b, C.petsc_vec(w))
    assert ksp.getConvergedReason() > 0
    w.x.scatter_forward()
    uh, ph = w.sub(0).collapse(), w.sub(1).collapse()
    x = ufl.SpatialCoordinate(msh)
    eu = fem.assemble_scalar(C.form(ufl.inner(uh - u_exact, uh - u_exact) * ufl.dx))
    ep = fem.assemble_scalar(C.form((ph - 2 * (1 - x[0])) ** 2 * ufl.dx))
    eu, ep = (np.sqrt(comm.allreduce(e, op=MPI.SUM)) for e in (eu, ep))
    return msh, uh, ph, eu, ep


def test_taylor_hood_stokes_is_exact_on_poiseuille():
    _, _, _, eu, ep = _stokes_poiseuille(6)
    assert eu < 1e-11
    assert ep < 1e-10


def test_xdmf_written_and_readable(mpi_tmp_path):
    from dolfinx import fem, io

    from granular_fem import _compat as C

    msh, uh, ph, _, _ = _stokes_poiseuille(4)
    V1 = C.functionspace(msh, C.element("Lagrange", msh, 1, (2,)))
    u1 = fem.Function(V1)
    u1.interpolate(uh)
    u1.name = "velocity"
    path = mpi_tmp_path / "smoke.xdmf"
    with io.XDMFFile(msh.comm, str(path), "w") as f:
        f.write_mesh(msh)
        f.write_function(u1, 0.0)
    msh.comm.barrier()
    if msh.comm.rank == 0:
        h5py = pytest.importorskip("h5py")
        text = path.read_text()
        assert 'Name="velocity"' in text
        with h5py.File(path.with_suffix(".h5"), "r") as h5:
            data = h5["Function/velocity/0"][()]
        # the exact peak velocity 1/4 at y = 1/2 is a P1 node on an even mesh
        assert abs(data[:, 0].max() - 0.25) < 1e-10


def test_ufl_tensor_interpolates_into_dg_tensor_space():
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI

    from granular_fem import _compat as C

    msh = mesh.create_unit_square(MPI.COMM_WORLD, 3, 3)
    for degree in (0, 1):
        T = C.functionspace(msh, C.element("DG", msh, degree, (2, 2)))
        x = ufl.SpatialCoordinate(msh)
        expr = ufl.as_matrix([[x[0], x[1]], [2 * x[1], 1 + x[0] * 0]])
        A = fem.Function(T)
        A.interpolate(C.expression(expr, C.interpolation_points(T), msh))
        vals = A.x.array.reshape(-1, 4)
        # DG1 reproduces the linear field; DG0 holds cell-midpoint values
        err = fem.assemble_scalar(C.form(ufl.inner(A - expr, A - expr) * ufl.dx))
        err = np.sqrt(msh.comm.allreduce(err, op=MPI.SUM))
        if degree == 1:
            assert err < 1e-12
        else:
            assert 1e-3 < err < 0.3
        assert np.allclose(vals[:, 3], 1.0)

"""granular_fem's own periodic constraint: matching, errors on every rank, reduced solves."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.fem, pytest.mark.mpi]

pytest.importorskip("dolfinx")


def _domain(n=4):
    from mpi4py import MPI

    from granular_fem.fem import rectangle

    return rectangle(MPI.COMM_WORLD, 1.0, 1.0, n, n)


def test_scalar_space_prolongation_is_periodic():
    from dolfinx import fem

    from granular_fem import _compat as C
    from granular_fem.fem import PeriodicConstraint

    dom = _domain()
    V = C.functionspace(dom.mesh, C.element("Lagrange", dom.mesh, 2))
    pc = PeriodicConstraint(dom, V, "right", "left", (-1.0, 0.0))
    assert pc.num_slaves == 2 * 4 + 1  # the right side's P2 dofs
    # a reduced vector from a periodic field comes back unchanged; the right side copies the left
    u = fem.Function(V)
    u.interpolate(lambda x: np.cos(2 * np.pi * x[0]) + x[1] ** 2)
    xr = pc.reduced_vector()
    full = C.petsc_vec(u).duplicate()
    pc.restrict(C.petsc_vec(u), xr)
    pc.prolong(xr, full)
    assert np.abs(full.array - C.petsc_vec(u).array).max() < 1e-12
    u.interpolate(lambda x: x[0])  # not periodic: prolongation makes the right side equal the left (0)
    pc.restrict(C.petsc_vec(u), xr)
    pc.prolong(xr, full)
    X = V.tabulate_dof_coordinates()[: len(full.array)]
    right = np.isclose(X[:, 0], 1.0)
    assert np.abs(full.array[right]).max(initial=0.0) < 1e-12


def test_mismatch_raises_on_every_rank():
    from granular_fem import _compat as C
    from granular_fem.fem import PeriodicConstraint

    dom = _domain()
    V = C.functionspace(dom.mesh, C.element("Lagrange", dom.mesh, 1))
    with pytest.raises(ValueError, match="no master dof"):
        PeriodicConstraint(dom, V, "right", "left", (-0.9, 0.0))

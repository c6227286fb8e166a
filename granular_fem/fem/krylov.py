"""Pieces of the iterative (Krylov) linear solver that PETSc takes as objects.

The near null space of the velocity block's AMG (the rigid-body modes,
orthonormalised) and the Jacobian applied from the preconditioning matrix
(:class:`JacobianFromP`), used by :class:`granular_fem.fem.solver.NonlinearSolver`.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

__all__ = ["JacobianFromP", "near_nullspace"]


def near_nullspace(modes: np.ndarray, comm: MPI.Comm) -> PETSc.NullSpace:
    """An orthonormal PETSc near null space from the columns of ``modes`` (owned rows)."""
    vecs: list[PETSc.Vec] = []
    for col in modes.T:
        vec = PETSc.Vec().createMPI((len(col), PETSc.DECIDE), comm=comm)
        vec.setArray(np.ascontiguousarray(col, dtype=PETSc.ScalarType))
        for other in vecs:  # modified Gram-Schmidt
            vec.axpy(-vec.dot(other), other)
        vec.normalize()
        vecs.append(vec)
    return PETSc.NullSpace().create(vectors=vecs, comm=comm)


class JacobianFromP:
    """The Jacobian as P with its pressure block removed: y = P x - [0; P_pp x_p] (a PETSc shell).

    The iterative solver's preconditioning matrix is the Jacobian plus -M_p/η_eff in
    the pressure block, where the Jacobian itself has none (the continuity row
    -q div v does not depend on p; the velocity rows' dependence on p is J_up).
    PCFIELDSPLIT takes every block from the preconditioning matrix (its
    diag/off-diagonal ``use_amat`` options are off), so the outer Krylov solver
    needs only the Jacobian's action: this shell gives it from P and P's small
    pressure block, and the Jacobian is neither assembled nor stored (one of the
    two full matrices and half the Jacobian assembly saved).
    """

    def __init__(self, P: PETSc.Mat) -> None:
        self.P = P
        self.is_p: PETSc.IS | None = None
        self.P_pp: PETSc.Mat | None = None
        self._t: PETSc.Vec | None = None

    def update(self) -> None:
        """Extract P's pressure block (after every assembly of P)."""
        assert self.is_p is not None  # set from the split ISs before the first solve
        self.P_pp = self.P.createSubMatrix(self.is_p, self.is_p, submat=self.P_pp)
        if self._t is None:
            self._t = self.P_pp.createVecLeft()

    def mult(self, mat: PETSc.Mat, x: PETSc.Vec, y: PETSc.Vec) -> None:
        """Y = J x."""
        assert self.P_pp is not None and self._t is not None and self.is_p is not None
        self.P.mult(x, y)
        xp, yp = x.getSubVector(self.is_p), y.getSubVector(self.is_p)
        self.P_pp.mult(xp, self._t)
        yp.axpy(-1.0, self._t)
        x.restoreSubVector(self.is_p, xp)
        y.restoreSubVector(self.is_p, yp)

    def shell(self, comm: MPI.Comm) -> PETSc.Mat:
        """The Jacobian as a PETSc shell matrix (type "python") of P's sizes."""
        A = PETSc.Mat().createPython(self.P.getSizes(), self, comm=comm)
        A.setUp()
        return A

    def release(self) -> None:
        """Free the pressure block and the work vector.

        Not named ``destroy``: petsc4py calls a Python context's ``destroy(mat)`` when
        the shell matrix itself is destroyed, which may happen before or after this.
        """
        for obj in (self.P_pp, self._t):
            if obj is not None:
                obj.destroy()

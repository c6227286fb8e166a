"""The fabric tensor A as a field in a DG tensor space, updated pointwise.

A lives in a discontinuous Lagrange space of d x d tensors (DG0 or DG1).
The velocity gradient L = grad v is interpolated into the same space, so at
every DG node the core's pointwise fabric functions (NumPy, vectorised over
all nodes) turn L into A: the steady fabric A_ss(L) in steady problems, one
integrator step in transient ones. No fabric is carried for spheres.

DG1 holds grad v of a P2 velocity exactly on simplices (grad v is then
piecewise linear); DG0 holds its cell-midpoint values.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import ufl
from dolfinx import fem

from .. import _compat as C

__all__ = ["FabricField"]


class FabricField:
    """A (and L) at the nodes of a DG tensor space.

    Args:
        mesh: the dolfinx mesh.
        degree: 0 (DG0, one value per cell) or 1 (DG1).
    """

    def __init__(self, mesh: Any, degree: int = 1) -> None:
        if degree not in (0, 1):
            raise ValueError(f"FabricField: degree = {degree!r}; the fabric is stored in DG0 or DG1")
        self.mesh = mesh
        self.dim = mesh.geometry.dim
        self.degree = degree
        d = self.dim
        self.space = C.functionspace(mesh, C.element("DG", mesh, degree, (d, d)))
        self.A = fem.Function(self.space)
        self.A.name = "fabric"
        self.L = fem.Function(self.space)
        self.L.name = "velocity_gradient"
        self._L_expr: Any = None
        self.set_isotropic()

    @property
    def num_nodes(self) -> int:
        """Local DG nodes (owned and ghost)."""
        return self.A.x.array.size // (self.dim * self.dim)

    @property
    def num_owned(self) -> int:
        """DG nodes owned by this rank."""
        im = self.space.dofmap.index_map
        return im.size_local

    def set_isotropic(self) -> None:
        """A = 1/d at every node."""
        self.set(np.broadcast_to(np.eye(self.dim) / self.dim, (self.num_nodes, self.dim, self.dim)))

    def values(self) -> np.ndarray:
        """A at the local nodes as an (n, d, d) array (a copy)."""
        return self.A.x.array.reshape(-1, self.dim, self.dim).copy()

    def set(self, A: np.ndarray) -> None:
        """Write A (n, d, d) into the field and make ghosts consistent."""
        self.A.x.array[:] = np.ascontiguousarray(A).reshape(-1)
        self.A.x.scatter_forward()

    def bind_velocity(self, v: fem.Function) -> None:
        """Compile grad v at the DG nodes once; :meth:`velocity_gradient` evaluates it."""
        self._L_expr = C.expression(ufl.grad(v), C.interpolation_points(self.space), self.mesh)

    def velocity_gradient(self) -> np.ndarray:
        """L = grad v at the local nodes, (n, d, d), from the bound velocity."""
        if self._L_expr is None:
            raise RuntimeError("FabricField.velocity_gradient: call bind_velocity(v) first")
        self.L.interpolate(self._L_expr)
        self.L.x.scatter_forward()
        return self.L.x.array.reshape(-1, self.dim, self.dim).copy()

"""XDMF time series that open in ParaView, with named fields and units in the names.

Continuous fields are written at the mesh vertices (velocity and pressure
interpolated into P1: XDMF stores one value per geometry node; dolfinx 0.9+
refuses P2 and 0.5 silently takes vertex values, so both are made explicit
here); tensors and pointwise fields (fabric, stress, dissipation density,
inertial number) as cell values (DG0). The file is closed and reopened in
append mode after every written step, so a run killed mid-way leaves a file
that holds every finished step.
"""

from __future__ import annotations

import pathlib

import numpy as np
import ufl
from dolfinx import fem, io

from .. import _compat as C

__all__ = ["XDMFSeries", "FIELD_NAMES", "fabric_fields"]

#: Output names: field -> name in the file (units in brackets; no '/' for HDF5).
FIELD_NAMES = {
    "velocity": "velocity [m s^-1]",
    "pressure": "pressure [Pa]",
    "fabric": "fabric A [1]",
    "fabric_eigenvalues": "fabric eigenvalues [1]",
    "fabric_direction": "fabric principal direction [1]",
    "stress": "stress T [Pa]",
    "dissipation": "dissipation density [W m^-3]",
    "inertial_number": "inertial number I [1]",
}


class XDMFSeries:
    """A time series of named fields in one XDMF file.

    Args:
        path: the .xdmf file (its .h5 beside it).
        mesh: the dolfinx mesh.
        fields: output name -> a Function or a UFL expression to sample.
            Vector expressions of the velocity kind go to P1, everything else
            to DG0 (cell values).
    """

    def __init__(self, path: str | pathlib.Path, mesh, fields: dict):
        self.path = pathlib.Path(path)
        self.mesh = mesh
        comm = mesh.comm
        if comm.rank == 0:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        self._out = []
        for name, source in fields.items():
            shape = source.ufl_shape
            continuous = name.startswith(("velocity", "pressure"))
            family, degree = ("Lagrange", 1) if continuous else ("DG", 0)
            V = C.functionspace(mesh, C.element(family, mesh, degree, shape))
            f = fem.Function(V)
            f.name = name
            if isinstance(source, fem.Function) and continuous:
                sampler = source
            else:
                sampler = C.expression(source, C.interpolation_points(V), mesh)
            self._out.append((f, sampler))
        with io.XDMFFile(comm, str(self.path), "w") as xdmf:
            xdmf.write_mesh(mesh)
        self.steps_written = 0

    def write(self, t: float) -> None:
        """Sample every field and append it at time t; the file is closed after."""
        for f, sampler in self._out:
            f.interpolate(sampler)
            if not np.all(np.isfinite(f.x.array)):
                raise FloatingPointError(
                    f"XDMFSeries: field {f.name!r} has non-finite values at t = {t:g}; nothing was written"
                )
        with io.XDMFFile(self.mesh.comm, str(self.path), "a") as xdmf:
            for f, _ in self._out:
                xdmf.write_function(f, t)
        self.steps_written += 1


def fabric_fields(A) -> dict:
    """The fabric's eigen-decomposition for output: largest eigenvalue's direction and both extremes.

    2-D closed forms: λ± = tr/2 ± sqrt(((A11 - A22)/2)² + A12²) and the principal
    direction at angle θ = atan2(2 A12, A11 - A22)/2.
    """
    if A.ufl_shape != (2, 2):
        return {}
    half = 0.5 * (A[0, 0] - A[1, 1])
    r = ufl.sqrt(half**2 + A[0, 1] ** 2)
    m = 0.5 * (A[0, 0] + A[1, 1])
    theta = 0.5 * C.atan2(2 * A[0, 1], A[0, 0] - A[1, 1] + 1e-300)
    return {
        FIELD_NAMES["fabric_eigenvalues"]: ufl.as_vector([m + r, m - r]),
        FIELD_NAMES["fabric_direction"]: ufl.as_vector([ufl.cos(theta), ufl.sin(theta)]),
    }

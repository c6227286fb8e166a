"""XDMF time series that open in ParaView, with named fields and units in the names.

Continuous fields are written at the mesh vertices (velocity and pressure
interpolated into P1: XDMF stores one value per geometry node; dolfinx 0.9+
refuses P2 and 0.5 silently takes vertex values, so both are made explicit
here); tensors and pointwise fields (fabric, stress, dissipation density,
inertial number) as cell values (DG0), 2-D tensors as 3 x 3 with a zero third
row and column (the layout ParaView reads, the same on every dolfinx). The file is closed and reopened in
append mode after every written step, so a run killed mid-way leaves a file
that holds every finished step.
"""

from __future__ import annotations

import pathlib

import numpy as np
import ufl
from dolfinx import fem, io

from .. import _compat as C

__all__ = ["XDMFSeries", "FIELD_NAMES", "fabric_fields", "ProgressLine"]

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
            if source.ufl_shape == (2, 2):
                # written as 3 x 3 (zero third row and column): dolfinx pads 2-D tensors
                # differently by version (0.5 per row, 0.11 at the end), ParaView wants 3 x 3
                source = ufl.as_matrix(
                    [[source[0, 0], source[0, 1], 0.0], [source[1, 0], source[1, 1], 0.0], [0.0, 0.0, 0.0]]
                )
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


class ProgressLine:
    """A progress line per step: time, strain, Newton iterations, residual, dissipation, timing.

    Use as ``flow.run(progress=ProgressLine(t_end, strain_rate))``. Printed on
    rank 0 only; ``quiet`` prints nothing, ``verbose`` adds the coupling passes,
    halvings and roughness.

    Args:
        t_end: end time (s), for the estimate of the remaining time.
        strain_rate: the scene's strain rate (1/s), to print the strain; None omits it.
        every: print every n-th step.
        quiet: print nothing.
        verbose: print more.
        stream: where to print (default sys.stdout).
    """

    def __init__(
        self,
        t_end: float,
        strain_rate: float | None = None,
        every: int = 1,
        quiet: bool = False,
        verbose: bool = False,
        stream=None,
    ):
        import sys
        import time

        self.t_end, self.rate, self.every = t_end, strain_rate, max(1, int(every))
        self.quiet, self.verbose = quiet, verbose
        self.stream = stream or sys.stdout
        self._t0 = time.perf_counter()
        self._t_start = None

    def __call__(self, flow, info) -> None:
        """Print the line of the step just taken (the ``progress`` hook of TransientFlow.run)."""
        import time

        if self.quiet or flow.domain.comm.rank != 0 or flow.step_count % self.every:
            return
        if self._t_start is None:
            self._t_start = flow.t - info.dt
        elapsed = time.perf_counter() - self._t0
        done = (flow.t - self._t_start) / max(self.t_end - self._t_start, 1e-300)
        eta = elapsed * (1 - done) / done if done > 0 else float("nan")
        residual = flow.solver.history[-1] if flow.solver.history else float("nan")
        parts = [f"step {flow.step_count:5d}", f"t {flow.t:9.4g}"]
        if self.rate is not None:
            parts.append(f"strain {abs(self.rate) * flow.t:7.3f}")
        parts += [
            f"newton {info.newton_iterations:3d}",
            f"res {residual:8.2e}",
            f"min T:D {info.min_dissipation:+9.2e}",
            f"elapsed {elapsed:7.1f} s",
            f"left {eta:7.1f} s",
        ]
        if self.verbose:
            parts += [
                f"passes {info.coupling_iterations}",
                f"halvings {info.halvings}",
                f"rough {info.roughness:.1e}",
            ]
        print("  ".join(parts), file=self.stream, flush=True)

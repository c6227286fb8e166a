"""The finite-element floor: meshes with named boundaries, forms, SNES, problems.

Everything here imports dolfinx (through :mod:`granular_fem._compat`).
"""

import sys as _sys

from mpi4py import MPI  # first: the PyPI wheel loads libmpi through mpi4py.MPI

from . import fields
from .boundary import FreeSlip, NormalStress, Traction, Velocity
from .domain import Domain, box, load_gmsh, rectangle
from .fabric_field import FabricField
from .fields import boundary_force, boundary_torque, diagnostics, nodal_values, sample
from .meshes import load_mesh
from .output import ProgressLine, XDMFSeries, output_fields
from .periodic import PeriodicConstraint
from .probes import BoundaryMean, MeanFabric, Probe, VolumeMean, WallForce, WallTraction, recorder
from .problem import FlowProblem, SolverOptions
from .solver import NonlinearSolver, SolveError
from .steady import SteadyFlow, SteadyResult
from .stepping import IllPosedError, StepInfo, TimeStepping, TransientError
from .transient import TransientFlow

__all__ = [
    "Domain",
    "rectangle",
    "box",
    "load_gmsh",
    "load_mesh",
    "Velocity",
    "Traction",
    "NormalStress",
    "FreeSlip",
    "FabricField",
    "PeriodicConstraint",
    "NonlinearSolver",
    "SolveError",
    "FlowProblem",
    "SolverOptions",
    "SteadyFlow",
    "SteadyResult",
    "TransientFlow",
    "TimeStepping",
    "StepInfo",
    "TransientError",
    "IllPosedError",
    "XDMFSeries",
    "ProgressLine",
    "output_fields",
    "fields",
    "boundary_force",
    "boundary_torque",
    "diagnostics",
    "nodal_values",
    "sample",
    "Probe",
    "WallTraction",
    "WallForce",
    "BoundaryMean",
    "VolumeMean",
    "MeanFabric",
    "recorder",
]


def _abort_on_uncaught_exception(exc_type, exc, tb) -> None:
    """Print the failing rank's traceback once, then abort every rank.

    Without this, an exception on one rank leaves the others waiting in a
    collective, and PETSc's finalisation at exit (itself collective) hangs the
    failing rank too; ``python -m mpi4py`` alone does not help, since it
    aborts only at interpreter exit, after that finalisation.
    """
    import time

    # the one-line cause first: a launcher may drop the tail of a killed rank's output
    _sys.stderr.write(f"granular_fem: rank {MPI.COMM_WORLD.rank} failed: {exc_type.__name__}: {exc}\n")
    _sys.stderr.flush()
    _previous_excepthook(exc_type, exc, tb)
    _sys.stderr.flush()
    _sys.stdout.flush()
    time.sleep(0.5)  # let the launcher forward the output before the job is killed
    MPI.COMM_WORLD.Abort(1)


if MPI.COMM_WORLD.size > 1 and _sys.excepthook is _sys.__excepthook__:
    _previous_excepthook = _sys.excepthook
    _sys.excepthook = _abort_on_uncaught_exception

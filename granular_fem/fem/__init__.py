"""The finite-element floor: meshes with named boundaries, forms, SNES, problems.

Everything here imports dolfinx (through :mod:`granular_fem._compat`).
Importing it changes no process-wide state; an MPI script that must end every
rank when one rank raises calls :func:`abort_on_error` once.
"""

import sys as _sys
from types import TracebackType

from mpi4py import MPI  # first: the PyPI wheel loads libmpi through mpi4py.MPI

from . import fields, probes
from .boundary import FreeSlip, NormalStress, Traction, Velocity
from .domain import Domain, box, load_gmsh, rectangle
from .fabric_field import FabricField
from .fields import boundary_force, boundary_torque, diagnostics, nodal_values, sample
from .meshes import load_mesh
from .output import ProgressLine, XDMFSeries, output_fields
from .periodic import PeriodicConstraint
from .probes import *  # noqa: F403 (the names of probes.__all__, listed once there)
from .problem import FlowProblem, SolverOptions
from .pseudo_time import PseudoTime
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
    "PseudoTime",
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
    "probes",
    "abort_on_error",
]
__all__ += probes.__all__


def abort_on_error(comm: MPI.Comm | None = None) -> None:
    """Make an uncaught exception on any rank abort every rank (call once, at the top of a script).

    Without it an exception on one rank leaves the others waiting in a
    collective, and PETSc's finalisation at exit (itself collective) hangs
    the failing rank too. ``python -m mpi4py`` does not help where petsc4py
    finalises PETSc before mpi4py aborts (Debian 12: PETSc 3.18, mpi4py 3.1).
    This installs a ``sys.excepthook`` that prints the failing rank's one-line
    cause and traceback, then calls ``comm.Abort(1)``; on one rank, or when a
    hook other than Python's own is already installed, it does nothing.

    Args:
        comm: the communicator to abort (default ``MPI.COMM_WORLD``).
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    if comm.size == 1 or _sys.excepthook is not _sys.__excepthook__:
        return

    def hook(exc_type: type[BaseException], exc: BaseException, tb: TracebackType | None) -> None:
        import time

        # the one-line cause first: a launcher may drop the tail of a killed rank's output
        _sys.stderr.write(f"granular_fem: rank {comm.rank} failed: {exc_type.__name__}: {exc}\n")
        _sys.stderr.flush()
        _sys.__excepthook__(exc_type, exc, tb)
        _sys.stderr.flush()
        _sys.stdout.flush()
        time.sleep(0.5)  # let the launcher forward the output before the job is killed
        comm.Abort(1)

    _sys.excepthook = hook

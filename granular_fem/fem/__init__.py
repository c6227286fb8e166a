"""The finite-element floor: meshes with named boundaries, forms, SNES, problems.

Everything here imports dolfinx (through :mod:`granular_fem._compat`).
"""

from mpi4py import MPI  # noqa: F401  (first: the PyPI wheel loads libmpi through mpi4py.MPI)

from .boundary import FreeSlip, NormalStress, Traction, Velocity
from .domain import Domain, box, load_gmsh, rectangle
from .fabric_field import FabricField
from .meshes import load_mesh
from .periodic import PeriodicConstraint
from .solver import NonlinearSolver, SolveError
from .steady import SolverOptions, SteadyFlow, SteadyResult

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
    "SolverOptions",
    "SteadyFlow",
    "SteadyResult",
]

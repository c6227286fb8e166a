"""The finite-element floor: meshes with named boundaries, forms, SNES, problems.

Everything here imports dolfinx (through :mod:`granular_fem._compat`).
"""

from .boundary import FreeSlip, NormalStress, Traction, Velocity
from .domain import Domain, box, load_gmsh, rectangle
from .fabric_field import FabricField
from .solver import NonlinearSolver, SolveError
from .steady import SolverOptions, SteadyFlow, SteadyResult

__all__ = [
    "Domain",
    "rectangle",
    "box",
    "load_gmsh",
    "Velocity",
    "Traction",
    "NormalStress",
    "FreeSlip",
    "FabricField",
    "NonlinearSolver",
    "SolveError",
    "SolverOptions",
    "SteadyFlow",
    "SteadyResult",
]

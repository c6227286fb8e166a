"""Steady plane shear of a layer (2-D) or box (3-D) under a confining normal stress.

The flow v = γ̇ y e1 between walls at y = 0 and y = H: the bottom wall is
at rest (v = 0), the top wall moves at v1 = γ̇ H (v3 = 0 in 3-D) with its
normal velocity free and the confining normal stress e2·T e2 = -P_wall; the
x-faces are periodic or carry the exact velocity, the z-faces (3-D) are
free-slip. This is homogeneous simple shear: the fabric is uniform, equal to
the 0-D steady fabric, and the stress equals the 0-D model's (the FE solution
must reproduce both to solver tolerance). It is the FE half of the 3-D
calibration scene and the plane-Couette verification case.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from mpi4py import MPI

from ..fem import FreeSlip, NormalStress, SolverOptions, SteadyFlow, Velocity, box, rectangle
from ..fem.domain import BoxCell, Domain, RectangleCell
from ..material import Material
from ..options import check_choice
from ..shape import GrainShape
from ..stress import StressLaw
from ..validate import positive_fields, positive_int

__all__ = ["ShearedLayer", "build_sheared_layer", "LayerCell"]

LayerCell = Literal["simplex", "tensor"]
"""Cells of :class:`ShearedLayer`: triangles/tetrahedra, or quadrilaterals/hexahedra."""


@dataclass(frozen=True)
class ShearedLayer:
    """The sheared layer's geometry and loading.

    Attributes:
        dim: 2 (rectangle) or 3 (box).
        gamma_dot: shear rate γ̇ = ∂v1/∂y (1/s), nonzero.
        P_wall: confining normal stress on the walls (Pa), > 0.
        height: H, the wall separation (m).
        length: extent in x (and z in 3-D) (m).
        n: cells across the height (and per unit length along x, z).
        cell: "simplex" or "tensor" (quadrilaterals / hexahedra).
        periodic: the x-faces periodic (True) or carrying the exact velocity.
    """

    dim: int = 3
    gamma_dot: float = 1.0
    P_wall: float = 1.0
    height: float = 1.0
    length: float = 1.0
    n: int = 4
    cell: LayerCell = "simplex"
    periodic: bool = False

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"ShearedLayer: dim = {self.dim!r}; use 2 or 3")
        if not np.isfinite(self.gamma_dot) or self.gamma_dot == 0:
            raise ValueError(f"ShearedLayer: gamma_dot = {self.gamma_dot!r} must be a nonzero rate")
        positive_fields(self, ("P_wall", "height", "length"))
        positive_int("ShearedLayer", "n", self.n)
        check_choice("ShearedLayer", "cell", self.cell, LayerCell)


def build_sheared_layer(
    config: ShearedLayer,
    law: StressLaw | Material,
    shape: GrainShape | None = None,
    options: SolverOptions | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    domain: Domain | None = None,
) -> SteadyFlow:
    """The steady problem of the sheared layer (call ``.solve()`` on it); ``domain`` replaces the mesh."""
    H, Lx, g, n = config.height, config.length, config.gamma_dot, config.n
    nx = max(1, round(n * Lx / H))
    if domain is None and config.dim == 2:
        cell2: RectangleCell = "triangle" if config.cell == "simplex" else "quadrilateral"
        domain = rectangle(comm, Lx, H, nx, n, cell=cell2)
    elif domain is None:
        cell3: BoxCell = "tetrahedron" if config.cell == "simplex" else "hexahedron"
        domain = box(comm, (Lx, H, Lx), (nx, n, nx), cell=cell3)
    d = config.dim
    wall_components = (0,) if d == 2 else (0, 2)
    top = (g * H, 0.0) if d == 2 else (g * H, 0.0, 0.0)
    bottom = (0.0,) * d

    def exact(x: np.ndarray) -> np.ndarray:
        v = np.zeros((d, x.shape[1]))
        v[0] = g * x[1]
        return v

    # the bottom wall holds all components (no rigid motion normal to the walls,
    # which periodic sides would otherwise leave free); the top wall moves
    # tangentially and carries the confining stress, its normal velocity free
    conditions = [
        Velocity("bottom", bottom),
        Velocity("top", top, wall_components),
        NormalStress("top", config.P_wall),
    ]
    if not config.periodic:
        conditions += [Velocity("left", exact), Velocity("right", exact)]
    if d == 3:
        conditions += [FreeSlip("back", 2), FreeSlip("front", 2)]
    periodic = ("right", "left", (-Lx,) + (0.0,) * (d - 1)) if config.periodic else None
    problem = SteadyFlow(domain, law, conditions, shape=shape, options=options, periodic=periodic)
    problem.set_initial(velocity=exact, pressure=config.P_wall)
    return problem

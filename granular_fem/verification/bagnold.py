"""Bagnold flow down an incline: the analytic profile and the FE problem that must reproduce it.

Isotropic μ(I) (Jop et al. 2006), slope θ, layer depth h, no-slip base,
traction-free surface; x runs down the slope, y normal to it. With solid
fraction 1, p = ρ g cos θ (h - y), I_θ = I_0 (tan θ - μ_s)/(μ_2 - tan θ) and

    u(y) = (2/3) (I_θ/d) sqrt(g cos θ) [h^{3/2} - (h - y)^{3/2}]

(reference/README.md; Basilisk's bagnold_periodic.c check values). The
lateral sides carry the exact traction (t = ±(-p, τ_xy), τ_xy = tan θ p), so
the 1-D solution is the exact solution of the 2-D problem on a strip.

The profile is mesh-free; :func:`bagnold_flow` and :func:`solve_bagnold` import
dolfinx when called.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from ..fem import SteadyFlow, SteadyResult

__all__ = [
    "THETA",
    "D_G",
    "G",
    "H",
    "MU_S",
    "MU_2",
    "I_0",
    "I_THETA",
    "u_exact",
    "bagnold_flow",
    "solve_bagnold",
]

THETA, D_G, G, H = 0.43, 0.04, 1.0, 1.0
"""Slope θ (rad), grain size d (m), gravity g (m/s²), layer depth h (m)."""
MU_S, MU_2, I_0 = 0.38, 0.64, 0.3
"""Jop's μ(I) of glass beads (Jop et al. 2006)."""
I_THETA = I_0 * (math.tan(THETA) - MU_S) / (MU_2 - math.tan(THETA))
"""The uniform inertial number of the layer, I_θ = I_0 (tan θ - μ_s)/(μ_2 - tan θ)."""


def u_exact(y: ArrayLike) -> np.ndarray:
    """The analytic downslope velocity u(y) (module docstring), for y in [0, h]."""
    # depth clipped at 0: interpolation points of the top facet may lie 1e-16 above y = H
    # (dolfinx 0.9's mesh coordinates), where (h - y)^1.5 would be NaN
    depth = np.maximum(H - np.asarray(y, dtype=float), 0.0)
    return 2.0 / 3.0 * I_THETA / D_G * math.sqrt(G * math.cos(THETA)) * (H**1.5 - depth**1.5)


def bagnold_flow(
    ny: int,
    degree: int = 2,
    delta: float = 1e-4,
    initial_velocity: bool = True,
    comm: Any = None,
    **options: Any,
) -> SteadyFlow:
    """The steady FE problem of Bagnold flow on the strip [0, 0.25] x [0, h], initial state set.

    Args:
        ny: cells across the depth (2 along the strip).
        degree: velocity degree k (Taylor-Hood Pk/Pk-1).
        delta: δ of the regularised law.
        initial_velocity: start from half the exact profile (else from rest); the
            pressure starts at half the hydrostatic surface-to-base mean, ρ g cos θ h/2.
        comm: the MPI communicator (default COMM_WORLD).
        **options: further :class:`~granular_fem.fem.SolverOptions` fields.

    Returns:
        The :class:`~granular_fem.fem.SteadyFlow`, not yet solved.
    """
    import ufl
    from mpi4py import MPI

    from ..fem import SolverOptions, SteadyFlow, Traction, Velocity, rectangle
    from ..friction import JopFriction
    from ..stress import StressLaw

    comm = comm or MPI.COMM_WORLD
    dom = rectangle(comm, 0.25, H, 2, ny)
    law = StressLaw.isotropic(JopFriction(MU_S, MU_2, I_0), d_g=D_G, rho_s=1.0, delta=delta)
    pg = G * math.cos(THETA)

    def t_right(x: Any) -> Any:
        p = pg * (H - x[1])
        return ufl.as_vector([-p, math.tan(THETA) * p])

    def t_left(x: Any) -> Any:
        p = pg * (H - x[1])
        return ufl.as_vector([p, -math.tan(THETA) * p])

    problem = SteadyFlow(
        dom,
        law,
        [Velocity("bottom", (0.0, 0.0)), Traction("right", t_right), Traction("left", t_left)],
        body_force=(G * math.sin(THETA), -G * math.cos(THETA)),
        density=1.0,
        options=SolverOptions(degree=degree, p_min=1e-8, **options),
    )
    problem.set_initial(
        velocity=(lambda x: np.vstack([u_exact(x[1]) * 0.5, 0 * x[0]])) if initial_velocity else None,
        pressure=0.5 * pg,
    )
    return problem


def solve_bagnold(
    ny: int, comm: Any = None, delta: float = 1e-4, initial_velocity: bool = True
) -> tuple[float, float, SteadyResult]:
    """Solve :func:`bagnold_flow` (P2/P1) and compare with the analytic profile.

    Returns:
        (relative L2 velocity error, surface velocity (the largest of the ranks' means over
        their top nodes), the SteadyResult).
    """
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from .. import _compat as C

    comm = comm or MPI.COMM_WORLD
    problem = bagnold_flow(ny, delta=delta, initial_velocity=initial_velocity, comm=comm)
    dom = problem.domain
    pg = G * math.cos(THETA)
    res = problem.solve()
    x = ufl.SpatialCoordinate(dom.mesh)
    ue = 2.0 / 3.0 * I_THETA / D_G * math.sqrt(pg) * (H**1.5 - (H - x[1]) ** 1.5)
    err = fem.assemble_scalar(C.form((res.velocity[0] - ue) ** 2 * ufl.dx + res.velocity[1] ** 2 * ufl.dx))
    nrm = fem.assemble_scalar(C.form(ue**2 * ufl.dx))
    err, nrm = (comm.allreduce(v, op=MPI.SUM) for v in (err, nrm))
    # surface velocity: the mean over the top nodes
    X = res.velocity.function_space.tabulate_dof_coordinates()
    top = np.isclose(X[:, 1], H)
    u_top = res.velocity.x.array.reshape(-1, 2)[top, 0]
    u_top = comm.allreduce(float(u_top.mean()) if u_top.size else -np.inf, op=MPI.MAX)
    return math.sqrt(err / nrm), u_top, res

"""The anisotropic inclined layer (Bagnold flow of elongated grains): 1-D reference and FE problem.

2-D thesis law (3.12) with r_g = 0.5: φ_thesis = 4.01 (φ = 4.01/sqrt(2)), η = ν = -0.26,
'unit' weight, Jop friction (the isotropic Bagnold test's μ_s, μ_2, I_0), slope 45°, depth h,
no-slip base, free surface; x down the slope, y normal to it.

1-D reference. In plane shear v = (u(y), 0) the direction of L is the same at every depth,
so the steady fabric is uniform, A = A_ss(simple shear) = [[a, b], [b, 1 - a]]. In 2-D
N A + A N - (N:A) 1 = N for N = (e1 e2 + e2 e1)/sqrt(2), so (c = sqrt(2), w = 1)

    τ12 = p μ φ (1 + η + sqrt(2) ν b),    τ11 = -τ22 = sqrt(2) p μ φ ν (a - 1/2) = s p.

Balance: T12 = ρ g sin θ (h - y), -T22 = p (1 + s) = ρ g cos θ (h - y), s = sqrt(2) μ φ ν (a - 1/2).
The ratio T12/(-T22) = tan θ fixes μ (uniform, hence I uniform):

    μ = tan θ / (φ (1 + η + sqrt(2) ν b) - sqrt(2) φ ν (a - 1/2) tan θ),

and with γ̇ = u' = I sqrt(p/ρ_s)/d_g, p = ρ g cos θ (h - y)/(1 + s):

    u(y) = (2/3) (I/d_g) sqrt(g cos θ/(1 + s)) [h^{3/2} - (h - y)^{3/2}],
    T11 = -ρ g cos θ (h - y) (1 - s)/(1 + s),  T22 = -ρ g cos θ (h - y).

The lateral sides carry this exact traction, so the 1-D solution solves the 2-D problem
(docs/validation.md, "The anisotropic inclined layer on general meshes").

The reference is mesh-free; :func:`build_layer` and :func:`layer_errors` import dolfinx
when called. Shared by tests/test_steady_fabric_layer.py and benchmarks/layer_ladder.py.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from ..fem import SteadyFlow
    from ..fem.domain import Diagonal
    from ..material import Material

LayerCell = Literal["triangle", "quadrilateral", "unstructured"]
"""Structured triangles or quadrilaterals, or gmsh's unstructured triangles."""

__all__ = [
    "THETA",
    "D_G",
    "G",
    "H",
    "WIDTH",
    "MU_S",
    "MU_2",
    "I_0",
    "R_G",
    "PHI_THESIS",
    "ETA",
    "A_SS",
    "MU",
    "S",
    "I_REF",
    "layer_material",
    "layer_reference",
    "u_exact",
    "build_layer",
    "layer_errors",
]

THETA, D_G, G, H, WIDTH = math.pi / 4, 0.04, 1.0, 1.0, 0.25
"""Slope θ (rad), grain size d_g, gravity g, depth h, width of the strip."""
MU_S, MU_2, I_0 = 0.38, 0.64, 0.3
"""Jop's μ(I) (the isotropic Bagnold test's)."""
R_G, PHI_THESIS, ETA = 0.5, 4.01, -0.26
"""Aspect ratio, the thesis's φ and η = ν (2-D law 3.12, 'unit' weight)."""


def layer_material(delta: float = 1e-4) -> Material:
    """The layer's material: the 2-D thesis law with Jop friction and Nadler's fabric for R_G."""
    from ..friction import JopFriction
    from ..material import Material
    from ..shape import GrainShape
    from ..stress import StressLaw, phi_from_thesis

    law = StressLaw.thesis_2d(
        JopFriction(MU_S, MU_2, I_0), phi_from_thesis(PHI_THESIS), ETA, d_g=D_G, rho_s=1.0, delta=delta
    )
    return Material.of_shape(law, GrainShape(R_G))


def layer_reference() -> tuple[np.ndarray, float, float, float]:
    """(A_ss, μ, s, I) of the 1-D solution (module docstring)."""
    from ..stress import phi_from_thesis

    phi = phi_from_thesis(PHI_THESIS)
    fabric = layer_material().fabric
    if fabric is None:  # Material.of_shape always has one
        raise RuntimeError("layer_material(): the material has no fabric model")
    A = np.asarray(fabric.steady(np.array([[0.0, 1.0], [0.0, 0.0]])))
    a, b, t = A[0, 0], A[0, 1], math.tan(THETA)
    mu = t / (phi * (1 + ETA + math.sqrt(2) * ETA * b) - math.sqrt(2) * phi * ETA * (a - 0.5) * t)
    s = math.sqrt(2) * mu * phi * ETA * (a - 0.5)
    return A, float(mu), float(s), float(I_0 * (mu - MU_S) / (MU_2 - mu))


A_SS, MU, S, I_REF = layer_reference()
"""The uniform steady fabric, friction, stress-difference ratio s and inertial number of the layer."""
U_SCALE = 2.0 / 3.0 * I_REF / D_G * math.sqrt(G * math.cos(THETA) / (1 + S))


def u_exact(y: ArrayLike) -> np.ndarray:
    """The 1-D downslope velocity u(y) (module docstring), for y in [0, h]."""
    # depth clipped at 0: interpolation points of the top facet may lie 1e-16 above y = H
    depth = np.maximum(H - np.asarray(y, dtype=float), 0.0)
    return U_SCALE * (H**1.5 - depth**1.5)


def _layer_model(h: float) -> None:
    """Gmsh builder: the layer [0, WIDTH] x [0, H], Frontal-Delaunay triangles of size h."""
    import gmsh

    from ..fem.meshes import mesh_options

    gmsh.model.add("layer")
    mesh_options(h, order=1)
    surface = gmsh.model.occ.addRectangle(0.0, 0.0, 0.0, WIDTH, H)
    gmsh.model.occ.synchronize()
    names = {
        "bottom": (0.5 * WIDTH, 0.0),
        "right": (WIDTH, 0.5 * H),
        "top": (0.5 * WIDTH, H),
        "left": (0.0, 0.5 * H),
    }
    for _, curve in gmsh.model.getEntities(1):
        cx, cy, _ = gmsh.model.occ.getCenterOfMass(1, curve)
        tag = 1 + next(i for i, c in enumerate(names.values()) if np.allclose((cx, cy), c))
        gmsh.model.addPhysicalGroup(1, [curve], tag)
        gmsh.model.setPhysicalName(1, tag, list(names)[tag - 1])
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.setPhysicalName(2, 1, "granular")
    gmsh.model.mesh.generate(2)


def build_layer(
    ny: int,
    cell: LayerCell = "triangle",
    diagonal: Diagonal = "crossed",
    fabric_solver: str = "pseudo_time",
    comm: Any = None,
) -> SteadyFlow:
    """The steady FE layer on ny cells across the depth, started from the exact state.

    Args:
        ny: cells across the depth (structured: ny // 4 along the strip, at least 2;
            cell 'unstructured': gmsh Frontal-Delaunay triangles of size h/ny).
        cell: 'triangle', 'quadrilateral' or 'unstructured'.
        diagonal: the structured triangles' diagonals ('crossed', 'right', 'left').
        fabric_solver: SolverOptions.fabric_solver ('pseudo_time' or 'local').
        comm: the MPI communicator (default COMM_WORLD).

    Returns:
        The :class:`~granular_fem.fem.SteadyFlow`, exact traction on the sides, not yet solved.
    """
    import ufl
    from mpi4py import MPI

    from ..fem import SolverOptions, SteadyFlow, Traction, Velocity, rectangle
    from ..fem.steady import PseudoTime

    comm = comm or MPI.COMM_WORLD
    if cell == "unstructured":
        from ..fem.meshes import gmsh_domain

        dom = gmsh_domain(_layer_model, comm, gdim=2, h=H / ny)
    else:
        dom = rectangle(comm, WIDTH, H, max(2, ny // 4), ny, cell=cell, diagonal=diagonal)
    Pg, f = G * math.cos(THETA), (1 - S) / (1 + S)

    def t_right(x: Any) -> Any:
        return ufl.as_vector([-f * Pg * (H - x[1]), math.tan(THETA) * Pg * (H - x[1])])

    def t_left(x: Any) -> Any:
        return ufl.as_vector([f * Pg * (H - x[1]), -math.tan(THETA) * Pg * (H - x[1])])

    problem = SteadyFlow(
        dom,
        layer_material(),
        [Velocity("bottom", (0.0, 0.0)), Traction("right", t_right), Traction("left", t_left)],
        body_force=(G * math.sin(THETA), -G * math.cos(THETA)),
        density=1.0,
        options=SolverOptions(p_min=1e-8, fabric_solver=fabric_solver),  # type: ignore[arg-type]
        pseudo_time=PseudoTime(inflow_fabric=A_SS),
    )
    problem.set_initial(
        velocity=lambda x: np.vstack([u_exact(x[1]), 0 * x[0]]),
        pressure=lambda x: Pg * (H - x[1]) / (1 + S),
        fabric=A_SS,
    )
    return problem


def layer_errors(problem: SteadyFlow, res: Any) -> dict[str, float]:
    """Relative L2 errors of v and of (T11, T22), the L2 error of A, and of the surface velocity."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from .. import _compat as C

    comm = problem.domain.comm
    x = ufl.SpatialCoordinate(problem.domain.mesh)
    ue = U_SCALE * (H**1.5 - (H - x[1]) ** 1.5)
    Pn = G * math.cos(THETA) * (H - x[1])
    T11e, T22e = -Pn * (1 - S) / (1 + S), -Pn
    T = problem.stress
    Ae = ufl.as_matrix(A_SS.tolist())
    parts = [
        (res.velocity[0] - ue) ** 2 + res.velocity[1] ** 2,
        ue**2,
        (T[0, 0] - T11e) ** 2 + (T[1, 1] - T22e) ** 2,
        T11e**2 + T22e**2,
        ufl.inner(res.fabric - Ae, res.fabric - Ae),
    ]
    vals = [comm.allreduce(fem.assemble_scalar(C.form(e * ufl.dx)), op=MPI.SUM) for e in parts]
    X = res.velocity.function_space.tabulate_dof_coordinates()
    top = np.isclose(X[:, 1], H)
    u_top = res.velocity.x.array.reshape(-1, 2)[top, 0]
    u_top = comm.allreduce(float(u_top.mean()) if u_top.size else -np.inf, op=MPI.MAX)
    return {
        "velocity": math.sqrt(vals[0] / vals[1]),
        "stress": math.sqrt(vals[2] / vals[3]),
        "fabric": math.sqrt(vals[4]),
        "surface": abs(u_top / u_exact(H)[()] - 1),
    }

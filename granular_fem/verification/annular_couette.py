"""Annular Couette flow without gravity: a semi-analytic steady solution and its FE problem.

The cell: grains between an inner wall (r = R_i) turning at speed U and an
outer wall (r = R_o) at rest, confined by the normal stress P; isotropic
μ(I) (power law), no gravity, the δ-regularised law of ``MODEL.md``.

Semi-analytic solution. Steady, axisymmetric, v = v_θ(r) e_θ (so div v = 0
and v · grad = 0). In the polar basis grad v has only L_θr = v_θ' and
L_rθ = -v_θ/r, so D has only D_rθ = s/2 with s = r ω', ω = v_θ/r:
|D|² = s²/2, γ̇ = sqrt(s² + 2δ²), and the law τ = c p μ(I) D/|D|_δ (c = √2)
gives

    τ_rθ = μ(I) p s/γ̇,   τ_rr = τ_θθ = 0,   I = γ̇ d_g sqrt(ρ_s/p).

So T_rr = T_θθ = -p here (the radial normal stress is the pressure because
τ_rr = 0; for the anisotropic law it is not). Momentum (SteadyFlow is
quasi-static: no ρ (v·grad)v, which would add -ρ v_θ²/r to the radial balance):

* θ:  (1/r²) d(r² T_rθ)/dr = 0, so T_rθ = -M/(2π r²), M the torque per unit
  depth that the inner wall exerts on the grains;
* r:  dT_rr/dr + (T_rr - T_θθ)/r = 0, so p is uniform, p = P (the outer
  wall's confining stress).

With x(r) = |T_rθ|/P = M/(2π P r²) falling as 1/r², the shear rate is the
inverse of the law, s(r) = g(x(r)) with g⁻¹(s) = μ(I(γ̇(s))) s/γ̇(s) strictly
increasing; ω(r) = ∫_r^{R_o} g(x(r'))/r' dr' (outer wall at rest), and M is
the root of R_i ω(R_i) = U (shooting: a scalar root, the integral by
composite Gauss-Legendre). The shear band ends near r_c = R_i sqrt(x(R_i)/μ_s),
where τ/p falls to μ_s; beyond it the regularised law creeps (s ~ δ) instead
of being rigid. The solution includes δ exactly, so the FE solution converges
to it, not to the δ → 0 limit.

Boundary conditions. Both walls with prescribed velocity would leave the
pressure level free (any uniform p, with its own torque, solves the problem:
the Jacobian is singular), and a rotated-frame condition (v_θ = 0 with a free
normal velocity) on the curved outer wall is not available. So the inner wall
carries its velocity U e_θ and the outer wall the traction of the solution,
T n = -P e_r + T_rθ(R_o) e_θ, i.e. the confining stress and the torque that
holds it at rest. This boundary-value problem has the semi-analytic solution
as its unique solution.

Why the power law: at the band's end μ_1 I^α with α = 0.4 makes
s ∝ (r_c - r)^{1/α} = (r_c - r)^{5/2}, so v_θ is smooth enough (H^{4-ε}) that
P2 reaches its O(h³) L2 rate. Jop's law makes s ∝ (r_c - r) there, a kink in
ω' that limits the rate to about 2.5 (and needs δ-continuation).

The reference is mesh-free (NumPy and SciPy); :func:`annulus_flow` imports
dolfinx and gmsh when called.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from ..fem import SteadyFlow
    from ..stress import StressLaw

__all__ = [
    "R_I",
    "R_O",
    "U",
    "P",
    "D_G",
    "RHO_S",
    "DELTA",
    "MU_S",
    "MU_1",
    "ALPHA",
    "MESH_SIZES",
    "make_law",
    "AnnularCouette",
    "annulus_flow",
]

R_I, R_O = 1.0, 1.6
"""Wall radii (m)."""
U = 1.0
"""Inner wall speed (m/s)."""
P = 1.0
"""Confining normal stress on the outer wall (Pa)."""
D_G, RHO_S, DELTA = 0.04, 1.0, 1e-3
"""Grain size (m), grain density (kg/m³), δ of the regularised law (1/s)."""
MU_S, MU_1, ALPHA = 0.4, 0.5, 0.4
"""Power-law μ(I) = μ_s + μ_1 I^α."""
MESH_SIZES = (0.12, 0.085, 0.06, 0.0425)
"""Mesh sizes of the convergence study (ratio sqrt(2))."""


def make_law() -> StressLaw:
    """The cell's isotropic δ-regularised power-law μ(I) law."""
    from ..friction import PowerLawFriction
    from ..stress import StressLaw

    return StressLaw.isotropic(PowerLawFriction(MU_S, MU_1, ALPHA), d_g=D_G, rho_s=RHO_S, delta=DELTA)


class AnnularCouette:
    """Semi-analytic steady annular Couette flow of the δ-regularised isotropic μ(I) law.

    Args:
        law: an isotropic StressLaw.
        R_i, R_o: wall radii; U: inner wall speed; P: the uniform pressure.
        panels: Gauss-Legendre panels (8 points each) across the gap.
    """

    def __init__(
        self, law: StressLaw, R_i: float, R_o: float, U: float, P: float, panels: int = 1000
    ) -> None:
        from scipy.interpolate import CubicHermiteSpline
        from scipy.optimize import brentq

        self.law, self.R_i, self.R_o, self.U, self.P = law, R_i, R_o, U, P
        self.k_I = law.d_g * math.sqrt(law.rho_s / P)  # I = k_I γ̇
        xg, wg = np.polynomial.legendre.leggauss(8)
        edges = np.linspace(R_i, R_o, panels + 1)
        a, b = edges[:-1, None], edges[1:, None]
        r_q = (0.5 * (a + b) + 0.5 * (b - a) * xg).ravel()
        w_q = (0.5 * (b - a) * wg).ravel()

        def omega_inner(tau_i: float) -> float:  # ω(R_i) for the wall shear stress tau_i = |T_rθ(R_i)|
            return float(np.sum(self.rate(tau_i * (R_i / r_q) ** 2 / P) / r_q * w_q))

        # τ/p < sup μ: the power law is unbounded, so a bracket of 10 suffices
        self.tau_i = brentq(lambda t: R_i * omega_inner(t) - U, 1e-9 * P, 10.0 * P, xtol=1e-15, rtol=1e-15)
        self.torque = 2.0 * math.pi * R_i**2 * self.tau_i
        self.r_c = R_i * math.sqrt(self.tau_i / (law.friction.mu_s * P))
        f_q = self.rate(self.x(r_q)) / r_q
        panel = (f_q * w_q).reshape(panels, -1).sum(axis=1)
        omega = np.concatenate([np.cumsum(panel[::-1])[::-1], [0.0]])
        self._omega = CubicHermiteSpline(edges, omega, -self.rate(self.x(edges)) / edges)

    def ratio(self, s: np.ndarray) -> np.ndarray:
        """τ_rθ/p = μ(I) s/γ̇ for the shear rate s = r ω' (the law in this flow)."""
        gamma_dot = np.sqrt(s * s + 2.0 * self.law.delta**2)
        return self.law.friction.mu(self.k_I * gamma_dot) * s / gamma_dot

    def rate(self, x: ArrayLike) -> np.ndarray:
        """The shear rate s >= 0 with ratio(s) = x (bisection in log s, vectorised)."""
        x = np.asarray(x, dtype=float)
        lo = np.full(x.shape, math.log(self.law.delta * 1e-14))
        hi = np.full(x.shape, math.log(1e8))
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            above = self.ratio(np.exp(mid)) > x
            hi, lo = np.where(above, mid, hi), np.where(above, lo, mid)
        return np.exp(0.5 * (lo + hi))

    def x(self, r: ArrayLike) -> np.ndarray:
        """|T_rθ|/p at radius r."""
        return self.tau_i * (self.R_i / np.asarray(r)) ** 2 / self.P

    def v(self, r: ArrayLike) -> np.ndarray:
        """v_θ(r)."""
        r = np.asarray(r, dtype=float)
        return r * self._omega(r)

    def velocity(self, x: np.ndarray) -> np.ndarray:
        """The Cartesian velocity at points x, shape (d, n) (r clipped to the gap)."""
        r = np.hypot(x[0], x[1])
        vt = self.v(np.clip(r, self.R_i, self.R_o))
        return np.vstack([-vt * x[1] / r, vt * x[0] / r])


def annulus_flow(
    reference: AnnularCouette, h: float, degree: int = 2, order: int = 2, comm: Any = None
) -> SteadyFlow:
    """The steady FE problem of the cell on the gmsh annulus of size h, started from half the reference.

    The inner wall carries U e_θ, the outer wall the confining stress P and the
    reference's torque T_rθ(R_o) e_θ (module docstring), with the constants of
    this module.

    Args:
        reference: the semi-analytic solution (its wall shear stress sets the outer torque).
        h: mesh size (m).
        degree: velocity degree k (Taylor-Hood Pk/Pk-1).
        order: geometry order of the mesh (2: curved walls).
        comm: the MPI communicator (default COMM_WORLD).

    Returns:
        The :class:`~granular_fem.fem.SteadyFlow`, not yet solved.
    """
    import ufl
    from mpi4py import MPI

    from ..fem import NormalStress, SolverOptions, SteadyFlow, Traction, Velocity
    from ..fem.meshes import annulus

    comm = comm or MPI.COMM_WORLD
    domain = annulus(comm, R_i=R_I, R_o=R_O, h=h, order=order)
    tau_i = reference.tau_i

    def inner_wall(x: np.ndarray) -> np.ndarray:
        return np.vstack([-U * x[1] / R_I, U * x[0] / R_I])

    def outer_shear(x: Any) -> Any:  # T_rθ(R_o) e_θ, the torque that holds the outer wall at rest
        r2 = x[0] ** 2 + x[1] ** 2
        return -tau_i * R_I**2 / r2 * ufl.as_vector([-x[1], x[0]]) / ufl.sqrt(r2)

    problem = SteadyFlow(
        domain,
        make_law(),
        [Velocity("inner", inner_wall), NormalStress("outer", P), Traction("outer", outer_shear)],
        options=SolverOptions(degree=degree, p_min=1e-8),
    )
    problem.set_initial(velocity=lambda x: 0.5 * reference.velocity(x), pressure=P)
    return problem

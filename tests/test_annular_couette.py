"""Annular Couette flow without gravity: the FE solution against a semi-analytic one.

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
as its unique solution; the FE velocity of the outer wall is an output and
must vanish (the torque-speed relation), and the torque on the inner wall
equals M by discrete angular-momentum balance (checked, a consistency check).

Why the power law: at the band's end μ_1 I^α with α = 0.4 makes
s ∝ (r_c - r)^{1/α} = (r_c - r)^{5/2}, so v_θ is smooth enough (H^{4-ε}) that
P2 reaches its O(h³) L2 rate. Jop's law makes s ∝ (r_c - r) there, a kink in
ω' that limits the rate to about 2.5 (and needs δ-continuation). The walls are
curved: with second-order gmsh geometry (P2 cells, mid-nodes on the circles)
the geometric error is O(h³) and the rate is 3; with straight edges it is
O(h²) and limits the rate to 2 (both are measured).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")

R_I, R_O = 1.0, 1.6  # wall radii (m)
U = 1.0  # inner wall speed (m/s)
P = 1.0  # confining normal stress on the outer wall (Pa)
D_G, RHO_S, DELTA = 0.04, 1.0, 1e-3
MU_S, MU_1, ALPHA = 0.4, 0.5, 0.4
MESH_SIZES = (0.12, 0.085, 0.06, 0.0425)  # ratio sqrt(2)


def make_law():
    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw

    return StressLaw.isotropic(PowerLawFriction(MU_S, MU_1, ALPHA), d_g=D_G, rho_s=RHO_S, delta=DELTA)


class AnnularCouette:
    """Semi-analytic steady annular Couette flow of the δ-regularised isotropic μ(I) law.

    Args:
        law: an isotropic StressLaw.
        R_i, R_o: wall radii; U: inner wall speed; P: the uniform pressure.
        panels: Gauss-Legendre panels (8 points each) across the gap.
    """

    def __init__(self, law, R_i, R_o, U, P, panels=1000):
        from scipy.interpolate import CubicHermiteSpline
        from scipy.optimize import brentq

        self.law, self.R_i, self.R_o, self.U, self.P = law, R_i, R_o, U, P
        self.k_I = law.d_g * math.sqrt(law.rho_s / P)  # I = k_I γ̇
        xg, wg = np.polynomial.legendre.leggauss(8)
        edges = np.linspace(R_i, R_o, panels + 1)
        a, b = edges[:-1, None], edges[1:, None]
        r_q = (0.5 * (a + b) + 0.5 * (b - a) * xg).ravel()
        w_q = (0.5 * (b - a) * wg).ravel()

        def omega_inner(tau_i):  # ω(R_i) for the wall shear stress tau_i = |T_rθ(R_i)|
            return float(np.sum(self.rate(tau_i * (R_i / r_q) ** 2 / P) / r_q * w_q))

        # τ/p < sup μ: the power law is unbounded, so a bracket of 10 suffices
        self.tau_i = brentq(lambda t: R_i * omega_inner(t) - U, 1e-9 * P, 10.0 * P, xtol=1e-15, rtol=1e-15)
        self.torque = 2.0 * math.pi * R_i**2 * self.tau_i
        self.r_c = R_i * math.sqrt(self.tau_i / (law.friction.mu_s * P))
        f_q = self.rate(self.x(r_q)) / r_q
        panel = (f_q * w_q).reshape(panels, -1).sum(axis=1)
        omega = np.concatenate([np.cumsum(panel[::-1])[::-1], [0.0]])
        self._omega = CubicHermiteSpline(edges, omega, -self.rate(self.x(edges)) / edges)

    def ratio(self, s):
        """τ_rθ/p = μ(I) s/γ̇ for the shear rate s = r ω' (the law in this flow)."""
        gamma_dot = np.sqrt(s * s + 2.0 * self.law.delta**2)
        return self.law.friction.mu(self.k_I * gamma_dot) * s / gamma_dot

    def rate(self, x):
        """The shear rate s >= 0 with ratio(s) = x (bisection in log s, vectorised)."""
        x = np.asarray(x, dtype=float)
        lo = np.full(x.shape, math.log(self.law.delta * 1e-14))
        hi = np.full(x.shape, math.log(1e8))
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            above = self.ratio(np.exp(mid)) > x
            hi, lo = np.where(above, mid, hi), np.where(above, lo, mid)
        return np.exp(0.5 * (lo + hi))

    def x(self, r):
        """|T_rθ|/p at radius r."""
        return self.tau_i * (self.R_i / np.asarray(r)) ** 2 / self.P

    def v(self, r):
        """v_θ(r)."""
        r = np.asarray(r, dtype=float)
        return r * self._omega(r)

    def velocity(self, x):
        """The Cartesian velocity at points x, shape (d, n) (r clipped to the gap)."""
        r = np.hypot(x[0], x[1])
        vt = self.v(np.clip(r, self.R_i, self.R_o))
        return np.vstack([-vt * x[1] / r, vt * x[0] / r])


@pytest.fixture(scope="module")
def reference():
    return AnnularCouette(make_law(), R_I, R_O, U, P)


def test_semi_analytic_solution(reference):
    """The reference satisfies its ODE, its wall values, and the library's law in this flow."""
    from scipy.integrate import quad

    from granular_fem.stress import stress_over_pressure

    ref = reference
    assert ref.v(R_I) == pytest.approx(U, rel=1e-12)
    assert abs(ref.v(R_O)) < 1e-14
    assert R_I < ref.r_c < R_O  # the band ends inside the gap
    assert ref.ratio(ref.rate(MU_S)) == pytest.approx(MU_S, rel=1e-12)
    # ω(r) = ∫_r^{R_o} s/r' dr' by adaptive quadrature, against the panels and the spline
    for r in (1.05, 0.5 * (R_I + ref.r_c), ref.r_c + 0.05):
        integral = quad(lambda q: ref.rate(ref.x(q)) / q, r, R_O, limit=400, epsabs=1e-14, epsrel=1e-13)[0]
        assert ref.v(r) == pytest.approx(r * integral, rel=1e-9, abs=1e-14)
    # outside the band the flow creeps at a rate of order δ, not rigidly
    s_out = ref.rate(ref.x(R_O))
    assert 0.1 * DELTA < s_out < 10 * DELTA
    # the library's law in this flow: T_rr = T_θθ = -p, T_rθ = -μ(I) p s/γ̇ (any angle θ)
    law = make_law()
    for r, theta in ((1.1, 0.3), (ref.r_c + 0.1, 2.0)):
        s = ref.rate(ref.x(r))
        v_t = ref.v(r)
        L_polar = np.array([[0.0, -v_t / r], [v_t / r - s, 0.0]])  # rows (r, θ); s = -r ω' > 0
        Q = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        T = stress_over_pressure(law, Q @ L_polar @ Q.T, None, P) * P
        T_polar = Q.T @ T @ Q
        assert T_polar[0, 0] == pytest.approx(-P, rel=1e-12)
        assert T_polar[1, 1] == pytest.approx(-P, rel=1e-12)
        assert T_polar[0, 1] == pytest.approx(-ref.x(r) * P, rel=1e-9)


def solve_annulus(reference, h, order=2, comm=None):
    """The FE solution on the gmsh annulus of size h; its errors and wall diagnostics."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem import NormalStress, SolverOptions, SteadyFlow, Traction, Velocity
    from granular_fem.fem.meshes import annulus

    comm = comm or MPI.COMM_WORLD
    ref = reference
    domain = annulus(comm, R_i=R_I, R_o=R_O, h=h, order=order)
    tau_i = ref.tau_i

    def inner_wall(x):
        return np.vstack([-U * x[1] / R_I, U * x[0] / R_I])

    def outer_shear(x):  # T_rθ(R_o) e_θ, the torque that holds the outer wall at rest
        r2 = x[0] ** 2 + x[1] ** 2
        return -tau_i * R_I**2 / r2 * ufl.as_vector([-x[1], x[0]]) / ufl.sqrt(r2)

    problem = SteadyFlow(
        domain,
        make_law(),
        [Velocity("inner", inner_wall), NormalStress("outer", P), Traction("outer", outer_shear)],
        options=SolverOptions(p_min=1e-8),
    )
    problem.set_initial(velocity=lambda x: 0.5 * ref.velocity(x), pressure=P)
    result = problem.solve()
    msh = domain.mesh

    def total(value):
        return comm.allreduce(float(value), op=MPI.SUM)

    # L2 errors with the exact solution evaluated at the quadrature points (degree 8)
    X, weights = C.quadrature_points(msh, 8)
    cells = np.arange(msh.topology.index_map(2).size_local, dtype=np.int32)
    n_q = len(weights)

    def at_points(expr, size):
        values = C.eval_expression(C.expression(expr, X, msh), msh, cells)
        return values.reshape(len(cells), n_q, size) if size > 1 else values.reshape(len(cells), n_q)

    x_q = at_points(ufl.SpatialCoordinate(msh), 2)
    v_q = at_points(result.velocity, 2)
    p_q = at_points(result.pressure, 1)
    T_q = at_points(problem.stress, 4).reshape(len(cells), n_q, 2, 2)
    w = at_points(abs(ufl.JacobianDeterminant(msh)), 1) * weights
    v_e = ref.velocity(x_q.reshape(-1, 2).T).T.reshape(len(cells), n_q, 2)
    e_r = x_q / np.linalg.norm(x_q, axis=-1, keepdims=True)
    T_rr = np.einsum("cqi,cqij,cqj->cq", e_r, T_q, e_r)
    out = {
        "v": math.sqrt(
            total(np.sum(w * np.sum((v_q - v_e) ** 2, -1))) / total(np.sum(w * np.sum(v_e**2, -1)))
        ),
        "p": math.sqrt(total(np.sum(w * (p_q - P) ** 2)) / total(np.sum(w * P**2))),
        "T_rr": math.sqrt(total(np.sum(w * (T_rr + P) ** 2)) / total(np.sum(w * P**2))),
        "v_norm": math.sqrt(total(np.sum(w * np.sum(v_q**2, -1)))),
        "cells": total(len(cells)),
        "newton": result.newton_iterations,
    }
    # the outer wall's mean angular velocity (exact: 0) against the inner wall's, U/R_i
    x = ufl.SpatialCoordinate(msh)
    v = result.velocity
    spin = total(fem.assemble_scalar(C.form((x[0] * v[1] - x[1] * v[0]) * domain.ds("outer"))))
    out["outer_spin"] = spin / (2 * math.pi * R_O**3) / (U / R_I)
    # torque on the grains from the inner wall, by the discrete reaction (test field W = φ(r) e_θ r)
    W = fem.Function(v.function_space)
    W.interpolate(lambda x: np.vstack([-x[1], x[0]]) * (R_O - np.hypot(x[0], x[1])) / (R_O - R_I))
    out["torque"] = total(fem.assemble_scalar(C.form(ufl.inner(problem.stress, ufl.grad(W)) * problem.dx)))
    return out


def observed_rate(hs, errors):
    """The least-squares slope of log(error) against log(h)."""
    return float(np.polyfit(np.log(hs), np.log(errors), 1)[0])


@pytest.mark.mpi
def test_annular_couette_converges_at_third_order(reference):
    runs = [solve_annulus(reference, h) for h in MESH_SIZES]
    ev = [r["v"] for r in runs]
    ep = [r["p"] for r in runs]
    rate_v, rate_p = observed_rate(MESH_SIZES, ev), observed_rate(MESH_SIZES, ep)
    report = {"h": MESH_SIZES, "e_v": ev, "e_p": ep, "rate_v": rate_v, "rate_p": rate_p}
    # P2 velocity on P2 geometry, smooth solution: O(h³) in L2 (measured 3.0); 2.6 leaves
    # room for the unstructured meshes' scatter while excluding the O(h²) of straight walls
    assert rate_v > 2.6, report
    # P1 pressure: O(h²) at least (measured 2.7)
    assert rate_p > 1.8, report
    assert ev[-1] < 1e-3 and ep[-1] < 2e-3, report
    finest = runs[-1]
    # T_rr = -p = -P: τ_rr = 0 in this flow
    assert finest["T_rr"] < 2e-3, report
    # the outer wall, driven by the torque of the exact solution, stays at rest
    spins = [abs(r["outer_spin"]) for r in runs]
    assert spins[-1] < 1e-4 and spins[-1] < spins[0], spins
    # angular-momentum balance of the discrete solution: the inner wall's torque is M
    assert finest["torque"] == pytest.approx(reference.torque, rel=1e-8)


def test_straight_walls_limit_the_rate_to_two(reference):
    """With first-order (straight-edged) geometry the O(h²) boundary error dominates."""
    hs = MESH_SIZES[1:]
    ev = [solve_annulus(reference, h, order=1)["v"] for h in hs]
    rate = observed_rate(hs, ev)
    assert 1.6 < rate < 2.4, (ev, rate)


@pytest.mark.mpi
def test_annular_couette_same_on_one_and_two_ranks(reference):
    """The solution on the communicator (1 or 2 ranks) equals the one-rank solution."""
    from mpi4py import MPI

    h = MESH_SIZES[1]
    world = solve_annulus(reference, h, comm=MPI.COMM_WORLD)
    alone = solve_annulus(reference, h, comm=MPI.COMM_SELF)
    assert world["cells"] == alone["cells"]
    # to the solver's tolerance (measured: 1e-13 relative, the same Newton iterations)
    for key in ("v_norm", "v", "p", "T_rr", "torque"):
        assert world[key] == pytest.approx(alone[key], rel=1e-9), (key, world[key], alone[key])
    assert world["outer_spin"] == pytest.approx(alone["outer_spin"], rel=1e-7, abs=1e-14)

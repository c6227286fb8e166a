"""Annular Couette flow without gravity: the FE solution against a semi-analytic one.

The reference and the FE problem are :mod:`granular_fem.verification.annular_couette`
(its docstring derives the solution): grains between an inner wall turning at
speed U and an outer wall at rest, confined by the normal stress P; isotropic
power-law μ(I), no gravity, the δ-regularised law. The inner wall carries its
velocity, the outer wall the traction of the solution (the confining stress and
the torque that holds it at rest). The FE velocity of the outer wall is an
output and must vanish (the torque-speed relation), and the torque on the inner
wall equals M by discrete angular-momentum balance (checked, a consistency check).

The walls are curved: with second-order gmsh geometry (P2 cells, mid-nodes on
the circles) the geometric error is O(h³) and the rate is 3; with straight
edges it is O(h²) and limits the rate to 2 (both are measured).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granular_fem.verification.annular_couette import (
    DELTA,
    MESH_SIZES,
    MU_S,
    R_I,
    R_O,
    AnnularCouette,
    P,
    U,
    annulus_flow,
    make_law,
)

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")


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

    comm = comm or MPI.COMM_WORLD
    problem = annulus_flow(reference, h, order=order, comm=comm)
    domain = problem.domain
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
    v_e = reference.velocity(x_q.reshape(-1, 2).T).T.reshape(len(cells), n_q, 2)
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

"""Bagnold flow down an incline: the FE velocity against the analytic profile.

Isotropic μ(I) (Jop et al. 2006), slope θ, layer depth h, no-slip base,
traction-free surface; x runs down the slope, y normal to it. With solid
fraction 1, p = ρ g cos θ (h - y), I_θ = I_0 (tan θ - μ_s)/(μ_2 - tan θ) and

    u(y) = (2/3) (I_θ/d) sqrt(g cos θ) [h^{3/2} - (h - y)^{3/2}]

(reference/README.md; Basilisk's bagnold_periodic.c check values). The
lateral sides carry the exact traction (t = ±(-p, τ_xy), τ_xy = tan θ p), so
the 1-D solution is the exact solution of the 2-D problem. The solution has
a (h - y)^{3/2} singularity at the surface, so P2 converges in L2 at a rate
limited by that regularity; the observed rate is asserted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

THETA, D_G, G, H = 0.43, 0.04, 1.0, 1.0
MU_S, MU_2, I_0 = 0.38, 0.64, 0.3
I_THETA = I_0 * (math.tan(THETA) - MU_S) / (MU_2 - math.tan(THETA))


def u_exact(y):
    # depth clipped at 0: interpolation points of the top facet may lie 1e-16 above y = H
    # (dolfinx 0.9's mesh coordinates), where (h - y)^1.5 would be NaN
    depth = np.maximum(H - np.asarray(y, dtype=float), 0.0)
    return 2.0 / 3.0 * I_THETA / D_G * math.sqrt(G * math.cos(THETA)) * (H**1.5 - depth**1.5)


def solve_bagnold(ny: int, comm=None, delta: float = 1e-4, initial_velocity: bool = True):
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem import SolverOptions, SteadyFlow, Traction, Velocity, rectangle
    from granular_fem.friction import JopFriction
    from granular_fem.stress import StressLaw

    comm = comm or MPI.COMM_WORLD
    dom = rectangle(comm, 0.25, H, 2, ny)
    law = StressLaw.isotropic(JopFriction(MU_S, MU_2, I_0), d_g=D_G, rho_s=1.0, delta=delta)
    pg = G * math.cos(THETA)

    def t_right(x):
        p = pg * (H - x[1])
        return ufl.as_vector([-p, math.tan(THETA) * p])

    def t_left(x):
        p = pg * (H - x[1])
        return ufl.as_vector([p, -math.tan(THETA) * p])

    problem = SteadyFlow(
        dom,
        law,
        [Velocity("bottom", (0.0, 0.0)), Traction("right", t_right), Traction("left", t_left)],
        body_force=(G * math.sin(THETA), -G * math.cos(THETA)),
        density=1.0,
        options=SolverOptions(p_min=1e-8),
    )
    problem.set_initial(
        velocity=(lambda x: np.vstack([u_exact(x[1]) * 0.5, 0 * x[0]])) if initial_velocity else None,
        pressure=0.5 * pg,
    )
    res = problem.solve()
    x = ufl.SpatialCoordinate(dom.mesh)
    ue = 2.0 / 3.0 * I_THETA / D_G * math.sqrt(pg) * (H**1.5 - (H - x[1]) ** 1.5)
    err = fem.assemble_scalar(C.form((res.velocity[0] - ue) ** 2 * ufl.dx + res.velocity[1] ** 2 * ufl.dx))
    nrm = fem.assemble_scalar(C.form(ue**2 * ufl.dx))
    err, nrm = (comm.allreduce(v, op=MPI.SUM) for v in (err, nrm))
    # surface velocity: max over the top nodes
    V = res.velocity.function_space
    X = V.tabulate_dof_coordinates()
    top = np.isclose(X[:, 1], H)
    u_top = res.velocity.x.array.reshape(-1, 2)[top, 0]
    u_top = comm.allreduce(float(u_top.mean()) if u_top.size else -np.inf, op=MPI.MAX)
    return math.sqrt(err / nrm), u_top, res


def test_bagnold_check_values():
    assert I_THETA == pytest.approx(0.13004, abs=5e-6)
    assert u_exact(H) == pytest.approx(2.06631, abs=5e-6)


@pytest.mark.mpi
def test_bagnold_profile_and_surface_velocity():
    rel, u_top, res = solve_bagnold(16)
    assert rel < 2e-3
    assert u_top == pytest.approx(2.06631, rel=2e-3)


def test_bagnold_converges_in_h():
    errors = [solve_bagnold(ny)[0] for ny in (4, 8, 16, 32)]
    rates = np.diff(-np.log(errors)) / np.log(2.0)
    # the (h - y)^{3/2} surface singularity limits P2 (best case 3) to about 2
    assert np.all(rates[1:] > 1.7), (errors, rates)


def test_delta_continuation_rescues_a_failed_direct_solve():
    """From rest at δ = 1e-8 Newton fails; continuation from 1e4 δ reaches the same profile."""
    rel, u_top, res = solve_bagnold(16, delta=1e-8, initial_velocity=False)
    assert len(res.delta_path) > 2 and res.delta_path[0] > res.delta_path[-1] == 1e-8
    assert all(a > b for a, b in zip(res.delta_path, res.delta_path[1:], strict=False))
    assert rel < 2e-3

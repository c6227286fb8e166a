"""Plane Couette without gravity, anisotropic law, 2-D and 3-D.

τ/p is uniform, so I and the fabric are uniform: the FE fabric must equal
the 0-D steady fabric (the core's direct solve) and the FE stress the 0-D
stress, to solver tolerance, with the pressure set by the confining wall
stress (T22 = -P_wall). μ(I) is rate dependent (power law), which makes the
steady problem well-posed (with constant μ the plane-shear profile is not
unique and the Jacobian singular). Same answer on 1 and 2 ranks.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.fem, pytest.mark.mpi]

pytest.importorskip("dolfinx")

P_WALL = 0.1


def zero_d_reference(law, shape, d, gamma_dot=1.0):
    from scipy.optimize import brentq

    from granular_fem.fabric import steady_fabric
    from granular_fem.stress import stress_over_pressure

    L = np.zeros((d, d))
    L[0, 1] = gamma_dot
    A = steady_fabric(L, shape.lam, shape.psi)
    p = brentq(lambda p: -stress_over_pressure(law, L, A, p)[1, 1] * p - P_WALL, 1e-4, 10.0, xtol=1e-15)
    return A, p * stress_over_pressure(law, L, A, p)


def laws(d):
    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw, phi_from_thesis

    friction = PowerLawFriction(0.4, 0.5, 0.4)
    if d == 2:
        return [
            StressLaw.thesis_2d(friction, phi_from_thesis(4.01), -0.26, nu_weight=w, d_g=0.01)
            for w in ("unit", "rate")
        ]
    return [StressLaw.thesis_3d(friction, 1.3, -0.3, d_g=0.01)]


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("fabric_degree, periodic", [(0, False), (1, False), (1, True)])
def test_couette_equals_zero_d(d, fabric_degree, periodic):
    from granular_fem.fem import SolverOptions
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape

    shape = GrainShape(0.5)
    cfg = ShearedLayer(dim=d, gamma_dot=1.0, P_wall=P_WALL, n=2 if d == 3 else 4, periodic=periodic)
    for law in laws(d):
        problem = build_sheared_layer(cfg, law, shape, SolverOptions(fabric_degree=fabric_degree))
        if periodic:  # start away from the answer: the periodic problem must find it
            problem.set_initial(velocity=lambda x: np.vstack([x[1] ** 2] + [0 * x[0]] * (d - 1)))
        result = problem.solve()
        A0, T0 = zero_d_reference(law, shape, d)
        A = problem.fabric.values()
        assert np.abs(A - A0).max() < 1e-10
        T = problem.mean_stress()
        assert np.abs(T - T0).max() < 1e-10 * P_WALL * 100
        # the fabric is not isotropic, and the stress is anisotropic where the law says
        assert A0[0, 0] > 0.6
        if d == 3:
            assert T[0, 0] == pytest.approx(T[1, 1], abs=1e-12)  # N1 = 0 (MODEL.md section 7)
        assert result.fabric_iterations >= 1


def test_couette_isotropic_needs_no_fabric():
    from granular_fem.fem import SolverOptions
    from granular_fem.friction import PowerLawFriction
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.stress import StressLaw

    law = StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.01)
    problem = build_sheared_layer(ShearedLayer(dim=2, P_wall=P_WALL, n=4), law, None, SolverOptions())
    result = problem.solve()
    assert problem.fabric is None and result.fabric is None
    T = problem.mean_stress()
    I = 1.0 * 0.01 / np.sqrt(P_WALL / 1.0)
    assert T[0, 1] == pytest.approx((0.4 + 0.5 * I**0.4) * P_WALL, rel=1e-9)
    assert T[1, 1] == pytest.approx(-P_WALL, rel=1e-12)


def test_tension_is_rejected():
    """A pulling 'confining' traction gives p < 0: the solve must say so, not return it."""
    from mpi4py import MPI

    from granular_fem.fem import SolveError, SolverOptions, Traction, Velocity, rectangle
    from granular_fem.fem.steady import SteadyFlow
    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw

    dom = rectangle(MPI.COMM_WORLD, 1.0, 1.0, 2, 2)
    law = StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.01)
    exact = lambda x: np.vstack([x[1], 0 * x[0]])  # noqa: E731
    problem = SteadyFlow(
        dom,
        law,
        [
            Velocity("bottom", (0.0, 0.0)),
            Velocity("left", exact),
            Velocity("right", exact),
            Velocity("top", (1.0,), (0,)),
            Traction("top", (0.0, +0.1)),
        ],
        options=SolverOptions(),
    )
    problem.set_initial(velocity=exact, pressure=0.1)
    with pytest.raises(SolveError, match="tension"):
        problem.solve()

"""Verification of the 0-D homogeneous model (granular_fem.homogeneous)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from granular_fem.fabric import fabric_rhs, steady_fabric
from granular_fem.friction import ConstantFriction, JopFriction
from granular_fem.homogeneous import (
    CustomFlow,
    HomogeneousConfig,
    PlanarExtension,
    RigidRotation,
    ShearReversal,
    SimpleShear,
    confining_pressure,
    run_homogeneous,
)
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, cauchy_stress, phi_from_thesis

MU = ConstantFriction(0.4)
THESIS_2D = {
    w: StressLaw.thesis_2d(MU, phi=phi_from_thesis(4.01), eta=-0.26, nu_weight=w) for w in ("unit", "rate")
}
R05 = GrainShape(0.5)


SHEAR = SimpleShear(1.0)


def run(law=THESIS_2D["unit"], shape=R05, flow=SHEAR, t_end=8.0, dt=0.01, **kw):
    if "pressure" not in kw and "wall_pressure" not in kw:
        kw["pressure"] = 1.0
    return run_homogeneous(
        HomogeneousConfig(law=law, fabric=shape.fabric_model(), flow=flow, t_end=t_end, dt=dt, **kw)
    )


@pytest.mark.parametrize("method", ["exp", "rk4"])
def test_shear_is_rate_independent_in_strain(method):
    """Doubling γ̇ halves the time to a given strain and leaves A(strain) unchanged."""
    slow = run(flow=SimpleShear(1.0), t_end=6.0, dt=0.02, method=method)
    fast = run(flow=SimpleShear(2.0), t_end=3.0, dt=0.01, method=method)
    np.testing.assert_allclose(fast.strain, slow.strain, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(fast.t, 0.5 * slow.t, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(fast.A, slow.A, atol=1e-14)
    # with a rate-independent μ and the "unit" weight the stress is rate-independent too
    np.testing.assert_allclose(fast.T, slow.T, atol=1e-12)


def test_strain_and_steady_state_of_simple_shear_match_the_direct_solve():
    res = run(t_end=80.0, dt=0.5)  # exp is exact for constant L: large steps
    np.testing.assert_allclose(res.strain[-1], 80.0, rtol=1e-14)
    Ass = steady_fabric(SimpleShear(1.0).L(0.0), R05.lam, R05.psi)
    np.testing.assert_allclose(res.A[-1], Ass, atol=1e-10)
    np.testing.assert_allclose(res.T[-1], cauchy_stress(res.config.law, res.L[-1], Ass, 1.0), atol=1e-10)


def test_fabric_approach_to_steady_state_matches_reference_strains():
    """``reference/README.md``: 95 % of the A11 change after a strain of ~2.5 (r_g = 0.5), ~2.2 (0.2)."""
    for r_g, expected in ((0.5, 2.5), (0.2, 2.2)):
        res = run(shape=GrainShape(r_g), t_end=10.0, dt=0.01)
        a11 = res.A[:, 0, 0]
        frac = (a11 - 0.5) / (a11[-1] - 0.5)
        assert abs(res.strain[np.argmax(frac >= 0.95)] - expected) < 0.1


@pytest.mark.parametrize("w", ["unit", "rate"])
def test_thesis_law_shear_stress_softens_then_hardens_for_rg05(w):
    """MODEL.md 7: T12 falls during the first ~0.9 strain units while grains align, then rises."""
    res = run(law=THESIS_2D[w], wall_pressure=0.1, pressure=None, t_end=8.0, dt=0.005)
    ratio = res.T[:, 0, 1] / -res.T[:, 1, 1]
    k = int(np.argmin(ratio))
    assert 0.7 < res.strain[k] < 1.1
    assert ratio[0] - ratio[k] > 0.02 and ratio[-1] - ratio[k] > 0.05


def test_shear_reversal_reorients_the_fabric_to_the_mirrored_steady_state():
    """After a reversal at steady state the fabric first moves straight towards isotropy.

    RHS(A_ss; -L) = -2ψ|D|(A_ss - 1/d) (the spin and tumbling terms change sign,
    the diffusion does not), so the order parameter a1 - a2 falls, A12 changes
    sign and the fabric ends at the mirror image of the old steady state. With
    the quadratic closure it does NOT pass through an isotropic state: for
    r_g = 0.5, A11 - A22 only falls from 0.649 to 0.406 (at strain ≈ 1.45), a
    prediction checked here against the thesis's component equations (3.35-3.37
    with ∂v1/∂x2 < 0) integrated by DOP853.
    """
    Ass = steady_fabric(SimpleShear(1.0).L(0.0), R05.lam, R05.psi)
    res = run(flow=ShearReversal(1.0, reversal_strain=1.0), A0=Ass, t_end=36.0, dt=0.02)
    before = np.searchsorted(res.t, 1.0)
    assert res.t[before] == 1.0  # a step boundary sits on the reversal
    np.testing.assert_allclose(res.A[before], Ass, atol=1e-14)
    after = res.t >= 1.0
    A = res.A[after]
    gamma = res.strain[after] - 1.0
    rhs0 = fabric_rhs(Ass, -SimpleShear(1.0).L(0.0), R05.lam, R05.psi)
    np.testing.assert_allclose(rhs0, -2 * R05.psi * math.sqrt(0.5) * (Ass - 0.5 * np.eye(2)), atol=1e-14)
    np.testing.assert_allclose((A[1] - A[0]) / 0.02, rhs0, rtol=0.05)
    ev = np.linalg.eigvalsh(A)
    order = ev[:, 1] - ev[:, 0]
    k = int(np.argmin(order))
    assert 1.0 < gamma[k] < 1.5 and order[0] - order[k] > 0.25  # partial disordering
    assert A[:, 0, 1].min() < 0.0 < A[0, 0, 1]  # the principal axis turns through the flow direction
    diff = A[:, 0, 0] - A[:, 1, 1]
    assert abs(diff.min() - 0.4061) < 2e-3 and abs(gamma[np.argmin(diff)] - 1.45) < 0.05

    def thesis_reversed(t, y):  # eqs. 3.35-3.37 with ∂v1/∂x2 = -1 (|D| unchanged)
        a11, a12, a22 = y
        lam, psi, r2 = R05.lam, R05.psi, math.sqrt(2.0)
        return [
            -(a12 + lam * a12 - 2 * lam * a12 * a11) - psi / r2 * a11 + psi / (2 * r2),
            -((a22 - a11) / 2 + lam / 2 * (a11 + a22) - 2 * lam * a12**2) - psi * a12 / r2,
            -(-a12 + lam * a12 - 2 * lam * a12 * a22) - psi / r2 * a22 + psi / (2 * r2),
        ]

    sol = solve_ivp(
        thesis_reversed,
        (0.0, 3.0),
        [A[0, 0, 0], A[0, 0, 1], A[0, 1, 1]],
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=gamma[gamma <= 3.0],
    )
    np.testing.assert_allclose(sol.y[1], A[gamma <= 3.0, 0, 1], atol=1e-10)
    np.testing.assert_allclose(sol.y[0] - sol.y[2], diff[gamma <= 3.0], atol=1e-10)
    P = np.diag([1.0, -1.0])
    np.testing.assert_allclose(res.A[-1], P @ Ass @ P, atol=1e-6)
    assert res.T[-1, 0, 1] < 0.0 < res.T[before - 1, 0, 1]


def test_spheres_carry_no_fabric_and_give_T12_equal_mu_p():
    law = StressLaw.isotropic(MU)
    res = run(law=law, shape=GrainShape(0.0), pressure=2.5, t_end=2.0, dt=0.1)
    assert not res.fabric_carried
    assert np.array_equal(res.A, np.broadcast_to(0.5 * np.eye(2), res.A.shape))
    np.testing.assert_allclose(res.T[:, 0, 1], 0.4 * 2.5, rtol=1e-11)
    np.testing.assert_allclose(res.T[:, 0, 0], -2.5, rtol=1e-15)
    np.testing.assert_allclose(res.T[:, 1, 1], -2.5, rtol=1e-15)
    # dissipation T:D = μ p γ̇ for simple shear
    np.testing.assert_allclose(res.dissipation, 0.4 * 2.5 * 1.0, rtol=1e-11)


@pytest.mark.parametrize("method", ["euler", "ssprk3", "rk4"])
def test_rg0_with_an_anisotropic_law_keeps_A_half_exactly(method):
    law = StressLaw.thesis_2d(MU, phi=1.3, eta=-0.2)
    res = run(
        law=law,
        shape=GrainShape(0.0),
        flow=ShearReversal(1.0, reversal_strain=1.0),
        t_end=3.0,
        dt=0.05,
        method=method,
    )
    assert res.fabric_carried
    assert np.array_equal(res.A, np.broadcast_to(0.5 * np.eye(2), res.A.shape))


@pytest.mark.parametrize(
    "law",
    [
        THESIS_2D["unit"],
        THESIS_2D["rate"],
        StressLaw.thesis_2d(JopFriction(0.4, 0.65, 0.3), phi=2.0, eta=-0.2),
    ],
)
def test_confining_stress_mode_gives_T22_minus_P_wall(law):
    res = run(
        law=law,
        wall_pressure=0.1,
        pressure=None,
        t_end=4.0,
        dt=0.01,
        flow=ShearReversal(1.0, reversal_strain=2.0),
    )
    np.testing.assert_allclose(res.T[:, 1, 1], -0.1, rtol=0, atol=1e-15)
    assert np.all(res.p > 0) and np.ptp(res.p) > 1e-3  # the pressure follows the fabric


def test_confining_stress_mode_in_3d_and_linear_for_constant_mu():
    law = StressLaw.thesis_3d(MU, phi=1.2, eta=-0.3)
    res = run(law=law, flow=SimpleShear(1.0, dim=3), wall_pressure=2.0, pressure=None, t_end=3.0, dt=0.02)
    np.testing.assert_allclose(res.T[:, 1, 1], -2.0, rtol=1e-15)
    # linear in P_wall for a rate-independent law
    p1 = confining_pressure(law, res.L, res.A, 1.0)
    np.testing.assert_allclose(2.0 * p1, res.p, rtol=1e-15)


def test_exponential_midpoint_is_second_order_for_a_smooth_L_of_t():
    """Rotating shear direction; reference: DOP853 at 1e-13 on the RHS with L(t)."""

    def L_of_t(t):
        c, s = math.cos(0.7 * t), math.sin(0.7 * t)
        Q = np.array([[c, -s], [s, c]])
        return Q @ np.array([[0.0, 1.0], [0.0, 0.0]]) @ Q.T * (1.0 + 0.5 * math.sin(t))

    flow = CustomFlow(L_of_t, dim=2)
    A0 = np.array([[0.5, 0.0], [0.0, 0.5]])
    sol = solve_ivp(
        lambda t, y: fabric_rhs(y.reshape(2, 2), L_of_t(t), R05.lam, R05.psi).ravel(),
        (0.0, 3.0),
        A0.ravel(),
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    )
    ref = sol.y[:, -1].reshape(2, 2)
    dts = np.array([0.2, 0.1, 0.05, 0.025])
    for method in ("exp", "rk4"):
        errs = [np.abs(run(flow=flow, t_end=3.0, dt=dt, method=method).A[-1] - ref).max() for dt in dts]
        slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
        assert abs(slope - 2.0) < 0.15, (method, slope, errs)


def test_piecewise_constant_flow_is_exact_with_exp():
    """Reversal at a step boundary: large steps give the same A as tiny ones."""
    coarse = run(flow=ShearReversal(1.0, reversal_time=2.0), t_end=4.0, dt=1.0)
    fine = run(flow=ShearReversal(1.0, reversal_time=2.0), t_end=4.0, dt=0.001)
    np.testing.assert_allclose(coarse.A[-1], fine.A[-1], atol=1e-13)


def test_planar_extension_and_rotation():
    ext = run(flow=PlanarExtension(1.0), t_end=20.0, dt=0.1)
    np.testing.assert_allclose(ext.A[-1], steady_fabric(np.diag([1.0, -1.0]), R05.lam, R05.psi), atol=1e-10)
    assert ext.A[-1, 0, 0] > 0.5
    A0 = np.array([[0.8, 0.1], [0.1, 0.2]])
    rot = run(flow=RigidRotation(0.5), t_end=math.pi, dt=0.01, A0=A0)  # a quarter turn, ω t = π/2
    th = 0.5 * math.pi
    Q = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    np.testing.assert_allclose(rot.A[-1], Q @ A0 @ Q.T, atol=1e-13)  # D = 0: A is carried by the spin
    np.testing.assert_allclose(rot.strain, 0.0)


def test_dissipation_equals_T_colon_D_for_isochoric_flow():
    res = run(t_end=3.0, dt=0.05)
    D = 0.5 * (res.L + np.swapaxes(res.L, 1, 2))
    np.testing.assert_allclose(res.dissipation, np.einsum("nij,nij->n", res.T, D), rtol=1e-6)


@pytest.mark.parametrize(
    "settings, match",
    [
        ({}, "exactly one of pressure"),
        ({"pressure": 1.0, "wall_pressure": 1.0}, "exactly one of pressure"),
        ({"pressure": 1.0, "dt": 0.0}, "dt"),
        ({"pressure": 1.0, "method": "rk45"}, "method"),
        ({"pressure": 1.0, "A0": np.eye(2)}, None),
    ],
    ids=["no-pressure", "two-pressures", "dt", "method", "A0-not-fabric"],
)
def test_config_validation(settings, match):
    valid = dict(law=THESIS_2D["unit"], fabric=R05.fabric_model(), flow=SimpleShear(), t_end=1.0, dt=0.1)
    with pytest.raises(ValueError, match=match):
        HomogeneousConfig(**{**valid, **settings})


def test_flow_validation():
    with pytest.raises(ValueError, match="exactly one of reversal_strain"):
        ShearReversal(1.0)
    with pytest.raises(ValueError, match="dim"):
        SimpleShear(1.0, dim=4)

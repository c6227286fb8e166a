"""Well-posedness: Barker's window, Barker–Gray, rate sensitivity, short waves, fabric softening."""

from __future__ import annotations

import math

import numpy as np
import pytest

from granular_fem.friction import BarkerGrayFriction, ConstantFriction, FrictionLaw, JopFriction
from granular_fem.kinematics import simple_shear_gradient
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, phi_from_thesis
from granular_fem.wellposed import (
    barker_coefficient,
    fabric_softening_modulus,
    is_well_posed,
    shear_rate_sensitivity,
    short_wave_stability,
    well_posed_intervals,
    well_posed_window,
)

# Jop et al.'s glass beads (Barker et al. 2015)
GLASS = JopFriction(math.tan(math.radians(20.9)), math.tan(math.radians(32.76)), 0.279)
BG = BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069)
# thesis 2-D values (Table 3.2) and the steady fabric of r_g = 0.5 (reference/README.md)
MU, ETA, PHI = 0.4, -0.26, phi_from_thesis(4.01)
A_STEADY = np.array([[0.8244, 0.1448], [0.1448, 0.1756]])
A12, A22 = 0.1448, 0.1756
DELTA = 1e-6


CONSTANT = ConstantFriction(MU)


def thesis_2d(weight, friction=CONSTANT):
    return StressLaw.thesis_2d(friction, PHI, ETA, nu_weight=weight, delta=DELTA)


# --- isotropic μ(I): Barker et al. 2015 -------------------------------------------------------


def test_barker_window_for_glass_beads():
    lo, hi = well_posed_window(GLASS)
    assert lo == pytest.approx(0.0194, abs=1e-4)
    assert hi == pytest.approx(0.852, abs=1e-3)

    def C_hand(I):  # independent: Jop's μ and μ' written out
        ms, m2, I0 = math.tan(math.radians(20.9)), math.tan(math.radians(32.76)), 0.279
        mu = ms + (m2 - ms) * I / (I0 + I)
        nu = I * (m2 - ms) * I0 / (I0 + I) ** 2 / mu
        return 4 * nu * nu - 4 * nu + mu * mu * (1 - nu / 2) ** 2

    assert abs(C_hand(lo)) < 1e-12 and abs(C_hand(hi)) < 1e-12
    assert C_hand(0.9 * lo) > 0 > C_hand(1.1 * lo) and C_hand(1.1 * hi) > 0 > C_hand(0.9 * hi)
    I = np.geomspace(1e-4, 10.0, 300)
    np.testing.assert_array_equal(is_well_posed(GLASS, I), (I > lo) & (I < hi))


def test_constant_friction_is_ill_posed_everywhere():
    law = ConstantFriction(0.4)
    np.testing.assert_allclose(barker_coefficient(law, [1e-3, 1.0]), 0.16)  # ν̂ = 0: C = μ²
    assert not is_well_posed(law, np.geomspace(1e-6, 1e2, 50)).any()
    with pytest.raises(ValueError, match="ill-posed"):
        well_posed_window(law)


def test_barker_gray_is_well_posed_at_small_I():
    intervals = well_posed_intervals(BG, I_min=1e-12, I_max=1e6)
    assert len(intervals) == 1
    lo, hi = intervals[0]
    assert lo == 1e-12 and hi > 10.0  # from the scan's floor up to a large bound
    # hand form of the lower branch: ν̂ = 1/(2ℓ), μ² = α/ℓ with ℓ = ln(A_-/I)
    I = np.geomspace(1e-12, 0.999 * BG.I_1N, 40)
    ell = np.log(BG.A_minus / I)
    C = 1 / ell**2 - 2 / ell + (1.9 / ell) * (1 - 1 / (4 * ell)) ** 2
    np.testing.assert_allclose(barker_coefficient(BG, I), C, rtol=1e-10)
    assert np.all(C < 0)


def test_unregularised_law_is_ill_posed_below_I1N():
    class Unregularised(FrictionLaw):  # the Barker-Gray upper branch for every I
        mu_s = 0.342

        def mu(self, I, xp=None):
            return (0.342 * 0.069 + 0.557 * I + 0.05 * I * I) / (0.069 + I)

        def dmu_dI(self, I, xp=None):
            return ((0.557 + 0.1 * I) * (0.069 + I) - (0.342 * 0.069 + 0.557 * I + 0.05 * I * I)) / (
                0.069 + I
            ) ** 2

    lo, _ = well_posed_window(Unregularised())
    assert lo == pytest.approx(BG.I_1N, rel=1e-9)


# --- the short-wave analysis reproduces Barker's criterion ------------------------------------


def test_short_wave_isotropic_constant_mu_matches_hand_dispersion():
    """Constant μ, 2-D: G/η_eff = sin²2θ - μ cos²2θ sin2θ/(1 - μ sin2θ) for k = (cos θ, sin θ)."""
    res = short_wave_stability(
        StressLaw.isotropic(ConstantFriction(MU), delta=1e-12), simple_shear_gradient(1.0, 2), None, 1.0
    )
    theta = np.arctan2(res.directions[:, 1], res.directions[:, 0])
    s, c = np.sin(2 * theta), np.cos(2 * theta)
    np.testing.assert_allclose(res.moduli, s * s - MU * c * c * s / (1 - MU * s), atol=1e-8)
    assert not res.well_posed and res.min_modulus < -0.04


@pytest.mark.parametrize("d", [2, 3])
def test_short_wave_reproduces_barker_for_jop(d):
    law = StressLaw.isotropic(GLASS, delta=1e-12)
    lo, hi = well_posed_window(GLASS)
    for I in (0.5 * lo, 0.97 * lo, 1.03 * lo, 0.1, 0.5, 0.97 * hi, 1.03 * hi, 3.0):
        res = short_wave_stability(
            law, simple_shear_gradient(I, d), None, 1.0, n_directions=720 if d == 2 else 1500
        )
        assert res.well_posed == (lo < I < hi), (I, res.reason)


def test_short_wave_lower_edge_equals_barker_edge():
    law = StressLaw.isotropic(GLASS, delta=1e-12)
    lo, _ = well_posed_window(GLASS)
    a, b = 0.5 * lo, 2.0 * lo  # ill-posed at a, well-posed at b

    def stable(I):
        return short_wave_stability(law, simple_shear_gradient(I, 2), None, 1.0, tol=0.0).well_posed

    assert not stable(a) and stable(b)
    for _ in range(14):
        m = math.sqrt(a * b)
        a, b = (a, m) if stable(m) else (m, b)
    assert math.sqrt(a * b) == pytest.approx(lo, rel=2e-3)


def test_thesis_2d_law_ill_posed_at_fixed_fabric_for_both_weights():
    """Finding: with constant μ (thesis 3.16) both weights are ill-posed, as isotropic constant μ is."""
    for weight in ("rate", "unit"):
        res = short_wave_stability(thesis_2d(weight), simple_shear_gradient(1.0, 2), A_STEADY, 1.0)
        assert not res.well_posed and res.min_modulus < -0.2, res.reason


# --- plane-shear rate sensitivity at fixed fabric (MODEL.md section 7) ------------------------


def dtau12_hand(weight, g, p=1.0, delta=DELTA):
    """∂τ12/∂γ̇ = c p μ φ [(1+η) dn/dγ̇ + ν A12 dw/dγ̇], n = γ̇/(2|D|_δ), at fixed A and p."""
    Dd = math.sqrt(g * g / 2 + delta * delta)
    dn = delta**2 / (2 * Dd**3)
    dw = 1 / math.sqrt(2) if weight == "rate" else delta**2 / (math.sqrt(2) * Dd**3)
    return math.sqrt(2) * PHI * p * MU * ((1 + ETA) * dn + ETA * A12 * dw)


@pytest.mark.parametrize("g", [1.0, 2.0])
def test_rate_weight_is_ill_posed_and_unit_is_not(g):
    rate = shear_rate_sensitivity(thesis_2d("rate"), A_STEADY, 1.0, g)
    unit = shear_rate_sensitivity(thesis_2d("unit"), A_STEADY, 1.0, g)
    assert rate.dtau12_dgamma_dot == pytest.approx(dtau12_hand("rate", g), rel=1e-6)
    assert rate.dtau12_dgamma_dot == pytest.approx(4.01 * MU * ETA * A12 / math.sqrt(2), rel=1e-6)  # -0.0427
    assert rate.dtau12_dgamma_dot < 0 and not rate.well_posed and "backward diffusion" in rate.reason
    assert unit.dtau12_dgamma_dot >= 0 and unit.well_posed
    assert abs(unit.relative) < 1e-8  # rate-independent while flowing


def test_rate_instability_appears_once_gamma_dot_exceeds_delta():
    law = thesis_2d("rate")
    for g in (1e-6, 1e-5, 1e-4, 1e-3, 1e-2):
        res = shear_rate_sensitivity(law, A_STEADY, 1.0, g)
        assert res.dtau12_dgamma_dot == pytest.approx(dtau12_hand("rate", g), rel=1e-5)
        assert res.well_posed == (g < 3.4e-4)  # hand: (1+η)δ²/(2|D|_δ³) = -ν A12/sqrt(2) at γ̇ ≈ 3.4e-4


def test_unit_weight_sensitivity_near_rest():
    law = thesis_2d("unit")
    for g in (1e-6, 1e-5, 1e-4):
        res = shear_rate_sensitivity(law, A_STEADY, 1.0, g)
        assert res.dtau12_dgamma_dot == pytest.approx(dtau12_hand("unit", g), rel=1e-5)
        assert res.dtau12_dgamma_dot > 0


def test_fixed_normal_stress_hand_formula():
    """At fixed -T22 = P: p = P/(1 - K ν w (A22 - 1/2)), K = c φ μ; τ12 = p K [(1+η)/sqrt(2) + ν w A12]."""
    P, K = 0.1, math.sqrt(2) * PHI * MU

    def tau12(g):
        w = g / math.sqrt(2)
        return P * K * ((1 + ETA) / math.sqrt(2) + ETA * w * A12) / (1 - K * ETA * w * (A22 - 0.5))

    g, h = 1.0, 1e-4
    res = shear_rate_sensitivity(thesis_2d("rate"), A_STEADY, P, g, hold="T22")
    assert res.p == pytest.approx(P / (1 - K * ETA * (g / math.sqrt(2)) * (A22 - 0.5)), rel=1e-9)
    assert res.tau12 == pytest.approx(tau12(g), rel=1e-9)
    assert res.dtau12_dgamma_dot == pytest.approx((tau12(g + h) - tau12(g - h)) / (2 * h), rel=1e-5)
    assert res.dtau12_dgamma_dot > 0  # the pressure feedback outweighs the ν-term for layered waves


def test_isotropic_jop_rate_sensitivity_is_nu_hat():
    law = StressLaw.isotropic(GLASS, delta=1e-12)
    res = shear_rate_sensitivity(law, None, 1.0, 0.1, d=3)
    assert res.relative == pytest.approx(float(GLASS.nu_hat(0.1)), rel=1e-6)


def test_sensitivity_validation():
    with pytest.raises(ValueError, match="hold"):
        shear_rate_sensitivity(thesis_2d("unit"), A_STEADY, hold="P")
    with pytest.raises(ValueError, match="gamma_dot"):
        shear_rate_sensitivity(thesis_2d("unit"), A_STEADY, gamma_dot=0.0)


# --- fabric softening along the homogeneous path ----------------------------------------------


def nadler_path(r_g, strain_max=6.0, dt=0.01):
    """A(γ) of 2-D simple shear from A = 1/2 (thesis 2.9, RK4, written out here)."""
    shape = GrainShape(r_g)
    L = simple_shear_gradient(1.0, 2)
    D, W = 0.5 * (L + L.T), 0.5 * (L - L.T)
    nD = math.sqrt(np.sum(D * D))

    def f(A):
        return (
            W @ A
            - A @ W
            + shape.lam * (D @ A + A @ D - 2 * np.sum(A * D) * A)
            - shape.psi * nD * (A - np.eye(2) / 2)
        )

    A, path = np.eye(2) / 2, [np.eye(2) / 2]
    for _ in range(int(round(strain_max / dt))):
        k1 = f(A)
        k2 = f(A + dt / 2 * k1)
        k3 = f(A + dt / 2 * k2)
        k4 = f(A + dt * k3)
        A = A + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        path.append(A)
    return dt * np.arange(len(path)), np.array(path)


STRAIN, PATH = nadler_path(0.5)


def test_fabric_softening_at_fixed_wall_pressure():
    """MODEL.md section 7: for r_g = 0.5, τ12 falls for the first ~0.9 strain units (channel, fixed -T22)."""
    res = fabric_softening_modulus(thesis_2d("unit"), STRAIN, PATH, 0.1, 1.0, hold="T22")
    assert res.softening and res.softening_range[0] == 0.0
    assert 0.8 < res.softening_range[1] < 0.95
    assert res.tau12[-1] > res.tau12.min()  # then it rises again
    assert not res.well_posed and res.growth_rate_bound == math.inf  # constant μ: rate-independent


def test_fabric_softening_at_fixed_pressure_follows_A12():
    """At fixed p, τ12 = K p[(1+η)/sqrt(2) + η A12] ("unit"): it falls exactly while A12 rises."""
    res = fabric_softening_modulus(thesis_2d("unit"), STRAIN, PATH, 1.0, 1.0)
    K = math.sqrt(2) * PHI * MU
    np.testing.assert_allclose(res.tau12, K * ((1 + ETA) / math.sqrt(2) + ETA * PATH[:, 0, 1]), rtol=1e-9)
    assert res.softening_range[1] == pytest.approx(STRAIN[np.argmax(PATH[:, 0, 1])], abs=0.02)


def test_rate_dependent_friction_bounds_the_softening_growth():
    res = fabric_softening_modulus(thesis_2d("unit", GLASS), STRAIN, PATH, 1.0, 1.0)
    assert res.softening and res.well_posed
    assert res.growth_rate_bound == pytest.approx(-res.min_modulus / res.dtau12_dgamma_dot_at_min)
    assert 0 < res.growth_rate_bound < 10


def test_spheres_do_not_soften():
    res = fabric_softening_modulus(StressLaw.isotropic(GLASS), STRAIN, PATH, 1.0, 1.0)
    assert not res.softening and res.well_posed and res.softening_range is None
    with pytest.raises(ValueError, match="increasing"):
        fabric_softening_modulus(StressLaw.isotropic(GLASS), STRAIN[::-1], PATH)

"""Friction laws μ(I): hand formulas, analytic derivatives, UFL = NumPy, Barker–Gray, validation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from granular_fem.backend import UFL
from granular_fem.friction import (
    FRICTION_LAWS,
    BarkerGrayFriction,
    ConstantFriction,
    JopFriction,
    PowerLawFriction,
    TrulssonFriction,
    bisect_log,
    friction_law,
    illposedness_coefficient,
)

LAWS = {
    "constant": ConstantFriction(0.4),
    "jop": JopFriction(0.38, 0.64, 0.3),
    "power_law": PowerLawFriction(0.1, 0.9, 0.4),
    "trulsson": TrulssonFriction(0.3, 0.45, 0.05, 0.8),
    "barker_gray": BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069),
}

# Barker & Gray (2017) values of the OpenFOAM-muI tutorial
BG = dict(mu_s=0.342, mu_2=0.557, mu_inf=0.05, alpha=1.9, I_0=0.069)


def random_I(n=40, seed=0):
    return 10.0 ** np.random.default_rng(seed).uniform(-5.0, 1.0, n)  # 1e-5 .. 10


# --- values against the thesis's own forms --------------------------------------------------


def test_jop_equals_thesis_form_1_3():
    law = LAWS["jop"]
    I = random_I()
    thesis = 0.38 + (0.64 - 0.38) / (0.3 / I + 1.0)  # thesis eq. 1.3 as printed
    np.testing.assert_allclose(law.mu(I), thesis, rtol=1e-14)
    assert law.mu(0.3) == pytest.approx(0.5 * (0.38 + 0.64), rel=1e-15)
    assert law.mu(0.0) == 0.38


def test_power_law_and_trulsson_hand_values():
    pl = LAWS["power_law"]
    assert pl.mu(1.0) == pytest.approx(1.0)
    assert pl.mu(0.0) == pytest.approx(0.1)
    assert pl.mu(0.01) == pytest.approx(0.1 + 0.9 * 0.01**0.4, rel=1e-14)
    tr = LAWS["trulsson"]
    I = random_I()
    np.testing.assert_allclose(tr.mu(I), 0.3 + 0.45 / (1.0 + (0.05 / I) ** 0.8), rtol=1e-13)  # thesis eq. 1.7
    assert tr.mu(0.05) == pytest.approx(0.3 + 0.45 / 2)
    assert tr.mu(0.0) == pytest.approx(0.3)


def test_constant_friction_broadcasts():
    law = LAWS["constant"]
    I = np.array([[0.0, 1.0], [2.0, 3.0]])
    np.testing.assert_array_equal(law.mu(I), np.full((2, 2), 0.4))
    np.testing.assert_array_equal(law.dmu_dI(I), np.zeros((2, 2)))
    assert law(0.7) == 0.4


@pytest.mark.parametrize("name", list(LAWS))
def test_call_is_mu(name):
    law = LAWS[name]
    I = random_I(seed=3)
    np.testing.assert_array_equal(law(I), law.mu(I))


@pytest.mark.parametrize("name", list(LAWS))
def test_derivative_matches_finite_differences(name):
    law = LAWS[name]
    I = random_I(seed=1)
    if name == "barker_gray":  # μ is only C0 at I_1^N: stay away from the kink
        I = I[np.abs(np.log(I / law.I_1N)) > 1e-3]
    h = 1e-4 * I  # truncation ~1e-8, round-off ~1e-12, relative
    fd = (law.mu(I + h) - law.mu(I - h)) / (2 * h)
    np.testing.assert_allclose(law.dmu_dI(I), fd, rtol=1e-6, atol=1e-12)


def test_nu_hat_is_I_dmu_over_mu():
    law = LAWS["jop"]
    I = random_I()
    np.testing.assert_allclose(law.nu_hat(I), I * 0.26 * 0.3 / (0.3 + I) ** 2 / law.mu(I), rtol=1e-13)


# --- Barker & Gray partial regularisation ----------------------------------------------------


def test_barker_gray_lower_root_tutorial_value():
    law = BarkerGrayFriction(**BG)
    assert law.I_1N == pytest.approx(0.00396, abs=5e-6)


def test_barker_gray_root_is_where_C_changes_sign():
    law = BarkerGrayFriction(**BG)

    def C_unregularised(I):  # independent: the rational law and its derivative, written out
        mu = (0.342 * 0.069 + 0.557 * I + 0.05 * I * I) / (0.069 + I)
        dmu = ((0.557 + 0.1 * I) * (0.069 + I) - (0.342 * 0.069 + 0.557 * I + 0.05 * I * I)) / (
            0.069 + I
        ) ** 2
        nu = I * dmu / mu
        return 4 * nu**2 - 4 * nu + mu**2 * (1 - nu / 2) ** 2

    I1 = law.I_1N
    assert abs(C_unregularised(I1)) < 1e-12
    assert C_unregularised(0.99 * I1) > 0 > C_unregularised(1.01 * I1)
    assert all(C_unregularised(x) > 0 for x in np.geomspace(1e-10, 0.99 * I1, 50))  # the LOWER root


def test_barker_gray_branches_and_continuity():
    law = BarkerGrayFriction(**BG)
    I1 = law.I_1N
    n1 = 0.342 * 0.069 + 0.557 * I1 + 0.05 * I1**2
    A_minus = I1 * math.exp(1.9 * (0.069 + I1) ** 2 / n1**2)
    assert law.A_minus == pytest.approx(A_minus, rel=1e-14)
    assert law.mu(I1 * (1 - 1e-12)) == pytest.approx(law.mu(I1), rel=1e-10)
    I = 1e-4
    assert law.mu(I) == pytest.approx(math.sqrt(1.9 / math.log(A_minus / I)), rel=1e-14)
    I = 0.2
    assert law.mu(I) == pytest.approx((0.342 * 0.069 + 0.557 * I + 0.05 * I * I) / (0.069 + I), rel=1e-14)
    assert law.mu(0.0) == 0.0  # the limit of the lower branch
    mu = law.mu(np.array([0.0, 1e-300, 1e-6, I1, 10.0]))
    assert np.all(np.isfinite(mu)) and np.all(np.diff(mu) > 0)


def test_barker_gray_without_window_is_rejected():
    # μ ≈ 2 everywhere: 4ν̂ - 4ν̂² ≤ 1 < μ²(1 - ν̂/2)² for every ν̂, so C > 0 for every I
    with pytest.raises(ValueError, match="ill-posed for every I"):
        BarkerGrayFriction(mu_s=2.0, mu_2=2.2, mu_inf=0.0, alpha=1.9, I_0=0.1)


def test_illposedness_coefficient_hand_values():
    assert illposedness_coefficient(0.4, 0.0) == pytest.approx(0.16)
    assert illposedness_coefficient(0.5, 0.5) == pytest.approx(1 - 2 + 0.25 * 0.5625)


# --- UFL and NumPy agree ---------------------------------------------------------------------


@pytest.mark.parametrize("name", list(LAWS))
def test_ufl_and_numpy_agree(name):
    ufl = pytest.importorskip("ufl")
    law = LAWS[name]
    I = random_I(12, seed=5)
    if name == "barker_gray":  # both branches
        I = np.concatenate([I, [0.5 * law.I_1N, 2.0 * law.I_1N]])
    for x in I:
        assert float(law.mu(ufl.as_ufl(float(x)), UFL)) == pytest.approx(float(law.mu(x)), rel=1e-13)
        assert float(law.dmu_dI(ufl.as_ufl(float(x)), UFL)) == pytest.approx(float(law.dmu_dI(x)), rel=1e-12)
    if name != "barker_gray":  # UFL forms are defined at I = 0 (no division by I)
        assert float(law.mu(ufl.as_ufl(0.0), UFL)) == pytest.approx(law.mu_s, abs=1e-15)


# --- validation and factory ------------------------------------------------------------------


@pytest.mark.parametrize(
    "cls, kwargs, bad",
    [
        (ConstantFriction, dict(mu_s=-0.1), "mu_s"),
        (JopFriction, dict(mu_s=0.4, mu_2=0.3, I_0=0.3), "mu_2"),
        (JopFriction, dict(mu_s=0.4, mu_2=0.6, I_0=0.0), "I_0"),
        (JopFriction, dict(mu_s=float("nan"), mu_2=0.6, I_0=0.3), "mu_s"),
        (JopFriction, dict(mu_s=0.4, mu_2=float("inf"), I_0=0.3), "mu_2"),
        (PowerLawFriction, dict(mu_s=0.4, mu_1=0.5, alpha=0.0), "alpha"),
        (PowerLawFriction, dict(mu_s=0.4, mu_1=-0.5, alpha=0.4), "mu_1"),
        (PowerLawFriction, dict(mu_s=0.4, mu_1="0.5", alpha=0.4), "mu_1"),
        (TrulssonFriction, dict(mu_s=0.3, c_mu=0.4, I_0=0.1, beta=-1.0), "beta"),
        (TrulssonFriction, dict(mu_s=0.3, c_mu=True, I_0=0.1, beta=1.0), "c_mu"),
        (BarkerGrayFriction, dict(BG, alpha=0.0), "alpha"),
        (BarkerGrayFriction, dict(BG, mu_inf=-1.0), "mu_inf"),
        (BarkerGrayFriction, dict(BG, I_0=float("nan")), "I_0"),
    ],
)
def test_validation_names_the_parameter(cls, kwargs, bad):
    with pytest.raises(ValueError, match=bad):
        cls(**kwargs)


def test_laws_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        LAWS["jop"].mu_s = 0.1


def test_factory_builds_each_law():
    assert friction_law("jop", mu_s=0.38, mu_2=0.64, I_0=0.3) == LAWS["jop"]
    assert friction_law("Barker-Gray", **BG) == LAWS["barker_gray"]
    assert isinstance(friction_law("power law", mu_s=0.1, mu_1=0.9, alpha=0.4), PowerLawFriction)
    assert set(FRICTION_LAWS) == set(LAWS)


def test_factory_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="valid names: constant, jop, power_law, trulsson, barker_gray"):
        friction_law("coulomb", mu_s=0.4)
    with pytest.raises(ValueError, match="unknown: mu2"):
        friction_law("jop", mu_s=0.4, mu2=0.6, I_0=0.3)
    with pytest.raises(ValueError, match="missing: I_0"):
        friction_law("jop", mu_s=0.4, mu_2=0.6)
    with pytest.raises(ValueError, match="I_1N"):  # derived, not a parameter
        friction_law("barker_gray", I_1N=0.1, **BG)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_bisect_log_finds_a_root_to_round_off(sign):
    root = bisect_log(lambda x: sign * (x * x - 2e-6), 1e-5, 1.0)
    assert root == pytest.approx(math.sqrt(2e-6), rel=1e-13)

"""The anisotropic stress law: Jop limit, thesis forms, objectivity, dissipation, UFL = NumPy."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from granular_fem.backend import UFL
from granular_fem.friction import BarkerGrayFriction, ConstantFriction, JopFriction, TrulssonFriction
from granular_fem.kinematics import simple_shear_gradient
from granular_fem.stress import (
    NonDissipativeWarning,
    StressLaw,
    cauchy_stress,
    deviatoric_stress,
    dissipation_density,
    inertial_number_of,
    phi_from_thesis,
    stress_over_pressure,
)

JOP = JopFriction(0.38, 0.64, 0.3)
PHI_T = 4.01  # thesis Table 3.2
A_STEADY = np.array(
    [[0.8244, 0.1448], [0.1448, 0.1756]]
)  # steady 2-D fabric, r_g = 0.5 (reference/README.md)


def random_states(d, n=25, seed=0):
    """Random isochoric velocity gradients, fabrics (SPD, tr A = 1) and pressures."""
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(n, d, d))
    L -= np.trace(L, axis1=1, axis2=2)[:, None, None] * np.eye(d) / d
    B = rng.normal(size=(n, d, d))
    A = B @ np.swapaxes(B, 1, 2) + 0.05 * np.eye(d)
    A /= np.trace(A, axis1=1, axis2=2)[:, None, None]
    p = rng.uniform(0.5, 3.0, n)
    return L, A, p


def laws(d):
    """Representative laws for dimension d (both ν-weights, ν ≠ 0 in 3-D as the extension)."""
    out = [
        StressLaw.isotropic(JOP, d_g=0.01, rho_s=2500.0),
        StressLaw.thesis_3d(TrulssonFriction(0.3, 0.4, 0.05, 0.8), phi=1.3, eta=-0.4, d_g=0.2),
        StressLaw(JOP, phi=1.2, eta=-0.2, nu=0.3, nu_weight="unit", d_g=0.1),
        StressLaw(JOP, phi=0.9, eta=0.1, nu=-0.26, nu_weight="rate", gamma_dot_ref=2.0, d_g=0.1),
    ]
    if d == 2:
        out.append(
            StressLaw.thesis_2d(ConstantFriction(0.4), phi_from_thesis(PHI_T), -0.26, nu_weight="rate")
        )
    return out


def law_ids(d):
    return [f"d{d}-{k}" for k in range(len(laws(d)))]


# --- the isotropic law is Jop's ------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("gamma_dot", [0.37, -2.5])
def test_isotropic_simple_shear_is_jop(d, gamma_dot):
    d_g, rho_s, p = 0.02, 2500.0, 800.0
    law = StressLaw.isotropic(JOP, delta=1e-12, d_g=d_g, rho_s=rho_s)
    L = simple_shear_gradient(gamma_dot, d)
    I_hand = abs(gamma_dot) * d_g / math.sqrt(p / rho_s)
    mu_hand = 0.38 + 0.26 * I_hand / (0.3 + I_hand)
    assert inertial_number_of(law, L, p) == pytest.approx(I_hand, rel=1e-12)
    T = cauchy_stress(law, L, None, p)
    assert T[0, 1] == pytest.approx(math.copysign(mu_hand * p, gamma_dot), rel=1e-12)
    assert T[1, 0] == T[0, 1]
    expected_diag = np.full(d, -p)
    np.testing.assert_allclose(np.diag(T), expected_diag, rtol=1e-14)
    assert law.is_isotropic and not law.needs_fabric


def test_isotropic_law_is_jop_tensor_form():
    """τ = μ p 2D/sqrt(2 D:D) (Jop et al. 2006) for arbitrary isochoric L."""
    L, _, p = random_states(3, seed=4)
    law = StressLaw.isotropic(JOP, delta=1e-14)
    D = 0.5 * (L + np.swapaxes(L, 1, 2))
    DD = np.einsum("nij,nij->n", D, D)
    I = np.sqrt(2 * DD) / np.sqrt(p)
    mu = 0.38 + 0.26 * I / (0.3 + I)
    tau_jop = (mu * p / np.sqrt(2 * DD))[:, None, None] * 2 * D
    np.testing.assert_allclose(deviatoric_stress(law, L, None, p), tau_jop, rtol=1e-12)


def test_library_phi_reproduces_the_thesis_2d_law_3_12():
    """φ_lib = φ_thesis/sqrt(2) with c = sqrt(2) is the thesis's eq. 3.12 written with its own symbols."""
    mu, eta = 0.4, -0.26
    L, A, p = random_states(2, seed=7)
    D = 0.5 * (L + np.swapaxes(L, 1, 2))
    nD = np.sqrt(np.einsum("nij,nij->n", D, D))[:, None, None]
    Db = D / nD
    one = np.eye(2)
    DbA = np.einsum("nij,nij->n", Db, A)[:, None, None]
    T_thesis = -p[:, None, None] * one + p[:, None, None] * mu * PHI_T * (
        Db + eta * (Db @ A + A @ Db - DbA * one + nD * (A - one / 2))
    )
    law = StressLaw.thesis_2d(
        ConstantFriction(mu), phi_from_thesis(PHI_T), eta, nu_weight="rate", delta=1e-14
    )
    np.testing.assert_allclose(cauchy_stress(law, L, A, p), T_thesis, rtol=1e-11, atol=1e-13)
    assert phi_from_thesis(PHI_T) == pytest.approx(2.8355, abs=1e-4)


@pytest.mark.parametrize("gamma_dot", [1.0, 2.0])
def test_thesis_2d_simple_shear_hand_formula(gamma_dot):
    """2-D simple shear: τ12 = c p μ φ [(1+η)/sqrt(2) + ν w A12], τ11 = -τ22 = c p μ φ ν w (A11 - A22)/2."""
    eta, mu, c_phi = -0.26, 0.4, PHI_T
    law = StressLaw.thesis_2d(
        ConstantFriction(mu), phi_from_thesis(PHI_T), eta, nu_weight="rate", delta=1e-12
    )
    T = stress_over_pressure(law, simple_shear_gradient(gamma_dot, 2), A_STEADY)
    w = gamma_dot / math.sqrt(2)
    T12 = c_phi * mu * ((1 + eta) / math.sqrt(2) + eta * w * 0.1448)
    t11 = 0.5 * c_phi * mu * eta * w * (0.8244 - 0.1756)
    assert T[0, 1] == pytest.approx(T12, rel=1e-10)
    assert T[0, 0] == pytest.approx(-1 + t11, rel=1e-10)
    assert T[1, 1] == pytest.approx(-1 - t11, rel=1e-10)
    # MODEL.md section 6.2: the thesis's parameters give T12/(-T22) ≈ 0.88-0.93 at shear rates 1-2
    assert T[0, 1] / -T[1, 1] == pytest.approx({1.0: 0.881, 2.0: 0.932}[gamma_dot], abs=1e-3)


def test_thesis_3d_simple_shear_has_no_first_normal_stress_difference():
    """MODEL.md section 7: ν = 0 in 3-D gives N1 = 0 for every A and N2 = 2 p μ φ η A12 (c = sqrt(2))."""
    _, A, _ = random_states(3, seed=9)
    phi, eta, mu, p = 1.4, -0.3, 0.35, 2.0
    law = StressLaw.thesis_3d(ConstantFriction(mu), phi, eta, delta=1e-12)
    T = cauchy_stress(law, simple_shear_gradient(1.0, 3), A, p)
    np.testing.assert_allclose(T[:, 0, 0] - T[:, 1, 1], 0.0, atol=1e-14)
    np.testing.assert_allclose(T[:, 1, 1] - T[:, 2, 2], 2 * p * mu * phi * eta * A[:, 0, 1], rtol=1e-11)
    # the extension (ν ≠ 0, "unit" weight) gives N1 = c p μ φ ν (A11 - A22) in simple shear
    ext = StressLaw(ConstantFriction(mu), phi=phi, eta=eta, nu=0.2, delta=1e-12)
    T = cauchy_stress(ext, simple_shear_gradient(1.0, 3), A, p)
    np.testing.assert_allclose(
        T[:, 0, 0] - T[:, 1, 1], math.sqrt(2) * p * mu * phi * 0.2 * (A[:, 0, 0] - A[:, 1, 1]), rtol=1e-9
    )


# --- structure: traceless, symmetric, objective, batched ----------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_tau_is_traceless_and_symmetric(d):
    L, A, p = random_states(d, seed=d)
    for law in laws(d):
        tau = deviatoric_stress(law, L, A, p)
        scale = np.abs(tau).max()
        np.testing.assert_allclose(np.trace(tau, axis1=1, axis2=2), 0.0, atol=1e-14 * scale)
        np.testing.assert_allclose(tau, np.swapaxes(tau, 1, 2), atol=1e-14 * scale)
        assert scale > 0.1


def random_orthogonal(d, rng):
    Q, R = np.linalg.qr(rng.normal(size=(d, d)))
    Q = Q * np.sign(np.diag(R))
    if rng.random() < 0.5:  # improper rotations too (thesis 2.15)
        Q[:, 0] *= -1
    return Q


@pytest.mark.parametrize("d", [2, 3])
def test_objectivity(d):
    rng = np.random.default_rng(11 + d)
    L, A, p = random_states(d, seed=20 + d)
    for law in laws(d):
        for _ in range(4):
            Q = random_orthogonal(d, rng)
            rotated = deviatoric_stress(law, Q @ L @ Q.T, Q @ A @ Q.T, p)
            np.testing.assert_allclose(
                rotated, Q @ deviatoric_stress(law, L, A, p) @ Q.T, rtol=1e-11, atol=1e-12
            )


@pytest.mark.parametrize("d", [2, 3])
def test_batched_equals_pointwise(d):
    L, A, p = random_states(d, n=5, seed=30)
    law = laws(d)[2]
    batch = deviatoric_stress(law, L, A, p)
    for k in range(5):
        np.testing.assert_allclose(batch[k], deviatoric_stress(law, L[k], A[k], p[k]), rtol=1e-15)


def test_defined_at_rest():
    law = StressLaw(JOP, phi=1.3, eta=-0.2, nu=-0.2, nu_weight="rate")
    tau = deviatoric_stress(law, np.zeros((3, 3)), np.eye(3) / 3, 1.0)
    np.testing.assert_array_equal(tau, np.zeros((3, 3)))
    assert dissipation_density(law, np.zeros((3, 3)), np.eye(3) / 3, 1.0) == 0.0


# --- dissipation ------------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_dissipation_formula_equals_T_colon_D(d):
    L, A, p = random_states(d, seed=40 + d)
    D = 0.5 * (L + np.swapaxes(L, 1, 2))
    for law in laws(d):
        T = cauchy_stress(law, L, A, p)
        TD = np.einsum("nij,nij->n", T, D)
        np.testing.assert_allclose(dissipation_density(law, L, A, p), TD, rtol=1e-11, atol=1e-13)


def test_dissipation_nonnegative_for_eta_at_bound_3d():
    """ν = 0, η = -3/4 (the exact bound): T:D ≥ 0 for every fabric, including fully aligned grains."""
    L, A, p = random_states(3, n=400, seed=50)
    A[:50] = np.eye(3)[0][:, None] * np.eye(3)[0][None, :]  # A = e1 ⊗ e1
    law = StressLaw.thesis_3d(JOP, phi=1.0, eta=-0.75)
    assert dissipation_density(law, L, A, p).min() >= -1e-14


def test_dissipation_negative_below_bound_3d():
    with pytest.warns(NonDissipativeWarning, match="eta"):
        law = StressLaw.thesis_3d(ConstantFriction(0.4), phi=1.0, eta=-0.9, allow_non_dissipative=True)
    L = np.diag([1.0, -0.5, -0.5])
    A = np.diag([1.0, 0.0, 0.0])
    # |D|² = 1.5, D²:A = 1: c p μ φ (1.5 + 2η)/|D| < 0 for η = -0.9
    expected = math.sqrt(2) * 0.4 * (1.5 - 1.8) / math.sqrt(1.5)
    assert dissipation_density(law, L, A, 1.0) == pytest.approx(expected, rel=1e-9)


def test_2d_eta_term_bound_is_minus_one():
    """In 2-D D² = |D|²/2 · 1 for traceless D, so the η-term contributes η|D|²/|D|_δ for every A."""
    L, A, p = random_states(2, seed=60)
    law = StressLaw(ConstantFriction(0.4), phi=1.0, eta=-0.3, delta=1e-14)
    D = 0.5 * (L + np.swapaxes(L, 1, 2))
    nD = np.sqrt(np.einsum("nij,nij->n", D, D))
    np.testing.assert_allclose(
        dissipation_density(law, L, A, p), math.sqrt(2) * p * 0.4 * 0.7 * nD, rtol=1e-10
    )


# --- UFL and NumPy agree ----------------------------------------------------------------------


def ufl_tensor(ufl, T):
    return ufl.as_matrix([[float(x) for x in row] for row in T])


@pytest.mark.parametrize("d", [2, 3])
def test_ufl_and_numpy_agree(d):
    ufl = pytest.importorskip("ufl")
    L, A, p = random_states(d, n=3, seed=70 + d)
    for law in laws(d) + [StressLaw.thesis_3d(BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069), 1.1, -0.2)]:
        for k in range(3):
            Lu, Au, pu = ufl_tensor(ufl, L[k]), ufl_tensor(ufl, A[k]), ufl.as_ufl(float(p[k]))
            T_np = cauchy_stress(law, L[k], A[k], p[k])
            T_ufl = cauchy_stress(law, Lu, Au, pu, xp=UFL)
            for i in range(d):
                for j in range(d):
                    assert float(T_ufl[i, j]) == pytest.approx(T_np[i, j], rel=1e-12, abs=1e-14)
            assert float(dissipation_density(law, Lu, Au, pu, xp=UFL)) == pytest.approx(
                float(dissipation_density(law, L[k], A[k], p[k])), rel=1e-12
            )
            assert float(inertial_number_of(law, Lu, pu, xp=UFL)) == pytest.approx(
                float(inertial_number_of(law, L[k], p[k])), rel=1e-13
            )


def test_ufl_jacobian_is_finite_at_rest_and_correct_in_flow():
    """The |D| of the ν-weight is written so that its UFL derivative at L = 0 is 0, not 0/0."""
    ufl = pytest.importorskip("ufl")
    from ufl.algorithms.apply_algebra_lowering import apply_algebra_lowering
    from ufl.algorithms.apply_derivatives import apply_derivatives

    A = np.array([[0.7, 0.2], [0.2, 0.3]])
    for weight in ("unit", "rate"):
        law = StressLaw.thesis_2d(JOP, 2.0, -0.26, nu_weight=weight)
        for L0 in (np.zeros((2, 2)), np.array([[0.1, 1.0], [0.3, -0.1]])):
            Lv = ufl.variable(ufl_tensor(ufl, L0))
            tau12 = deviatoric_stress(law, Lv, ufl_tensor(ufl, A), 1.0, xp=UFL)[0, 1]
            J = apply_derivatives(apply_algebra_lowering(ufl.diff(tau12, Lv)))
            values = np.array([[float(J[i, j]) for j in range(2)] for i in range(2)])
            assert np.all(np.isfinite(values))
            if L0.any():
                h = 1e-6
                fd = np.empty((2, 2))
                for i in range(2):
                    for j in range(2):
                        E = np.zeros((2, 2))
                        E[i, j] = h
                        fd[i, j] = (
                            deviatoric_stress(law, L0 + E, A, 1.0)[0, 1]
                            - deviatoric_stress(law, L0 - E, A, 1.0)[0, 1]
                        ) / (2 * h)
                np.testing.assert_allclose(values, fd, rtol=1e-7, atol=1e-9)


# --- construction and validation --------------------------------------------------------------


def test_constructors():
    law = StressLaw.thesis_2d(JOP, 2.0, -0.26)
    assert (law.nu, law.nu_weight, law.needs_fabric, law.is_isotropic) == (-0.26, "unit", True, False)
    law = StressLaw.thesis_3d(JOP, 2.0, -0.26, delta=1e-3)
    assert (law.nu, law.delta) == (0.0, 1e-3)
    assert StressLaw.isotropic(JOP, d_g=0.1).d_g == 0.1
    with pytest.raises(ValueError, match="phi"):
        StressLaw.isotropic(JOP, phi=2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.phi = 1.0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(phi=-0.1), "phi"),
        (dict(phi=float("nan")), "phi"),
        (dict(eta=-0.8), "eta"),
        (dict(eta=float("inf")), "eta"),
        (dict(nu=float("nan")), "nu"),
        (dict(nu_weight="linear"), "nu_weight"),
        (dict(delta=0.0), "delta"),
        (dict(delta=-1e-6), "delta"),
        (dict(delta=float("nan")), "delta"),
        (dict(d_g=0.0), "d_g"),
        (dict(rho_s=float("inf")), "rho_s"),
        (dict(gamma_dot_ref=-1.0), "gamma_dot_ref"),
        (dict(c=0.0), "c"),
        (dict(phi="1"), "phi"),
    ],
)
def test_validation_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        StressLaw(JOP, **kwargs)


def test_unknown_nu_weight_lists_valid_ones():
    with pytest.raises(ValueError, match="'unit', 'rate'"):
        StressLaw(JOP, nu_weight="Unit")


def test_eta_below_bound_warns_when_allowed():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        StressLaw(JOP, eta=-0.75)  # on the exact 3-D bound: no warning
    with pytest.warns(NonDissipativeWarning):
        law = StressLaw(JOP, eta=-0.8, allow_non_dissipative=True)
    assert law.eta == -0.8


def test_friction_must_be_a_law():
    with pytest.raises(ValueError, match="friction"):
        StressLaw(0.4)


def test_fabric_and_pressure_checks():
    L = simple_shear_gradient(1.0, 2)
    with pytest.raises(ValueError, match="A must be given"):
        deviatoric_stress(StressLaw(JOP, eta=-0.2), L, None, 1.0)
    with pytest.raises(ValueError, match="shape"):
        deviatoric_stress(StressLaw(JOP, eta=-0.2), L, np.eye(3) / 3, 1.0)
    with pytest.raises(ValueError, match="positive"):
        deviatoric_stress(StressLaw.isotropic(JOP), L, None, 0.0)
    with pytest.raises(ValueError, match="d = 2 or 3"):
        deviatoric_stress(StressLaw.isotropic(JOP), np.zeros((4, 4)), None, 1.0)
    # φ ≠ 1 with η = ν = 0 needs no fabric either
    tau = deviatoric_stress(StressLaw(JOP, phi=2.0), L, None, 1.0)
    assert tau[0, 1] == pytest.approx(2 * deviatoric_stress(StressLaw.isotropic(JOP), L, None, 1.0)[0, 1])


def test_stress_over_pressure():
    law = StressLaw.thesis_2d(JOP, 2.0, -0.26)
    L, A, p = random_states(2, n=4, seed=80)
    np.testing.assert_allclose(
        stress_over_pressure(law, L, A, p), cauchy_stress(law, L, A, p) / p[:, None, None]
    )

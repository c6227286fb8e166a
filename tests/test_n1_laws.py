"""The 3-D laws with N1 (granular_fem.n1_stress) and their calibration (granular_fem.calibration.n1_laws).

Verification: N1 in simple shear against the closed forms, the dissipation regions
against sampled fabric/flow pairs and their extreme point, the fit against
synthetic states made by the law itself (known answer), the generic fit against
``fit_parameters`` for the thesis and ν laws, and AIC/BIC against the Gaussian
likelihood written out.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from granular_fem.calibration import DemState, fit_parameters, model_stress
from granular_fem.calibration.n1_laws import (
    build_law,
    fit_n1_law,
    information_criteria,
    is_admissible,
)
from granular_fem.calibration.n1_wellposed import reachable_fabrics, tangent_modulus
from granular_fem.friction import ConstantFriction, PowerLawFriction
from granular_fem.n1_stress import N1StressLaw, n1_dissipation_margin, potential_nu_min
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, cauchy_stress, dissipation_density
from granular_fem.verification.synthetic_dem import SyntheticParameters, synthetic_states

SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
UNIAXIAL = np.diag([2.0, -1.0, -1.0]) / math.sqrt(6.0)


def _law(form, eta=-0.6, nu=0.4, mu=0.3, phi=1.5):
    return N1StressLaw(StressLaw(ConstantFriction(mu), phi=phi, eta=eta), nu=nu, form=form)


def _random_fabrics(rng, n):
    """Unit-trace PSD fabrics, from isotropic to fully aligned (rank one included)."""
    V = rng.normal(size=(n, 3, 3))
    w = rng.dirichlet([0.3, 0.3, 0.3], size=n)
    Q, _ = np.linalg.qr(V)
    A = np.einsum("nij,nj,nkj->nik", Q, w, Q)
    A[:10] = np.outer(Q[0, :, 0], Q[0, :, 0])  # fully aligned
    return A


def _random_flows(rng, n):
    """Traceless symmetric flow directions (L = D), uniaxial extension along e1 first."""
    D = rng.normal(size=(n, 3, 3))
    D = D + np.swapaxes(D, 1, 2)
    D -= np.trace(D, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3.0
    D /= np.linalg.norm(D, axis=(1, 2))[:, None, None]
    return D


def test_n1_in_simple_shear_matches_the_closed_forms():
    A = GrainShape(0.5).fabric_model().steady(SHEAR)
    c, mu, phi, nu = math.sqrt(2.0), 0.3, 1.5, 0.4
    wf = _law("work_free", nu=nu).cauchy_stress(SHEAR, A, 1.0)
    n1 = wf[0, 0] - wf[1, 1]
    assert n1 == pytest.approx(c * mu * phi * nu * (A[0, 0] - A[1, 1]), rel=1e-9)
    assert n1 > 0.05
    pot_law = _law("potential", nu=nu)
    pot = pot_law.cauchy_stress(SHEAR, A, 1.0)
    Nh = (SHEAR + SHEAR.T) / math.sqrt(2.0)
    Adev = A - np.eye(3) / 3.0
    F = 1.0 + 2.0 * (-0.6) * np.sum(Nh @ Nh * A) + nu * np.sum(Adev * Nh) ** 2
    expected = c * mu * phi * nu * math.sqrt(2.0) * A[0, 1] * (A[0, 0] - A[1, 1]) / math.sqrt(F)
    assert pot[0, 0] - pot[1, 1] == pytest.approx(expected, rel=1e-9)
    assert expected > 0.01
    # ν = 0: the work-free form is the thesis law exactly (N1 = 0)
    thesis = StressLaw(ConstantFriction(0.3), phi=1.5, eta=-0.6)
    np.testing.assert_allclose(
        _law("work_free", nu=0.0).cauchy_stress(SHEAR, A, 1.0),
        cauchy_stress(thesis, SHEAR, A, 1.0),
        atol=1e-15,
    )


def test_stresses_are_traceless_and_objective():
    rng = np.random.default_rng(3)
    A = _random_fabrics(rng, 20)[15]
    L = rng.normal(size=(3, 3))
    L -= np.trace(L) * np.eye(3) / 3.0
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for form in ("work_free", "potential"):
        law = _law(form)
        tau = law.deviatoric_stress(L, A, 1.0)
        assert abs(np.trace(tau)) < 1e-13
        np.testing.assert_allclose(
            law.deviatoric_stress(Q @ L @ Q.T, Q @ A @ Q.T, 1.0), Q @ tau @ Q.T, atol=1e-12
        )


def test_work_free_term_does_no_work_for_every_sampled_fabric_and_flow():
    rng = np.random.default_rng(0)
    A, D = _random_fabrics(rng, 4000), _random_flows(rng, 4000)
    law = _law("work_free", eta=-0.75, nu=3.0)
    thesis = StressLaw(ConstantFriction(0.3), phi=1.5, eta=-0.75)
    np.testing.assert_allclose(
        law.dissipation_density(D, A, 1.0), dissipation_density(thesis, D, A, 1.0), atol=1e-12
    )
    assert law.dissipation_density(D, A, 1.0).min() >= -1e-12
    assert n1_dissipation_margin("work_free", -0.75, 50.0) == pytest.approx(0.0, abs=1e-15)
    assert is_admissible("work_free", -0.75, 50.0) and not is_admissible("work_free", -0.76, 0.0)


@pytest.mark.parametrize("eta", [-0.75, -0.5, 0.0, 0.4])
def test_potential_dissipation_region_against_sampling_and_its_extreme_point(eta):
    rng = np.random.default_rng(1)
    A, D = _random_fabrics(rng, 4000), _random_flows(rng, 4000)
    A[-1], D[-1] = np.diag([1.0, 0.0, 0.0]), UNIAXIAL  # the binding pair
    nu_min = potential_nu_min(eta)
    for nu in (nu_min, 0.0, 5.0):
        law = build_law("potential", ConstantFriction(0.3), 1.0, eta, nu)
        diss = law.dissipation_density(D, A, 1.0)
        assert diss.min() >= -1e-9, (eta, nu)
        assert is_admissible("potential", eta, nu)
    # the factor N̂:𝒞N̂ at the binding pair is the closed-form margin (exact for η ≤ 0)
    Adev = A[-1] - np.eye(3) / 3.0
    factor = 1.0 + 2.0 * eta * np.sum(UNIAXIAL @ UNIAXIAL * A[-1]) + nu_min * np.sum(Adev * UNIAXIAL) ** 2
    if eta <= 0.0:
        assert factor == pytest.approx(0.0, abs=1e-12)
        assert n1_dissipation_margin("potential", eta, nu_min) == pytest.approx(0.0, abs=1e-12)
        assert not is_admissible("potential", eta, nu_min - 1e-3)
        with pytest.raises(ValueError, match="dissipation region"):
            _law("potential", eta=eta, nu=nu_min - 1e-3)
    else:
        assert factor >= 0.0


def test_potential_tangent_is_symmetric_and_monotone_at_fixed_mu():
    rng = np.random.default_rng(2)
    A = _random_fabrics(rng, 30)
    D = _random_flows(rng, 30)
    law = _law("potential", eta=-0.75, nu=8.0)
    X = _random_flows(rng, 2)
    h = 1e-6
    for k in range(30):
        dX = (
            law.deviatoric_stress(D[k] + h * X[0], A[k], 1.0)
            - law.deviatoric_stress(D[k] - h * X[0], A[k], 1.0)
        ) / (2 * h)
        dY = (
            law.deviatoric_stress(D[k] + h * X[1], A[k], 1.0)
            - law.deviatoric_stress(D[k] - h * X[1], A[k], 1.0)
        ) / (2 * h)
        assert np.sum(X[1] * dX) == pytest.approx(np.sum(X[0] * dY), rel=1e-5, abs=1e-8)
        assert tangent_modulus(law, D[k], A[k]) > -1e-6
    # the work-free form is not monotone everywhere at strong alignment (what the calibration reports)
    wf = _law("work_free", eta=-0.75, nu=1.5)
    assert min(tangent_modulus(wf, D[k], A[k]) for k in range(30)) < -1e-3


def test_reachable_fabrics_are_fabrics():
    fabrics = reachable_fabrics(GrainShape(0.5))
    assert len(fabrics) == 11
    for _, A in fabrics:
        assert np.trace(A) == pytest.approx(1.0, abs=1e-9)
        assert np.linalg.eigvalsh(A).min() >= -1e-10


def _states_of(law_name, phi, eta, nu, r_g=0.5, se=0.004):
    """Noiseless states of a law at three I (the known answer), with constant standard errors."""
    friction = SyntheticParameters().friction
    out = []
    for I in (0.003, 0.01, 0.05):
        A = GrainShape(r_g).fabric_model().steady(SHEAR)
        law = build_law(law_name, ConstantFriction(float(friction.mu(I))), phi, eta, nu)
        T = (
            law.cauchy_stress(SHEAR, A, 1.0)
            if isinstance(law, N1StressLaw)
            else cauchy_stress(law, SHEAR, A, 1.0)
        )
        T = T / -T[1, 1]
        se_d = {"T11": se, "T12": se, "T33": se}
        out.append(DemState(dim=3, r_g=r_g, T11=T[0, 0], T12=T[0, 1], T22=-1.0, T33=T[2, 2], I=I, se=se_d))
    return friction, out


@pytest.mark.parametrize(
    ("name", "truth"), [("work_free", (1.6, -0.6, 0.8)), ("potential", (0.9, -0.5, 6.0))]
)
def test_fit_reproduces_a_synthetic_answer(name, truth):
    friction, states = _states_of(name, *truth)
    fit = fit_n1_law(states, friction, name, check_reachable=False)
    np.testing.assert_allclose((fit.phi, fit.eta, fit.nu), truth, rtol=1e-5, atol=1e-6)
    assert fit.objective < 1e-8
    assert fit.n1_within == 3 and fit.admissible
    assert fit.model.shape == (3, 3, 3)


def test_generic_fit_equals_fit_parameters_for_the_thesis_and_nu_laws():
    params = SyntheticParameters()
    rows = [s for s in synthetic_states(params) if s.r_g == 0.5]
    template = StressLaw.thesis_3d(params.friction, 1.0, 0.0)
    ref = fit_parameters(rows, template, admissible=True)
    fit = fit_n1_law(rows, params.friction, "thesis", check_reachable=False)
    assert fit.cost == pytest.approx(ref.cost, rel=1e-6)
    assert (fit.phi, fit.eta) == pytest.approx((ref.phi, ref.eta), rel=1e-4, abs=1e-5)
    ref_nu = fit_parameters(rows, template, fit_nu=True, admissible=True)
    fit_nu = fit_n1_law(rows, params.friction, "nu", check_reachable=False)
    assert fit_nu.cost == pytest.approx(ref_nu.cost, rel=1e-5)
    assert fit_nu.cost <= fit.cost
    np.testing.assert_allclose(
        fit_nu.model[0],
        model_stress(build_law("nu", params.friction, fit_nu.phi, fit_nu.eta, fit_nu.nu), rows[0]),
    )


def test_aic_bic_formulas_and_the_gaussian_likelihood():
    assert information_criteria(10.0, 3, 20) == (16.0, pytest.approx(10.0 + 3.0 * math.log(20.0)))
    with pytest.raises(ValueError):
        information_criteria(1.0, 2, 0)
    # -2 ln L of Gaussian errors with variances σ²/w differs from C_σ by a constant of the data only
    friction, states = _states_of("work_free", 1.6, -0.6, 0.8)
    states = [replace(s, T11=s.T11 + 0.01 * (-1) ** k) for k, s in enumerate(states)]
    fits = [fit_n1_law(states, friction, n, check_reachable=False) for n in ("thesis", "work_free")]
    w = np.array([1.0, 3.0, 1.0])
    sigma = 0.004

    def minus_2_log_l(f):
        data = np.array([[s.T11, s.T12, s.T33] for s in states])
        model = np.stack([f.model[:, 0, 0], f.model[:, 0, 1], f.model[:, 2, 2]], axis=-1)
        var = sigma**2 / w
        return float(np.sum((model - data) ** 2 / var + np.log(2 * math.pi * var)))

    const = minus_2_log_l(fits[0]) - fits[0].objective
    assert minus_2_log_l(fits[1]) - fits[1].objective == pytest.approx(const, rel=1e-9)
    for f in fits:
        assert f.aic == pytest.approx(f.objective + 2 * f.k)
        assert f.bic == pytest.approx(f.objective + f.k * math.log(f.n_data))
    assert fits[0].k == 2 and fits[1].k == 3 and fits[0].n_data == 9


def test_build_law_and_n1_law_validation():
    with pytest.raises(ValueError, match="nu = 0"):
        N1StressLaw(StressLaw(ConstantFriction(0.3), nu=0.1))
    with pytest.raises(ValueError, match="not a valid choice"):
        N1StressLaw(StressLaw(ConstantFriction(0.3)), form="rate")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="3-D"):
        _law("work_free").deviatoric_stress(np.zeros((2, 2)), np.eye(2) / 2, 1.0)
    law = build_law("potential", PowerLawFriction(0.1, 0.5, 0.4), 1.0, -0.5, 1.0, d_g=0.01)
    assert isinstance(law, N1StressLaw) and law.base.d_g == 0.01
    assert isinstance(build_law("nu", ConstantFriction(0.3), 1.0, 0.0, 1.0), StressLaw)

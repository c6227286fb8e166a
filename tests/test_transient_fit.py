"""The joint fit of λ, ψ, k to steady fabrics and transients (granular_fem.calibration.transient_fit).

Verification: the fit recovers the parameters of synthetic data made by the
model itself (seeded noise of known σ, so χ²/dof ≈ 1 and the errors are
calibrated), the information criteria follow their definitions, the model's
transient agrees with an independent integration of Nadler's equation and has
the rate factor's exact strain scaling. The registered DEM fits are checked
against a refit of the shipped data (a regression check of their provenance),
and the fitted model runs through Material and the 0-D model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from granular_fem.calibration import DATA_DIR, DemState, load_dem_csv
from granular_fem.calibration.transient_fit import (
    FabricTransient,
    fit_transient_parameters,
    load_dem_transients,
    strain_to_fraction,
    transient_fabric,
)
from granular_fem.fabric import NadlerFabric, RateFactorFabric, fabric_model, fabric_rhs
from granular_fem.friction import ConstantFriction
from granular_fem.homogeneous import HomogeneousConfig, ShearReversal, run_homogeneous
from granular_fem.material import Material
from granular_fem.parameters import DEM_FABRIC_FITS, dem_fabric_fit
from granular_fem.stress import StressLaw

TRUE = RateFactorFabric(0.8, 0.2, 0.7)
SE_STEADY = 0.003
SIGMA_BIN = 0.01
STRAIN = np.arange(0.125, 8.0, 0.25)
SHEAR = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def synthetic(model: RateFactorFabric, seed: int, n_states: int = 4):
    """Steady states (with block-like errors) and one start-up transient of ``model``, with seeded noise."""
    rng = np.random.default_rng(seed)
    A_ss = model.steady(SHEAR)
    rows = []
    for n in range(n_states):
        A = A_ss.copy()
        a11, a12, a22 = A[0, 0], A[0, 1], A[1, 1]
        a11, a12, a22 = np.array([a11, a12, a22]) + rng.normal(0.0, SE_STEADY, 3)
        A[0, 0], A[0, 1], A[1, 0], A[1, 1] = a11, a12, a12, a22
        A[2, 2] = 1.0 - a11 - a22
        se = {"A11": SE_STEADY, "A12": SE_STEADY, "A22": SE_STEADY}
        rows.append(DemState(3, 0.5, -1.0, 0.3, -1.0, -1.0, I=0.01 * (n + 1), A=A, se=se))
    A_t = transient_fabric(model, STRAIN)
    values = np.stack([A_t[:, 0, 0], A_t[:, 0, 1], A_t[:, 1, 1]], axis=1)
    values = values + rng.normal(0.0, SIGMA_BIN, values.shape)
    return rows, FabricTransient(STRAIN, values, np.full(3, SIGMA_BIN))


@pytest.mark.parametrize("seed", [1, 2])
def test_fit_recovers_the_parameters_of_synthetic_transients(seed):
    rows, tr = synthetic(TRUE, seed)
    fit = fit_transient_parameters(rows, [tr], rate_factor=True)
    assert fit.success and not fit.at_bound
    truth = np.array([TRUE.lam, TRUE.psi, TRUE.k])
    got = np.array([fit.lam, fit.psi, fit.k])
    # within 3.5 linearised standard errors, and those errors are small
    assert np.all(np.abs(got - truth) < 3.5 * fit.stderr), (got, truth, fit.stderr)
    assert np.all(fit.stderr < [0.02, 0.02, 0.03])
    # the noise is the data's σ: χ²/dof ≈ 1 (dof ≈ 105; 3 σ of the χ² distribution is ±0.42)
    assert 0.6 < fit.chi2 / fit.dof < 1.4
    assert fit.n_data == 3 * len(rows) + tr.size and fit.n_params == 3
    assert np.isclose(fit.chi2, fit.chi2_steady + fit.chi2_transient)


def test_aic_and_bic_choose_the_rate_factor_only_when_the_data_have_one():
    rows, tr = synthetic(TRUE, 3)
    two = fit_transient_parameters(rows, [tr], rate_factor=False)
    three = fit_transient_parameters(rows, [tr], rate_factor=True)
    for f, p in ((two, 2), (three, 3)):
        assert f.n_params == p and f.dof == f.n_data - p
        assert math.isclose(f.aic, f.chi2 + 2 * p)
        assert math.isclose(f.bic, f.chi2 + p * math.log(f.n_data))
    assert two.k == 1.0 and not two.rate_factor_fitted
    assert three.aic < two.aic - 100 and three.bic < two.bic - 100  # k = 0.7 is far from 1
    # data of Nadler's equation (k = 1): the fitted k is 1 within its errors and k buys little
    rows1, tr1 = synthetic(RateFactorFabric(0.8, 0.2, 1.0), 3)
    two1 = fit_transient_parameters(rows1, [tr1], rate_factor=False)
    three1 = fit_transient_parameters(rows1, [tr1], rate_factor=True)
    assert abs(three1.k - 1.0) < 3.0 * three1.stderr[2]
    assert three1.chi2 <= two1.chi2 + 1e-9  # nested models
    assert three1.bic > two1.bic - 2.0
    assert abs(two1.lam - 0.8) < 3.5 * two1.stderr[0] and abs(two1.psi - 0.2) < 3.5 * two1.stderr[1]


def test_transient_agrees_with_an_independent_integration_and_scales_with_k():
    strain = np.linspace(0.05, 6.0, 40)
    A = transient_fabric(TRUE, strain)
    ref = solve_ivp(
        lambda t, a: fabric_rhs(a.reshape(3, 3), SHEAR, TRUE.lam, TRUE.psi).ravel(),
        (0.0, TRUE.k * strain[-1]),
        (np.eye(3) / 3.0).ravel(),
        t_eval=TRUE.k * strain,
        rtol=1e-11,
        atol=1e-13,
        method="DOP853",
    )
    np.testing.assert_allclose(A.reshape(-1, 9), ref.y.T, atol=1e-8)
    # A_k(γ) = A_Nadler(kγ): the 95 % strain of the rate-factor model is Nadler's divided by k
    grid = np.arange(0.01, 30.0, 0.01)
    a_ss = TRUE.steady(SHEAR)[0, 0]
    g_k = strain_to_fraction(grid, transient_fabric(TRUE, grid)[:, 0, 0], 1 / 3, a_ss)
    nadler = RateFactorFabric(TRUE.lam, TRUE.psi, 1.0)
    g_1 = strain_to_fraction(grid, transient_fabric(nadler, grid)[:, 0, 0], 1 / 3, a_ss)
    assert abs(g_k - g_1 / TRUE.k) < 0.02


def test_strain_to_fraction_of_an_exponential():
    x = np.linspace(0.0, 10.0, 2001)
    for gamma_r in (0.5, 1.7):
        y = 0.3 + 0.4 * (1.0 - np.exp(-x / gamma_r))
        assert abs(strain_to_fraction(x, y, 0.3, 0.7) - gamma_r * math.log(20.0)) < 1e-3
    assert math.isnan(strain_to_fraction(x, np.full_like(x, 0.3), 0.3, 0.7))  # never gets there


def test_transient_series_checks_and_scatter():
    x = np.arange(0.125, 11.0, 0.25)
    rng = np.random.default_rng(0)
    v = np.full((x.size, 3), 0.3) + rng.normal(0.0, 0.01, (x.size, 3))
    tr = FabricTransient.from_series(x, v, 8.0)
    assert tr.strain.max() < 8.0 and tr.size == 3 * tr.strain.size
    np.testing.assert_allclose(tr.sigma, v[x >= 8.0].std(axis=0, ddof=1))
    with pytest.raises(ValueError, match="sigma"):
        FabricTransient(x, v, np.zeros(3))
    with pytest.raises(ValueError, match="increasing"):
        FabricTransient(x[::-1], v, np.ones(3))
    with pytest.raises(ValueError, match="bins"):
        FabricTransient.from_series(x, v, 20.0)


def test_registered_fits_are_a_refit_of_the_shipped_dem_data():
    """Regression check of DEM_FABRIC_FITS' provenance: a refit of the shipped data gives its values."""
    states = load_dem_csv(DATA_DIR / "dem_yade_clumps3d.csv")
    transients = load_dem_transients()
    assert set(transients) == set(DEM_FABRIC_FITS)
    for key in ((0.5, 3.0), (0.0, 5.0)):
        rows = [s for s in states if (s.mu_p, s.aspect_ratio) == key]
        fit = fit_transient_parameters(rows, [transients[key]], rate_factor=True)
        reg = DEM_FABRIC_FITS[key]
        assert abs(fit.lam - reg.lam) < 1e-4 and abs(fit.psi - reg.psi) < 1e-4 and abs(fit.k - reg.k) < 1e-4
        np.testing.assert_allclose(fit.stderr_scaled, [reg.lam_se, reg.psi_se, reg.k_se], atol=1e-4)
        assert math.isclose(fit.chi2 / fit.dof, reg.chi2_dof, abs_tol=0.05)


def test_fitted_model_through_material_and_the_0d_model():
    model = RateFactorFabric.fitted(0.5, friction=0.5)
    reg = dem_fabric_fit(0.5, 0.5)
    assert (model.lam, model.psi, model.k) == (reg.lam, reg.psi, reg.k)
    assert fabric_model("rate_factor", lam=reg.lam, psi=reg.psi, k=reg.k) == model
    with pytest.raises(ValueError, match="no DEM fit"):
        RateFactorFabric.fitted(0.45)
    law = StressLaw(ConstantFriction(0.33), phi=4.0, eta=-0.75)
    material = Material(law, model)
    gd = 0.1

    def run(fabric, gamma_dot):
        flow = ShearReversal(gamma_dot, reversal_strain=4.0 * abs(gamma_dot) / gd, dim=3)
        cfg = HomogeneousConfig(law, fabric, flow, t_end=60.0, dt=0.1, wall_pressure=1.0)
        return run_homogeneous(cfg)

    fitted = run(material.fabric, gd)
    # k RHS(A, L) = RHS(A, kL): Nadler's equation sheared k times faster has the same fabric history
    nadler = run(NadlerFabric(model.lam, model.psi), model.k * gd)
    np.testing.assert_allclose(fitted.A, nadler.A, atol=1e-12)
    assert fitted.T[-1, 0, 1] < 0.0 < fitted.T[0, 0, 1]  # the shear reversed
    assert np.all(fitted.dissipation >= 0.0)

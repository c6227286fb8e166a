"""Verification of the fabric equation and its integrators (granular_fem.fabric).

References used: the thesis's component equations (3.35-3.37), scipy's DOP853
at tight tolerances, the exact exponential update for frozen L, and the
reference values of ``shared/reference/README.md`` (steady 2-D fabric).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from granular_fem.fabric import (
    FABRIC_METHODS,
    PSD_TOL,
    FabricError,
    FabricSteadyStateError,
    FabricStepError,
    advance_fabric,
    advance_fabric_components,
    check_fabric,
    fabric_linear_operator,
    fabric_rhs,
    isotropic_fabric,
    pack_fabric,
    project_psd,
    psd_safe_timestep,
    steady_fabric,
    unpack_fabric,
)
from granular_fem.shape import GrainShape

R05 = GrainShape(0.5)
R02 = GrainShape(0.2)


def shear(d: int, gamma_dot: float = 1.0) -> np.ndarray:
    L = np.zeros((d, d))
    L[0, 1] = gamma_dot
    return L


def random_fabrics(rng, n: int, d: int, rank: int | None = None) -> np.ndarray:
    X = rng.normal(size=(n, d, rank or d))
    A = X @ np.swapaxes(X, 1, 2)
    return A / np.trace(A, axis1=1, axis2=2)[:, None, None]


def ivp_reference(A0: np.ndarray, L, t: float, lam: float, psi: float) -> np.ndarray:
    """One point integrated by DOP853 at rtol = atol = 1e-13 (an independent reference)."""
    d = A0.shape[0]
    Lf = L if callable(L) else (lambda s: L)

    def f(s, y):
        return fabric_rhs(y.reshape(d, d), Lf(s), lam, psi).ravel()

    sol = solve_ivp(f, (0.0, t), A0.ravel(), method="DOP853", rtol=1e-13, atol=1e-13)
    return sol.y[:, -1].reshape(d, d)


# ----------------------------------------------------------------------------
# The right-hand side
# ----------------------------------------------------------------------------


def test_rhs_equals_thesis_component_equations():
    """Thesis eqs. 3.35-3.37 (2-D simple shear, ∂v1/∂x2 = γ̇ > 0), written out by hand."""
    lam, psi, g = R05.lam, R05.psi, 1.7
    A = np.array([[0.62, 0.11], [0.11, 0.38]])
    a11, a12, a22 = A[0, 0], A[0, 1], A[1, 1]
    s2 = math.sqrt(2.0)
    expected = g * np.array(
        [
            a12 + lam * a12 - 2 * lam * a12 * a11 - psi / s2 * a11 + psi / (2 * s2),
            a22 / 2 - a11 / 2 + lam / 2 * (a11 + a22) - 2 * lam * a12**2 - psi * a12 / s2,
            -a12 + lam * a12 - 2 * lam * a12 * a22 - psi / s2 * a22 + psi / (2 * s2),
        ]
    )
    R = fabric_rhs(A, shear(2, g), lam, psi)
    np.testing.assert_allclose([R[0, 0], R[0, 1], R[1, 1]], expected, rtol=0, atol=1e-15)
    assert R[0, 1] == R[1, 0]


@pytest.mark.parametrize("d", [2, 3])
def test_rhs_keeps_trace_and_symmetry_and_matches_operator_form(d):
    rng = np.random.default_rng(1)
    A = random_fabrics(rng, 40, d)
    L = rng.normal(size=(40, d, d))
    R = fabric_rhs(A, L, 0.7, 0.3)
    np.testing.assert_allclose(np.trace(R, axis1=1, axis2=2), 0.0, atol=1e-14)
    np.testing.assert_allclose(R, np.swapaxes(R, 1, 2), atol=1e-15)
    # RHS(A) = 𝓛A - tr(𝓛A) A (projective linearisation)
    K = fabric_linear_operator(L, 0.7, 0.3)
    a = pack_fabric(A)
    Ka = np.einsum("nij,jn->in", K, a)
    R2 = Ka - Ka[:d].sum(axis=0) * a
    np.testing.assert_allclose(unpack_fabric(R2, d), R, atol=1e-14)


def test_rhs_is_homogeneous_of_degree_one_in_L():
    rng = np.random.default_rng(2)
    A, L = random_fabrics(rng, 5, 3), rng.normal(size=(5, 3, 3))
    np.testing.assert_allclose(
        fabric_rhs(A, 2.5 * L, 0.6, 0.4), 2.5 * fabric_rhs(A, L, 0.6, 0.4), rtol=1e-14, atol=1e-15
    )


def test_rhs_ufl_equals_numpy():
    ufl = pytest.importorskip("ufl")
    from granular_fem.backend import UFL

    A = np.array([[0.5, 0.1, 0.0], [0.1, 0.3, 0.05], [0.0, 0.05, 0.2]])
    L = np.array([[0.1, 1.0, 0.2], [-0.2, -0.1, 0.3], [0.0, 0.4, 0.0]])
    e = fabric_rhs(ufl.as_matrix(A.tolist()), ufl.as_matrix(L.tolist()), 0.7, 0.3, xp=UFL)
    got = np.array([[float(e[i, j](())) for j in range(3)] for i in range(3)])
    np.testing.assert_allclose(got, fabric_rhs(A, L, 0.7, 0.3), atol=1e-15)


def test_rhs_delta_regularisation_vanishes_at_rest_and_tends_to_exact():
    A = np.array([[0.7, 0.2], [0.2, 0.3]])
    W = np.array([[0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(fabric_rhs(A, W, 0.7, 0.3, delta=1e-3), fabric_rhs(A, W, 0.7, 0.3))
    L = shear(2)
    assert np.abs(fabric_rhs(A, L, 0.7, 0.3, delta=1e-9) - fabric_rhs(A, L, 0.7, 0.3)).max() < 1e-9


# ----------------------------------------------------------------------------
# Integrators: agreement with the reference definition
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("uniform", [False, True])
def test_one_euler_step_is_A_plus_h_rhs(d, uniform):
    rng = np.random.default_rng(3)
    n = 20000  # more than one block
    A = random_fabrics(rng, n, d)
    L = rng.normal(size=(d, d)) if uniform else rng.normal(size=(n, d, d))
    h = 1e-3
    got = advance_fabric(A, L, h, 0.77, 0.31, method="euler")
    np.testing.assert_allclose(got, A + h * fabric_rhs(A, L, 0.77, 0.31), rtol=0, atol=2e-15)


@pytest.mark.parametrize("d", [2, 3])
def test_component_fast_path_equals_public_api(d):
    rng = np.random.default_rng(4)
    A, L = random_fabrics(rng, 300, d), rng.normal(size=(300, d, d))
    for method in FABRIC_METHODS:
        a = pack_fabric(A)
        out = advance_fabric_components(a, L, 0.05, 0.5, 0.6, method, 3)
        assert out is a
        np.testing.assert_allclose(
            unpack_fabric(a, d), advance_fabric(A, L, 0.05, 0.5, 0.6, method, 3), atol=1e-15
        )


@pytest.mark.parametrize("d", [2, 3])
def test_exp_method_is_exact_for_frozen_L(d):
    """exp(dt𝓛) against DOP853 at 1e-13, at a strain step of 3 in one step."""
    rng = np.random.default_rng(5)
    lam, psi = R05.lam, R05.psi
    for _ in range(3):
        A0 = random_fabrics(rng, 1, d)[0]
        L = rng.normal(size=(d, d))
        ref = ivp_reference(A0, L, 3.0 / np.linalg.norm(0.5 * (L + L.T)), lam, psi)
        got = advance_fabric(A0, L, 3.0 / np.linalg.norm(0.5 * (L + L.T)), lam, psi, method="exp")
        np.testing.assert_allclose(got, ref, atol=1e-11)


@pytest.mark.parametrize("d", [2, 3])
def test_exp_batch_paths_are_exact_for_frozen_L(d):
    """A batch of points (one L each), strain steps from 0.01 to 8: the Taylor action on the
    vector (small steps) and the matrix exponential (large steps) both against DOP853 at 1e-13."""
    from granular_fem import fabric as F

    rng = np.random.default_rng(15)
    lam, psi = R05.lam, R05.psi
    n = 40
    A0 = random_fabrics(rng, n, d)
    L = shear(d) + 0.3 * rng.normal(size=(n, d, d))
    paths = set()
    for dt in (0.01, 0.1, 0.5, 2.0, 8.0):
        X, top = F._exp_generator(L, dt, lam, psi, d)
        plan = F._exp_action_plan(top)
        paths.add("action" if plan is not None and plan[0] * plan[1] <= F._EXP_ACTION_MAX else "matrix")
        got = advance_fabric(A0, L, dt, lam, psi, method="exp")
        for k in (0, 17, n - 1):
            np.testing.assert_allclose(got[k], ivp_reference(A0[k], L[k], dt, lam, psi), atol=1e-11)
        # the component fast path gives the same, and substeps do not change the exact update
        a = pack_fabric(A0)
        advance_fabric_components(a, L, dt, lam, psi, method="exp")
        np.testing.assert_allclose(unpack_fabric(a, d), got, atol=1e-15)
        np.testing.assert_allclose(
            advance_fabric(A0, L, dt, lam, psi, method="exp", substeps=3), got, atol=1e-13
        )
    assert paths == {"action", "matrix"}, paths


ORDER_CASES = [("euler", 1.0), ("ssprk3", 3.0), ("rk4", 4.0)]


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("method,order", ORDER_CASES)
def test_observed_order_of_convergence(d, method, order):
    """Slope of log(error) against log(step) over a strain of 2, against the exact update."""
    rng = np.random.default_rng(6)
    A0 = 0.5 * random_fabrics(rng, 8, d) + 0.5 * isotropic_fabric(d)
    L = shear(d) + 0.3 * rng.normal(size=(8, d, d))
    t = 2.0
    ref = advance_fabric(A0, L, t, R05.lam, R05.psi, method="exp")
    ns = {1.0: np.array([32, 64, 128, 256]), 3.0: np.array([8, 16, 32, 64]), 4.0: np.array([8, 16, 32, 64])}[
        order
    ]
    errs = np.array(
        [
            np.abs(advance_fabric(A0, L, t, R05.lam, R05.psi, method=method, substeps=int(n)) - ref).max()
            for n in ns
        ]
    )
    slope = np.polyfit(np.log(t / ns), np.log(errs), 1)[0]
    assert errs[-1] > 1e-14, "errors must stay above round-off for the slope to mean anything"
    assert abs(slope - order) < 0.15, (method, slope, errs)


def test_exp_is_independent_of_substeps():
    A0 = isotropic_fabric(3, 4)
    L = shear(3) + 0.2 * np.random.default_rng(7).normal(size=(4, 3, 3))
    one = advance_fabric(A0, L, 5.0, 0.6, 0.4, method="exp")
    many = advance_fabric(A0, L, 5.0, 0.6, 0.4, method="exp", substeps=50)
    np.testing.assert_allclose(one, many, atol=1e-13)


# ----------------------------------------------------------------------------
# Invariants: trace, PSD; refusal
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_exp_keeps_trace_and_psd_at_huge_strain_steps(d):
    rng = np.random.default_rng(8)
    n = 2000
    A = random_fabrics(rng, n, d, rank=1)  # on the boundary of the PSD cone
    L = rng.normal(size=(n, d, d))
    for psi in (0.0, 0.31):
        B = A
        for dt in (10.0, 100.0, 1000.0, 1e-3):
            B = advance_fabric(B, L, dt, 0.77, psi, method="exp")
            assert np.abs(np.trace(B, axis1=1, axis2=2) - 1.0).max() < 1e-14
            assert np.linalg.eigvalsh(B)[:, 0].min() >= -PSD_TOL
            assert np.isfinite(B).all()


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("method", ["euler", "ssprk3", "rk4"])
def test_explicit_methods_keep_trace_and_psd_over_long_runs(d, method):
    """Substeps from the a-priori bound; strain ~ 100 in 40 calls."""
    rng = np.random.default_rng(9)
    A = random_fabrics(rng, 500, d)
    L = shear(d) + 0.5 * rng.normal(size=(500, d, d))
    n = math.ceil(2.5 / psd_safe_timestep(L, R02.lam, R02.psi).min())
    for _ in range(40):
        A = advance_fabric(A, L, 2.5, R02.lam, R02.psi, method=method, substeps=n)
    assert np.abs(np.trace(A, axis1=1, axis2=2) - 1.0).max() < 1e-14
    check_fabric(A, tol=PSD_TOL)


@pytest.mark.parametrize("d", [2, 3])
def test_a_priori_bound_keeps_euler_psd_from_the_cone_boundary(d):
    """The a-priori bound of the module docstring, checked on rank-1 (boundary) fabrics."""
    rng = np.random.default_rng(10)
    n = 4000
    A = random_fabrics(rng, n, d, rank=1)
    L = rng.normal(size=(n, d, d))
    for lam, psi in ((0.77, 0.31), (-0.5, 0.8), (0.99, 0.05)):
        h = psd_safe_timestep(L, lam, psi)
        assert np.all(h > 0) and np.all(np.isfinite(h))
        B = A + h[:, None, None] * fabric_rhs(A, L, lam, psi)
        assert np.linalg.eigvalsh(B)[:, 0].min() >= -1e-15
        # and the bound is not vacuous: twice the step breaks PSD somewhere
        B2 = A + 8 * h[:, None, None] * fabric_rhs(A, L, lam, psi)
        assert np.linalg.eigvalsh(B2)[:, 0].min() < 0


def test_explicit_step_that_leaves_the_cone_is_refused():
    A = np.zeros((3, 2, 2))
    A[:, 1, 1] = 1.0  # fully aligned across the flow, no diffusion
    L = np.array([[0.0, 1.0], [0.0, 0.0]])
    for method in ("euler", "ssprk3", "rk4"):
        h = 2.0 if method == "ssprk3" else 0.5
        with pytest.raises(FabricStepError, match="refused.*method='exp'"):
            advance_fabric(A, L, h, 0.77, 0.0, method=method)
    B = advance_fabric(A, L, 0.5, 0.77, 0.0, method="exp")  # exact: stays rank one
    check_fabric(B, tol=PSD_TOL)
    assert np.linalg.eigvalsh(B)[:, 0].max() < 1e-14


def test_spheres_keep_the_isotropic_fabric_exactly():
    """λ = 0 (r_g = 0): A = 1/2 is a fixed point, kept bit for bit by the explicit methods."""
    s = GrainShape(0.0)
    rng = np.random.default_rng(11)
    L = rng.normal(size=(1000, 2, 2))
    for method in ("euler", "ssprk3", "rk4"):
        for LL in (L, L[0]):
            A = advance_fabric(isotropic_fabric(2, 1000), LL, 0.1, s.lam, s.psi, method=method, substeps=7)
            assert np.array_equal(A, isotropic_fabric(2, 1000)), method
    A = advance_fabric(isotropic_fabric(2, 1000), L, 10.0, s.lam, s.psi, method="exp")
    assert np.abs(A - 0.5 * np.eye(2)).max() < 1e-15


# ----------------------------------------------------------------------------
# Steady fabric
# ----------------------------------------------------------------------------


@pytest.mark.parametrize("r_g,a11,a12", [(0.5, 0.8244, 0.1448), (0.2, 0.6881, 0.1204)])
def test_steady_fabric_2d_simple_shear_reference_values(r_g, a11, a12):
    s = GrainShape(r_g)
    A = steady_fabric(shear(2), s.lam, s.psi)
    assert abs(A[0, 0] - a11) < 1e-4 and abs(A[0, 1] - a12) < 1e-4
    np.testing.assert_allclose(np.abs(fabric_rhs(A, shear(2), s.lam, s.psi)).max(), 0.0, atol=1e-13)


def test_steady_fabric_eigenvalues_match_thesis_rg05():
    """Thesis section 3.4.2: eigenvalues 0.85 / 0.15 for r_g = 0.5."""
    ev = np.linalg.eigvalsh(steady_fabric(shear(2), R05.lam, R05.psi))
    np.testing.assert_allclose(ev, [0.145, 0.855], atol=1e-3)


@pytest.mark.parametrize("d", [2, 3])
def test_steady_fabric_is_the_long_time_limit_of_every_integrator(d):
    L = shear(d)
    Ass = steady_fabric(L, R05.lam, R05.psi)
    A0 = isotropic_fabric(d)
    assert np.abs(advance_fabric(A0, L, 200.0, R05.lam, R05.psi, method="exp") - Ass).max() < 1e-12
    for method, n in (("euler", 8000), ("ssprk3", 800), ("rk4", 800)):
        A = advance_fabric(A0, L, 80.0, R05.lam, R05.psi, method=method, substeps=n)
        assert np.abs(A - Ass).max() < 1e-9, method


def test_steady_fabric_batch_rate_independence_mirror_rest_and_newton():
    L = shear(3)
    W = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    batch = np.stack([L, 5.0 * L, -L, np.zeros((3, 3)), W, 0.5 * (L + L.T)])
    res = steady_fabric(batch, R05.lam, R05.psi, full_output=True)
    A = res.A
    np.testing.assert_allclose(A[1], A[0], atol=1e-14)  # rate-independent
    P = np.diag([1.0, -1.0, 1.0])  # x2 -> -x2 maps shear to reversed shear
    np.testing.assert_allclose(A[2], P @ A[0] @ P, atol=1e-14)
    np.testing.assert_array_equal(A[3], np.eye(3) / 3)  # at rest
    np.testing.assert_array_equal(A[4], np.eye(3) / 3)  # rigid rotation: D = 0
    assert res.at_rest.tolist() == [False, False, False, True, True, False]
    assert res.stable[[0, 1, 2, 5]].all()
    assert (res.jacobian_eigenvalues[0].real < 0).all()
    np.testing.assert_allclose(res.jacobian_eigenvalues[1], 5.0 * res.jacobian_eigenvalues[0], rtol=1e-10)
    # Newton from a poor guess converges to the same state
    A_newton = steady_fabric(L, R05.lam, R05.psi, A0=np.diag([0.2, 0.5, 0.3]))
    np.testing.assert_allclose(A_newton, A[0], atol=1e-13)
    check_fabric(A, tol=PSD_TOL)


def test_steady_fabric_newton_on_a_batch_whose_points_converge_at_different_iterations():
    """Points already converged drop out of Newton; the others keep their own Jacobians.

    Regression: the Jacobian was built from every point's operator but applied to the
    unconverged subset only (a shape error once the first point converged).
    """
    L = shear(3)
    exact = steady_fabric(L, R05.lam, R05.psi)
    batch = np.stack([L, 2.0 * L, -L])
    A0 = np.stack([exact, np.diag([0.2, 0.5, 0.3]), np.diag([0.6, 0.1, 0.3])])
    A = steady_fabric(batch, R05.lam, R05.psi, A0=A0)
    P = np.diag([1.0, -1.0, 1.0])
    np.testing.assert_allclose(A[0], exact, atol=1e-14)
    np.testing.assert_allclose(A[1], exact, atol=1e-13)
    np.testing.assert_allclose(A[2], P @ exact @ P, atol=1e-13)


def test_steady_fabric_without_diffusion_has_no_stable_state():
    """ψ = 0, |λ| < 1: Jeffery orbits, no attracting steady fabric."""
    with pytest.raises(FabricSteadyStateError, match="not asymptotically stable"):
        steady_fabric(shear(2), 0.5, 0.0)
    res = steady_fabric(shear(2), 0.5, 0.0, check_stability=False, full_output=True)
    assert not res.stable[0]


def test_steady_fabric_planar_extension_aligns_with_stretching():
    L = np.diag([1.0, -1.0])
    A = steady_fabric(L, R05.lam, R05.psi)
    assert A[0, 0] > 0.5 and abs(A[0, 1]) < 1e-14


# ----------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------


def test_check_fabric_reports_each_kind_of_problem():
    good = isotropic_fabric(2, 3)
    check_fabric(good)
    bad = good.copy()
    bad[1] = [[1.2, 0.0], [0.0, -0.2]]
    with pytest.raises(FabricError, match="not positive semi-definite .*point 1"):
        check_fabric(bad)
    bad = good.copy()
    bad[2, 0, 0] = 0.7
    with pytest.raises(FabricError, match="tr A != 1"):
        check_fabric(bad)
    bad = good.copy()
    bad[0, 0, 1] = 0.1
    with pytest.raises(FabricError, match="not symmetric"):
        check_fabric(bad)
    bad = good.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(FabricError, match="non-finite"):
        check_fabric(bad)


def test_invalid_arguments_are_rejected_clearly():
    A, L = isotropic_fabric(2, 4), shear(2)
    with pytest.raises(FabricError, match="method"):
        advance_fabric(A, L, 0.1, 0.5, 0.5, method="rk45")
    with pytest.raises(FabricError, match="substeps"):
        advance_fabric(A, L, 0.1, 0.5, 0.5, substeps=0)
    with pytest.raises(FabricError, match="dt"):
        advance_fabric(A, L, -0.1, 0.5, 0.5)
    with pytest.raises(FabricError, match="2x2 but L is 3x3"):
        advance_fabric(A, shear(3), 0.1, 0.5, 0.5)
    with pytest.raises(FabricError, match="holds 4 points but L holds 3"):
        advance_fabric(A, np.stack([L] * 3), 0.1, 0.5, 0.5)
    with pytest.raises(FabricError, match="non-finite"):
        advance_fabric(A, np.full((2, 2), np.nan), 0.1, 0.5, 0.5)
    assert np.array_equal(advance_fabric(A, L, 0.0, 0.5, 0.5), A)
    bad = A.copy()
    bad[2, 0, 1] = bad[2, 1, 0] = np.nan
    for method in FABRIC_METHODS:  # a corrupt input is not passed on silently
        with pytest.raises(FabricStepError, match="point 2"):
            advance_fabric(bad, L, 0.01, 0.5, 0.5, method=method)


@pytest.mark.parametrize("d", [2, 3])
def test_project_psd_clips_negative_eigenvalues_and_keeps_fabrics(d):
    """Unit-trace eigenvalues (0.7 + e, 0.3, -e) (2-D: (1 + e, -e)) become (0.7 + e, 0.3, 0)/(1 + e)
    on the same eigenvectors; a fabric is left unchanged to round-off."""
    rng = np.random.default_rng(21)
    Q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    e = 1e-9
    w = np.array([0.7 + e, 0.3, -e]) if d == 3 else np.array([1.0 + e, -e])
    A = Q @ np.diag(w) @ Q.T
    assert np.linalg.eigvalsh(A)[0] < -PSD_TOL
    P = project_psd(A[None])[0]
    check_fabric(P, tol=1e-14)
    np.testing.assert_allclose(P, Q @ np.diag(np.maximum(w, 0.0) / (1.0 + e)) @ Q.T, atol=1e-15)
    F = random_fabrics(rng, 20, d)
    np.testing.assert_allclose(project_psd(F), F, atol=2e-15)

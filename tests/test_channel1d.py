"""The 1-D channel reference (granular_fem.channel1d) and the thesis's FD scheme (verification.thesis_fd).

Verification against independent results: the 0-D model (granular_fem.homogeneous)
for the homogeneous linear start, hand formulas for spheres, the steady fabric
of reference/README.md, observed grid-convergence orders, and the von Neumann
step limit of the explicit scheme.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from granular_fem.channel1d import (
    ChannelBreakdownError,
    ChannelConfig,
    band_width,
    channel_stress,
    run_channel,
    thesis_channel_law,
    wall_pressure,
)
from granular_fem.fabric import fabric_rhs, steady_fabric
from granular_fem.friction import ConstantFriction, JopFriction, PowerLawFriction
from granular_fem.homogeneous import HomogeneousConfig, ShearReversal, SimpleShear, run_homogeneous
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, deviatoric_stress
from granular_fem.verification import thesis_fd

P_WALL = 0.1
GAMMA_DOT = -2.0  # (V_top - V_bottom)/H of the thesis's walls, H = 1
POWER = PowerLawFriction(0.4, 1.0, 1.0)  # well-posed rate dependence for the from-rest runs


def homogeneous(law, shape, t_end, n, flow=None):
    """The 0-D model (its exact exponential fabric update) on the channel's output grid."""
    flow = SimpleShear(GAMMA_DOT) if flow is None else flow
    cfg = HomogeneousConfig(
        law, shape.fabric_model(), flow, t_end=t_end, dt=t_end / (n - 1), wall_pressure=P_WALL
    )
    return run_homogeneous(cfg)


# --- (a) linear start = homogeneous flow = 0-D model -------------------------------------------


@pytest.mark.parametrize("weight", ["unit", "rate"])
@pytest.mark.parametrize("r_g", [0.2, 0.5])
def test_linear_start_equals_0d_model(r_g, weight):
    law, shape = thesis_channel_law(r_g, weight)
    # 16 cells: with the "rate" weight, round-off grows at the grid scale on fine grids (see below)
    cfg = ChannelConfig(law, shape.fabric_model(), t_end=2.0, n_cells=16, n_output=41, rtol=1e-10, atol=1e-12)
    res = run_channel(cfg)
    ref = homogeneous(law, shape, 2.0, 41)
    np.testing.assert_allclose(res.t, ref.t, atol=1e-12)
    np.testing.assert_allclose(res.T12_bottom, ref.T[:, 0, 1], rtol=0, atol=2e-8 * P_WALL)
    np.testing.assert_allclose(res.T12_top, ref.T[:, 0, 1], rtol=0, atol=2e-8 * P_WALL)
    np.testing.assert_allclose(res.A, np.broadcast_to(ref.A[:, None], res.A.shape), rtol=0, atol=2e-8)
    np.testing.assert_allclose(res.p, np.broadcast_to(ref.p[:, None], res.p.shape), rtol=1e-8)
    np.testing.assert_allclose(res.v, np.broadcast_to(res.v[:1], res.v.shape), atol=1e-12)  # stays linear
    assert res.fabric_spread.max() < 1e-12
    # the history is not trivial: the fabric-softening dip of MODEL.md section 7
    ratio = res.wall_stress_ratio
    # non-monotonic: falls while the grains align, then rises; milder for r_g = 0.2
    # (thesis section 3.4; dips of 0.012 and 0.017 for r_g = 0.2, 0.07-0.1 for r_g = 0.5)
    dip = 0.03 if r_g == 0.5 else 0.005
    assert ratio.min() < ratio[0] - dip and ratio[-1] > ratio.min() + dip


def test_field_reversal_equals_0d_reversal():
    law, shape = thesis_channel_law(0.5, "unit")
    cfg = ChannelConfig(
        law,
        shape.fabric_model(),
        t_end=4.0,
        t_reversal=2.0,
        reversal_mode="field",
        n_cells=8,
        n_output=41,
        rtol=1e-10,
        atol=1e-12,
    )
    res = run_channel(cfg)
    ref = homogeneous(law, shape, 4.0, 41, ShearReversal(GAMMA_DOT, reversal_time=2.0))
    after = res.t > 2.0  # at t = 2 the channel reports the state before, the 0-D model after
    np.testing.assert_allclose(res.T12_wall[after], ref.T[:, 0, 1][ref.t > 2.0], atol=2e-8 * P_WALL)
    np.testing.assert_allclose(res.A[after][:, 0], ref.A[ref.t > 2.0], atol=2e-8)
    assert res.T12_wall[-1] > 0 > res.T12_wall[0]
    assert np.all(res.v[-1] == -res.v[0])


def test_momentum_balance_with_the_wall_tractions():
    """d/dt ∫ ρ v1 dy = T12(H) - T12(0): the wall stresses are the tractions the walls exert."""
    law, shape = thesis_channel_law(0.5, "unit", friction=POWER, d_g=0.1, delta=1e-3)
    cfg = ChannelConfig(
        law,
        shape.fabric_model(),
        t_end=0.5,
        n_cells=20,
        v_top=-0.5,
        perturbation=0.05,
        n_output=501,
        rtol=1e-10,
        atol=1e-12,
    )
    res = run_channel(cfg)
    momentum = cfg.rho * cfg.h * res.v[:, 1:-1].sum(axis=1)  # node control volumes of width h
    impulse = cumulative_trapezoid(res.T12_top - res.T12_bottom, res.t, initial=0.0)
    assert abs(momentum[-1] - momentum[0]) > 1e-3
    np.testing.assert_allclose(momentum - momentum[0], impulse, rtol=0, atol=1e-7)


# --- (b) spheres: A = 1/2 exactly, T12 = μ P_wall ---------------------------------------------


@pytest.mark.parametrize("start", ["linear", "rest"])
def test_spheres_keep_isotropic_fabric_and_T12_equals_mu_P(start):
    law, shape = thesis_channel_law(0.0, "unit")
    assert shape.lam == 0.0 and law.is_isotropic
    cfg = ChannelConfig(
        law, shape.fabric_model(), t_end=1.0, n_cells=20, start=start, n_output=11, method="BDF"
    )
    res = run_channel(cfg)
    assert np.all(res.A == 0.5 * np.eye(2))  # exactly: RHS(1/2) = 0 for λ = 0
    # isotropic law in simple shear: τ22 = 0, so p = P_wall, and T12 = sqrt(2) μ p N12 (→ -μ P_wall)
    np.testing.assert_allclose(res.p, P_WALL, rtol=1e-15)
    gd = res.gamma_dot[1:]
    n12 = 0.5 * gd / np.sqrt(0.5 * gd**2 + law.delta**2)  # N12 = (γ̇/2)/|D|_δ
    np.testing.assert_allclose(res.T12[1:], math.sqrt(2) * 0.4 * P_WALL * n12, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.T12_wall[1:], -0.4 * P_WALL, rtol=1e-9)


# --- (c) steady fabric ------------------------------------------------------------------------


@pytest.mark.parametrize(("r_g", "A11", "A12"), [(0.5, 0.8244, 0.1448), (0.2, 0.6881, 0.1204)])
def test_steady_fabric_from_the_linear_start(r_g, A11, A12):
    law, shape = thesis_channel_law(r_g, "unit")
    res = run_channel(ChannelConfig(law, shape.fabric_model(), t_end=12.0, n_cells=4, n_output=25))
    A = res.A[-1]
    # the thesis's walls shear with ∂v1/∂y < 0, so A12 < 0 (the reference value is for γ̇ > 0)
    np.testing.assert_allclose(A[:, 0, 0], A11, atol=1e-4)
    np.testing.assert_allclose(A[:, 0, 1], -A12, atol=1e-4)
    np.testing.assert_allclose(
        A[0], steady_fabric(np.array([[0.0, GAMMA_DOT], [0.0, 0.0]]), shape.lam, shape.psi), atol=2e-6
    )
    assert res.dissipation_min.min() > 0.0


def test_reversed_walls_flip_the_steady_fabric():
    law, shape = thesis_channel_law(0.5, "unit")
    cfg = ChannelConfig(
        law, shape.fabric_model(), t_end=24.0, t_reversal=12.0, reversal_mode="field", n_cells=4, n_output=25
    )
    A = run_channel(cfg).A[-1, 0]
    assert A[0, 0] == pytest.approx(0.8244, abs=1e-4) and A[0, 1] == pytest.approx(+0.1448, abs=1e-4)


# --- the pointwise constitutive solve ---------------------------------------------------------


@pytest.mark.parametrize("friction", [ConstantFriction(0.4), POWER, JopFriction(0.38, 0.64, 0.3)])
@pytest.mark.parametrize("weight", ["unit", "rate"])
def test_confined_pressure_gives_T22_minus_P_wall(friction, weight):
    law, _ = thesis_channel_law(0.5, weight, friction=friction, d_g=0.1)
    rng = np.random.default_rng(1)
    n = 40
    L = np.zeros((n, 2, 2))
    L[:, 0, 1] = rng.uniform(-3, 3, n)
    th = rng.uniform(0, np.pi, n)
    s = rng.uniform(0, 0.7, n)
    e = np.stack([np.cos(th), np.sin(th)], axis=1)
    A = 0.5 * (1 - s)[:, None, None] * np.eye(2) + s[:, None, None] * e[:, :, None] * e[:, None, :]
    p, T12 = channel_stress(law, L, A, P_WALL)
    tau = deviatoric_stress(law, L, A, p)
    np.testing.assert_allclose(-p + tau[:, 1, 1], -P_WALL, rtol=1e-12)
    np.testing.assert_allclose(T12, tau[:, 0, 1], rtol=1e-12)
    np.testing.assert_allclose(wall_pressure(law, L, A, P_WALL), p, rtol=1e-12)


# --- the rate weight: ill-posed at fixed T22 early on, and no confined pressure at high rates --


def test_rate_weight_grows_grid_scale_noise_and_unit_does_not():
    """MODEL.md 7: with "rate", ∂τ12/∂γ̇|_T22 < 0 for strains ~0.3-2.2: backward diffusion."""
    out = {}
    for weight in ("unit", "rate"):
        law, shape = thesis_channel_law(0.5, weight)
        cfg = ChannelConfig(
            law, shape.fabric_model(), t_end=1.0, n_cells=32, n_output=11, perturbation=1e-10, max_step=0.01
        )
        res = run_channel(cfg)
        out[weight] = np.abs(res.v - res.v[0]).max(axis=1)
    assert out["unit"].max() < 1e-8
    assert out["rate"].max() > 1e-6 and out["rate"].max() > 100 * out["unit"].max()


def test_rate_weight_from_rest_has_no_confined_pressure():
    law, shape = thesis_channel_law(0.5, "rate")
    with pytest.raises(ChannelBreakdownError, match="no positive pressure"):
        run_channel(
            ChannelConfig(law, shape.fabric_model(), t_end=1.0, n_cells=20, start="rest", method="BDF")
        )


# --- from rest with constant μ: degenerate, localised in the wall cells ------------------------


def test_constant_mu_from_rest_localises_in_the_wall_cells():
    law, shape = thesis_channel_law(0.0, "unit")
    widths = []
    for N in (20, 40):
        res = run_channel(
            ChannelConfig(law, shape.fabric_model(), t_end=1.0, n_cells=N, start="rest", method="BDF")
        )
        widths.append(band_width(res))
        gd = np.abs(res.gamma_dot[-1])
        assert gd[0] > 0.9 * N and gd[-1] > 0.9 * N  # the wall velocity jump sits in one cell
        assert np.abs(res.v[-1, 2:-2]).max() < 1e-2  # the interior stays (nearly) at rest
    np.testing.assert_allclose(widths, [2 / 20, 2 / 40])  # band = 2h: no grid convergence
    # not unique: the linear profile is steady too, with the same wall stress
    lin = run_channel(ChannelConfig(law, shape.fabric_model(), t_end=1.0, n_cells=40))
    np.testing.assert_allclose(lin.T12_wall[-1], res.T12_wall[-1], rtol=1e-9)
    assert np.abs(lin.v[-1] - res.v[-1]).max() > 0.4


# --- (d) from rest, rate-dependent μ(I): well-posed, second-order grid convergence ------------


def test_grid_convergence_from_rest_power_law():
    law, shape = thesis_channel_law(0.5, "unit", friction=POWER, d_g=0.1, delta=1e-3)
    out = {}
    for N in (20, 40, 80):
        cfg = ChannelConfig(
            law, shape.fabric_model(), t_end=0.5, n_cells=N, start="rest", n_output=3, rtol=1e-8, atol=1e-10
        )
        res = run_channel(cfg)
        k = N // 5  # node y = 0.2
        A_mid = 0.5 * (res.A[-1, N // 2 - 1] + res.A[-1, N // 2])  # cell-centre average at y = 0.5
        out[N] = (res.wall_stress_ratio[-1], res.v[-1, k], A_mid[0, 0])
        assert band_width(res) >= 0.5
    q = np.array([out[N] for N in (20, 40, 80)])
    d1, d2 = q[0] - q[1], q[1] - q[2]
    order = np.log2(np.abs(d1 / d2))
    assert np.all(order > 1.8), order
    assert np.all(np.abs(d2) < 3e-3)


def test_integrators_agree():
    law, shape = thesis_channel_law(0.5, "unit", friction=POWER, d_g=0.1, delta=1e-3)
    runs = [
        run_channel(
            ChannelConfig(
                law, shape.fabric_model(), t_end=0.2, n_cells=10, start="rest", n_output=3, method=m
            )
        )
        for m in ("LSODA", "Radau", "BDF")
    ]
    for r in runs[1:]:
        np.testing.assert_allclose(r.v, runs[0].v, atol=2e-6)
        np.testing.assert_allclose(r.T12_wall, runs[0].T12_wall, rtol=2e-6)
        np.testing.assert_allclose(r.A, runs[0].A, atol=2e-6)


# --- (e) the thesis's FD scheme ----------------------------------------------------------------


def test_fd_components_equal_the_library():
    rng = np.random.default_rng(2)
    n = 30
    g = rng.uniform(-3, 3, n)
    th = rng.uniform(0, np.pi, n)
    s = rng.uniform(0, 0.8, n)
    e = np.stack([np.cos(th), np.sin(th)], axis=1)
    A = 0.5 * (1 - s)[:, None, None] * np.eye(2) + s[:, None, None] * e[:, :, None] * e[:, None, :]
    L = np.zeros((n, 2, 2))
    L[:, 0, 1] = g
    shape = GrainShape(0.5)
    d11, d22, d12 = thesis_fd.fabric_rhs_components(
        g, A[:, 0, 0], A[:, 1, 1], A[:, 0, 1], shape.lam, shape.psi
    )
    ref = fabric_rhs(A, L, shape.lam, shape.psi)
    np.testing.assert_allclose(np.stack([d11, d22, d12], 1), ref[:, [0, 1, 0], [0, 1, 1]], atol=1e-14)
    for weight in ("unit", "rate"):
        law = StressLaw.thesis_2d(ConstantFriction(1.0), 2.8, -0.26, nu_weight=weight, gamma_dot_ref=0.7)
        S12, S22, _ = thesis_fd.shear_stress_factors(law, g, A[:, 0, 0], A[:, 1, 1], A[:, 0, 1])
        tau = deviatoric_stress(law, L, A, 1.0)
        np.testing.assert_allclose(S12, tau[:, 0, 1], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(S22, tau[:, 1, 1], rtol=1e-13, atol=1e-15)
    y = np.linspace(0, 2, 11)
    # second order: exact for quadratics, the one-sided ends included (thesis 3.41-3.43, corrected)
    np.testing.assert_allclose(thesis_fd.first_derivative(3 * y**2 - y, 0.2), 6 * y - 1, atol=1e-12)


def test_fd_matches_reference_at_first_order_in_dt():
    law, shape = thesis_channel_law(0.5, "unit")
    ref = run_channel(
        ChannelConfig(law, shape.fabric_model(), t_end=3.0, n_cells=8, n_output=601, rtol=1e-11, atol=1e-13)
    )
    errs = []
    for dt in (0.02, 0.01, 0.005):
        for flux in ("product", "conservative"):
            fd = thesis_fd.run_thesis_fd(thesis_fd.FDConfig(law, shape, 20, dt, 3.0, flux_form=flux))
            assert fd.stable and fd.homogeneity < 1e-12
            err = np.max(np.abs(np.interp(fd.t, ref.t, ref.T12_wall) - fd.T12_wall)) / P_WALL
            if flux == "product":
                errs.append(err)
            np.testing.assert_allclose(fd.A[:, 0, 0], fd.A[0, 0, 0], atol=1e-13)
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])
    assert np.all(np.abs(orders - 1.0) < 0.1), orders  # explicit Euler: first order
    assert errs[-1] < 1e-3


def _kappa(law, gamma_dot=GAMMA_DOT):
    """Tangent viscosity ∂T12/∂γ̇ at fixed A = 1/2 and fixed -T22 = P_wall (central difference)."""
    A = np.eye(2)[None] / 2
    out = []
    for g in (gamma_dot * (1 + 1e-6), gamma_dot * (1 - 1e-6)):
        L = np.zeros((1, 2, 2))
        L[0, 0, 1] = g
        out.append(channel_stress(law, L, A, P_WALL)[1][0])
    return (out[0] - out[1]) / (2e-6 * gamma_dot)


def _euler_step_limit(N: int, kappa: float, rho: float = 1.0) -> float:
    """Largest Δt with |1 + Δt κ λ/ρ| ≤ 1 for every eigenvalue λ of the scheme's linearised operator.

    The operator is D1∘D1 on the interior nodes, D1 the thesis's differences
    (central inside, one-sided second order at the walls), walls fixed.
    """
    h = 1.0 / N
    D = np.zeros((N + 1, N + 1))
    i = np.arange(1, N)
    D[i, i - 1], D[i, i + 1] = -1.0, 1.0
    D[0, :3] = [-3.0, 4.0, -1.0]
    D[N, -3:] = [1.0, -4.0, 3.0]
    D /= 2.0 * h
    lam = np.linalg.eigvals((D @ D)[1:-1, 1:-1])
    assert np.all(lam.real < 0) and np.abs(lam.imag).max() < 1e-8 * np.abs(lam).max()
    return 2.0 * rho / (kappa * np.abs(lam).max())


def test_fd_blows_up_beyond_its_linear_step_limit():
    """Explicit Euler on the wide central stencil: Δt ≤ 2ρ/(κ max|λ|) = 1.5 ρ h²/κ with the wall closures."""
    law, shape = thesis_channel_law(0.0, "unit", friction=POWER, d_g=0.1)
    N = 20
    dt_lin = _euler_step_limit(N, _kappa(law))
    assert dt_lin == pytest.approx(1.5 / (N * N * _kappa(law)), rel=2e-3)  # max|λ| = 4/(3h²)
    base = thesis_fd.FDConfig(law, shape, N, dt=dt_lin, t_end=20.0, perturbation=1e-4)
    ok = thesis_fd.run_thesis_fd(replace(base, dt=0.9 * dt_lin))
    assert ok.stable and ok.homogeneity < 2e-4
    bad = thesis_fd.run_thesis_fd(replace(base, dt=1.1 * dt_lin))
    assert not bad.stable and "exceeds" in bad.reason
    dt_max, _ = thesis_fd.largest_stable_step(replace(base, t_end=3.0), rel_tol=0.01)
    assert 0.97 * dt_lin <= dt_max <= 1.1 * dt_lin


# --- configuration ----------------------------------------------------------------------------


def test_config_validation():
    law, shape = thesis_channel_law(0.5)
    good = ChannelConfig(law, shape.fabric_model(), t_end=1.0)
    for bad in (
        {"t_end": 0.0},
        {"n_cells": 1},
        {"n_cells": 2.5},
        {"start": "resting"},
        {"t_reversal": 1.5},
        {"reversal_mode": "wall"},
        {"method": "RK45"},
        {"p_wall": -0.1},
        {"perturbation": -1.0},
        {"A0": np.eye(2)},
        {"law": "thesis"},
    ):
        with pytest.raises(ValueError):
            replace(good, **bad)
    with pytest.raises(ValueError):
        thesis_fd.FDConfig(law, shape, 2, 0.1, 1.0)


@pytest.mark.parametrize(
    "bad",
    [
        {"start": "resting"},
        {"t_reversal": 1.5},
        {"reversal_mode": "wall"},
        {"p_wall": -0.1},
        {"height": 0.0},
        {"v_top": math.nan},
        {"perturbation": -1.0},
    ],
)
def test_both_references_refuse_the_same_channel_settings(bad):
    law, shape = thesis_channel_law(0.5)
    (name,) = bad
    for good in (
        ChannelConfig(law, shape.fabric_model(), t_end=1.0),
        thesis_fd.FDConfig(law, shape, 8, 0.1, 1.0),
    ):
        with pytest.raises(ValueError, match=f"{type(good).__name__}: {name}"):
            replace(good, **bad)


def test_reversal_defaults_differ_by_reference():
    law, shape = thesis_channel_law(0.5)
    assert ChannelConfig(law, shape.fabric_model(), t_end=1.0).reversal_mode == "walls"
    assert thesis_fd.FDConfig(law, shape, 8, 0.1, 1.0).reversal_mode == "field"

"""The exact dissipation region of the stress law, against sampling and direct minimisation.

The closed forms of :mod:`granular_fem.stress` (``dissipation_margin``,
``dissipation_region``, ``eta_min_at_fabric``) are checked here without using
their derivation: the reference is ``dissipation_density`` itself, sampled over
2×10⁵ fabric/flow pairs and minimised directly over the flow direction and a
rank-one fabric (the minimum of a function linear in A over unit-trace PSD A is
at a rank-one A).
"""

import math
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

from granular_fem.friction import ConstantFriction
from granular_fem.stress import (
    ETA_MIN,
    NonDissipativeWarning,
    StressLaw,
    dissipation_density,
    dissipation_margin,
    dissipation_region,
    eta_min_at_fabric,
    is_dissipative,
)

MU = ConstantFriction(0.4)
N_SAMPLES = 200_000


def _law(eta, nu, nu_weight="unit", **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonDissipativeWarning)
        return StressLaw(MU, phi=1.0, eta=eta, nu=nu, nu_weight=nu_weight, allow_non_dissipative=True, **kw)


def _traceless_unit(v, d):
    """A traceless symmetric unit tensor from d(d+1)/2 - 1 numbers (the last diagonal closes the trace)."""
    v = np.atleast_2d(v)
    N = np.zeros(v.shape[:-1] + (d, d))
    if d == 3:
        N[..., 0, 0], N[..., 1, 1] = v[..., 0], v[..., 1]
        N[..., 2, 2] = -v[..., 0] - v[..., 1]
        for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
            N[..., i, j] = N[..., j, i] = v[..., 2 + k]
    else:
        N[..., 0, 0], N[..., 1, 1] = v[..., 0], -v[..., 0]
        N[..., 0, 1] = N[..., 1, 0] = v[..., 1]
    return N / np.sqrt(np.einsum("...ij,...ij->...", N, N))[..., None, None]


def _normalised_density(law, L, A):
    """T:D / (c p μ φ |D|²/|D|_δ) = F of the stress module, computed from dissipation_density."""
    D = 0.5 * (L + np.swapaxes(L, -1, -2))
    nD2 = np.einsum("...ij,...ij->...", D, D)
    Dd = np.sqrt(nD2 + law.delta**2)
    return dissipation_density(law, L, A, 1.0) / (law.c * law.phi * 0.4 * nD2 / Dd)


def _samples(d, rng, n=N_SAMPLES):
    """n random (L, A): traceless L (with spin), A unit-trace PSD; a third of the fabrics rank one."""
    L = rng.normal(size=(n, d, d))
    L -= np.trace(L, axis1=1, axis2=2)[:, None, None] * np.eye(d) / d
    M = rng.normal(size=(n, d, d))
    M[: n // 3, :, 1:] = 0.0
    A = M @ np.swapaxes(M, 1, 2)
    A /= np.trace(A, axis1=1, axis2=2)[:, None, None]
    return L, A


def _direct_min(law, d, rng, starts=5):
    """min over flow direction and rank-one fabric n nᵀ of F, by BFGS from several starts."""
    k = d * (d + 1) // 2 - 1

    def f(z):
        N = _traceless_unit(z[:k], d)[0]
        n = z[k:] / np.linalg.norm(z[k:])
        return float(_normalised_density(law, N, np.outer(n, n)))

    best = math.inf
    for _ in range(starts):
        r = minimize(f, rng.normal(size=k + d), method="BFGS", options={"gtol": 1e-9})
        best = min(best, r.fun)
    return best


CASES_3D = [
    (-0.75, 0.0),
    (-0.9, 0.0),
    (-0.5, 0.4),
    (0.0, 1.0),
    (0.3, -1.5),
    (0.75, math.sqrt(6.0)),
    (1.5, 3.0),
    (2.0, 4.5),
]
CASES_2D = [
    (-1.0, 0.0),
    (-1.2, 0.0),
    (-0.4, 0.5),
    (0.2, -1.9),
    (-(2.0 - math.sqrt(2.0)), -(2.0 - math.sqrt(2.0))),
]


@pytest.mark.parametrize("d, cases", [(3, CASES_3D), (2, CASES_2D)])
def test_margin_bounds_every_sample_and_is_attained(d, cases):
    """Every sampled F is ≥ the closed-form margin, and the direct minimum equals it."""
    rng = np.random.default_rng(3 + d)
    L, A = _samples(d, rng)
    for eta, nu in cases:
        law = _law(eta, nu, delta=1e-12)
        margin = dissipation_margin(eta, nu, d)
        sampled = _normalised_density(law, L, A)
        assert sampled.min() >= margin - 1e-12, (eta, nu)
        assert _direct_min(law, d, rng) == pytest.approx(margin, abs=1e-7), (eta, nu)


def test_sampled_minimum_approaches_the_margin():
    """The samples alone come close to the margin (they are not all far above it)."""
    rng = np.random.default_rng(11)
    L, A = _samples(3, rng)
    for eta, nu in CASES_3D:
        gap = _normalised_density(_law(eta, nu, delta=1e-12), L, A).min() - dissipation_margin(eta, nu, 3)
        assert 0.0 <= gap < 0.05, (eta, nu, gap)


def test_region_closed_forms():
    """η_min and ν_max of the issue: 3-D |ν| ≤ √(3/2)(1 + 4η/3) to η = 3/4, ν² ≤ 8η beyond; 2-D √2(1 + η)."""
    r3, r2 = dissipation_region(3), dissipation_region(2)
    assert (ETA_MIN[3], ETA_MIN[2], r3.eta_min, r2.eta_min) == (-0.75, -1.0, -0.75, -1.0)
    for eta in (-0.75, -0.3, 0.0, 0.5, 0.75):
        assert r3.nu_max(eta) == pytest.approx(math.sqrt(1.5) * (1 + 4 * eta / 3), abs=1e-15)
    for eta in (0.75, 1.0, 3.0):
        assert r3.nu_max(eta) == pytest.approx(math.sqrt(8 * eta), rel=1e-15)
    for eta in (-1.0, -0.2, 0.0, 2.0):
        assert r2.nu_max(eta) == pytest.approx(math.sqrt(2) * (1 + eta), abs=1e-15)
    assert math.isnan(r3.nu_max(-0.8))
    # on the boundary the margin is 0, just outside it is negative (both dimensions, both signs of ν)
    for r, etas in ((r3, (-0.75, -0.2, 0.4, 0.75, 1.2, 4.0)), (r2, (-1.0, -0.5, 0.0, 1.5))):
        for eta in etas:
            for s in (1.0, -1.0):
                nu = s * r.nu_max(eta)
                assert dissipation_margin(eta, nu, r.d) == pytest.approx(0.0, abs=1e-14)
                assert r.contains(eta, nu, tol=1e-14) and not r.contains(eta, nu * (1 + 1e-6) + s * 1e-9)
    # the thesis's 2-D law ν = η ("unit"): η ≥ -(2 - √2)
    eta = -(2.0 - math.sqrt(2.0))
    assert is_dissipative(eta + 1e-12, eta + 1e-12, d=2) and not is_dissipative(eta - 1e-9, eta - 1e-9, d=2)


@pytest.mark.parametrize("d", [2, 3])
def test_eta_bound_is_exact_by_direct_minimisation(d):
    """ν = 0: T:D ≥ 0 everywhere at η = ETA_MIN[d], and some flow and fabric give T:D < 0 just below it."""
    rng = np.random.default_rng(20 + d)
    eta = ETA_MIN[d]
    assert _direct_min(_law(eta, 0.0, delta=1e-12), d, rng) >= -1e-9
    assert _direct_min(_law(eta - 0.01, 0.0, delta=1e-12), d, rng) < -1e-3
    # the thesis's bound -1/2 is not the exact one: η = -0.7 dissipates for every A and N in 3-D
    assert is_dissipative(-0.7, d=3) and _direct_min(_law(-0.7, 0.0, delta=1e-12), 3, rng) > 0.0


def test_rate_weight_has_no_admissible_nu():
    """ "rate": ω = |D|_δ/γ̇_ref grows with the rate, so any ν ≠ 0 dissipates negatively at some rate."""
    region = dissipation_region(3, "rate")
    assert region.contains(0.0, 0.0) and not region.contains(0.0, 1e-3)
    assert not is_dissipative(0.0, 1e-3, d=3, nu_weight="rate") and is_dissipative(0.0, 1e-3, d=3)
    law = _law(0.0, 1e-3, "rate", gamma_dot_ref=1.0, delta=1e-12)
    A = np.diag([0.0, 0.0, 1.0])  # aligned with the compression axis of N̂ = diag(1, 1, -2)/√6
    N = np.diag([1.0, 1.0, -2.0]) / math.sqrt(6.0)
    low, high = (float(_normalised_density(law, s * N, A)) for s in (1.0, 1e5))
    assert low > 0.0 > high
    # at a given rate the region is the unit one with that ω: 2-D 1 + η ≥ |ν| ω/√2
    omega = 1e5
    assert dissipation_margin(0.0, 1e-3, 2, omega) == pytest.approx(1.0 - 1e2 / math.sqrt(2.0))


@pytest.mark.parametrize("d", [2, 3])
def test_eta_min_at_fabric(d):
    """At a fixed fabric, η_min = -3/(2(1 + S_e)) (3-D) or -1 (2-D), by minimising over the flow only."""
    rng = np.random.default_rng(30 + d)
    k = d * (d + 1) // 2 - 1
    fabrics = [np.eye(d) / d, np.diag([1.0] + [0.0] * (d - 1))]
    for _ in range(4):
        M = rng.normal(size=(d, d))
        A = M @ M.T
        fabrics.append(A / np.trace(A))
    for A in fabrics:
        eta_min = eta_min_at_fabric(A)
        if d == 3:
            dev = A - np.eye(3) / 3
            assert eta_min == pytest.approx(
                -3.0 / (2.0 * (1.0 + math.sqrt(1.5) * np.linalg.norm(dev))), rel=1e-14
            )
        else:
            assert eta_min == -1.0
        for eta, sign in ((eta_min * (1 - 1e-3), 1.0), (eta_min * (1 + 1e-3), -1.0)):
            law = _law(eta, 0.0, delta=1e-12)
            best = min(
                minimize(
                    lambda z, law=law, A=A: float(_normalised_density(law, _traceless_unit(z, d)[0], A)),
                    rng.normal(size=k),
                    method="BFGS",
                    options={"gtol": 1e-10},
                ).fun
                for _ in range(8)
            )
            assert sign * best > 0.0, (A, eta, best)
    assert np.allclose(eta_min_at_fabric(np.stack(fabrics)), [eta_min_at_fabric(A) for A in fabrics])


def test_stress_law_uses_the_exact_region():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        StressLaw.thesis_3d(MU, 1.0, -0.75)  # on the bound: accepted silently
        StressLaw(MU, eta=-0.3, nu=0.6, dim=3)  # inside the 3-D unit region
        StressLaw.thesis_2d(MU, 1.0, -0.58)  # ν = η, inside the 2-D region (η ≥ -(2 - √2))
    with pytest.raises(ValueError, match="dissipation region"):
        StressLaw.thesis_3d(MU, 1.0, -0.76)
    with pytest.raises(ValueError, match="dissipation region"):
        StressLaw(MU, eta=-0.3, nu=0.9, dim=3)  # ν_max(-0.3) = 0.735
    with pytest.raises(ValueError, match="dissipation region"):
        StressLaw.thesis_2d(MU, 1.0, -0.6)
    with pytest.warns(NonDissipativeWarning, match="dissipation region"):
        StressLaw.thesis_3d(MU, 1.0, -0.9, allow_non_dissipative=True)

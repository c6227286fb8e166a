"""Verification of the fabric-model interface (granular_fem.fabric.model, granular_fem.fabric.rate_factor).

References used: the module functions of granular_fem.fabric (the model methods
must reproduce them bit for bit), Nadler's equation written out here with plain
matrix products and integrated by scipy's DOP853, and closed-form solutions of
a test model defined in this file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from granular_fem.backend import NUMPY
from granular_fem.channel1d import ChannelConfig, run_channel, thesis_channel_law
from granular_fem.fabric import (
    FABRIC_METHODS,
    FABRIC_MODELS,
    FabricModel,
    NadlerFabric,
    RateFactorFabric,
    advance_fabric,
    advance_fabric_components,
    fabric_model,
    fabric_rhs,
    isotropic_fabric,
    pack_fabric,
    steady_fabric,
)
from granular_fem.friction import ConstantFriction
from granular_fem.homogeneous import HomogeneousConfig, ShearReversal, SimpleShear, run_homogeneous
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, phi_from_thesis

R05 = GrainShape(0.5)
LAW = StressLaw.thesis_2d(ConstantFriction(0.4), phi=phi_from_thesis(4.01), eta=-0.26)


def random_fabrics(rng, n: int, d: int) -> np.ndarray:
    X = rng.normal(size=(n, d, d))
    A = X @ np.swapaxes(X, 1, 2) + 0.05 * np.eye(d)
    return A / np.einsum("nii->n", A)[:, None, None]


def random_gradients(rng, n: int, d: int) -> np.ndarray:
    L = rng.normal(size=(n, d, d))
    L[:, 0, 1] += 2.0
    return L


def nadler_by_hand(A, L, lam, psi):
    """Nadler's RHS (thesis eq. 2.9) with plain matrix products, independent of the package."""
    d = A.shape[0]
    D, W = 0.5 * (L + L.T), 0.5 * (L - L.T)
    nD = math.sqrt(float(np.sum(D * D)))
    return W @ A - A @ W + lam * (D @ A + A @ D - 2.0 * np.sum(A * D) * A) - psi * nD * (A - np.eye(d) / d)


def ivp(A0, L, t, rate):
    d = A0.shape[0]
    sol = solve_ivp(
        lambda _, y: rate(y.reshape(d, d), L).ravel(),
        (0.0, t),
        A0.ravel(),
        method="DOP853",
        rtol=1e-13,
        atol=1e-15,
    )
    assert sol.success
    return sol.y[:, -1].reshape(d, d)


# --- the registry and the constructors ----------------------------------------------------------


def test_registry_and_factory():
    assert FABRIC_MODELS["nadler"] is NadlerFabric
    assert FABRIC_MODELS["rate_factor"] is RateFactorFabric
    assert fabric_model("nadler", lam=0.3, psi=0.2) == NadlerFabric(0.3, 0.2)
    assert fabric_model("Rate-Factor", lam=0.3, psi=0.2, k=0.5) == RateFactorFabric(0.3, 0.2, 0.5)
    assert fabric_model("rate_factor", lam=0.3, psi=0.2).k == 1.0  # k has a default
    with pytest.raises(ValueError, match="unknown fabric model"):
        fabric_model("folgar_tucker", lam=0.3, psi=0.2)
    with pytest.raises(ValueError, match="missing: psi"):
        fabric_model("nadler", lam=0.3)
    with pytest.raises(ValueError, match="unknown: k"):
        fabric_model("nadler", lam=0.3, psi=0.2, k=1.0)
    with pytest.raises(TypeError):
        FabricModel()  # abstract


def test_from_shape_and_spheres():
    m = NadlerFabric.from_shape(R05)
    assert (m.lam, m.psi) == (R05.lam, R05.psi) and m.needs_fabric
    assert R05.fabric_model() == m
    assert m.name == "nadler"
    sphere = GrainShape(0.0).fabric_model()
    assert sphere.lam == 0.0 and sphere.psi == GrainShape(0.0).psi and not sphere.needs_fabric
    # overridden parameters are taken as given
    assert GrainShape(0.5, lam=0.2, psi=0.0).fabric_model() == NadlerFabric(0.2, 0.0)
    assert RateFactorFabric.from_shape(R05, k=0.4) == RateFactorFabric(R05.lam, R05.psi, 0.4)
    for bad in ({"lam": 1.5, "psi": 0.3}, {"lam": 0.5, "psi": -0.1}, {"lam": math.nan, "psi": 0.3}):
        with pytest.raises(ValueError):
            NadlerFabric(**bad)
    for k in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="k"):
            RateFactorFabric(0.5, 0.3, k)
    with pytest.raises(ValueError, match="GrainShape"):
        NadlerFabric.from_shape(0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.lam = 0.1


@pytest.mark.parametrize("d", [2, 3])
def test_needs_fabric_means_the_isotropic_fabric_is_steady_in_every_flow(d):
    """λ = 0: RHS(1/d, L) = 0 for every L; λ ≠ 0: some flow moves 1/d away."""
    rng = np.random.default_rng(4)
    L = random_gradients(rng, 50, d)
    iso = isotropic_fabric(d, 50)
    assert not NadlerFabric(0.0, 0.85).needs_fabric
    assert np.abs(NadlerFabric(0.0, 0.85).rhs(iso, L)).max() < 1e-15
    assert NadlerFabric(0.3, 0.85).needs_fabric
    assert np.abs(NadlerFabric(0.3, 0.85).rhs(iso, L)).max() > 0.1


# --- NadlerFabric is the module functions, bit for bit ------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_nadler_methods_equal_the_functions_bit_for_bit(d):
    rng = np.random.default_rng(7)
    m = R05.fabric_model()
    lam, psi = R05.lam, R05.psi
    A = random_fabrics(rng, 300, d)
    L = random_gradients(rng, 300, d)
    assert np.array_equal(m.rhs(A, L), fabric_rhs(A, L, lam, psi))
    assert np.array_equal(m.rhs(A, L, NUMPY, delta=0.1), fabric_rhs(A, L, lam, psi, delta=0.1))
    for method in FABRIC_METHODS:
        for dt, sub in ((0.01, 1), (0.05, 4), (3.0, 1)):
            if method != "exp" and dt > 1.0:
                continue  # beyond the explicit methods' PSD bound: refused by both alike
            ref = advance_fabric(A, L, dt, lam, psi, method=method, substeps=sub)
            assert np.array_equal(m.advance(A, L, dt, method=method, substeps=sub), ref), (method, dt)
            ref1 = advance_fabric(A[0], L[0], dt, lam, psi, method=method, substeps=sub)
            assert np.array_equal(m.advance(A[0], L[0], dt, method=method, substeps=sub), ref1)
            a, b = pack_fabric(A), pack_fabric(A)
            advance_fabric_components(a, L, dt, lam, psi, method=method, substeps=sub)
            assert m.advance_components(b, L, dt, method=method, substeps=sub) is b
            assert np.array_equal(a, b)
    assert np.array_equal(m.steady(L[:40]), steady_fabric(L[:40], lam, psi))
    got = m.steady(L[:40], full_output=True, check_stability=False)
    ref = steady_fabric(L[:40], lam, psi, full_output=True, check_stability=False)
    for f in dataclasses.fields(ref):
        assert np.array_equal(getattr(got, f.name), getattr(ref, f.name)), f.name


def test_model_rhs_as_ufl_evaluates_to_its_numpy_form():
    """One definition, two namespaces: the UFL form of each model's rhs has the NumPy values."""
    ufl = pytest.importorskip("ufl")
    from granular_fem.backend import UFL

    An = np.array([[0.6, 0.1], [0.1, 0.4]])
    Ln = np.array([[0.1, 1.0], [0.2, -0.1]])
    A, L = ufl.as_matrix(An.tolist()), ufl.as_matrix(Ln.tolist())
    for model in (R05.fabric_model(), RateFactorFabric.from_shape(R05, 0.4)):
        for delta in (0.0, 0.1):
            f = model.rhs(A, L, UFL, delta=delta)
            got = np.array([[float(f[i, j]) for j in range(2)] for i in range(2)])
            np.testing.assert_allclose(got, model.rhs(An, Ln, delta=delta), rtol=0, atol=1e-15)


# --- a second model: the relaxation-rate factor -------------------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_rate_factor_steady_state_is_nadler_s(d):
    rng = np.random.default_rng(11)
    L = random_gradients(rng, 60, d)
    k = 1.0 / 3.2
    slow = RateFactorFabric.from_shape(R05, k)
    nadler = R05.fabric_model()
    Ass = slow.steady(L)
    assert np.array_equal(Ass, nadler.steady(L))
    assert np.abs(slow.rhs(Ass, L)).max() < 1e-12 * np.abs(L).max()
    full_k, full_n = slow.steady(L, full_output=True), nadler.steady(L, full_output=True)
    np.testing.assert_allclose(full_k.jacobian_eigenvalues, k * full_n.jacobian_eigenvalues, rtol=1e-15)
    assert full_k.stable.all()
    # from isotropic, 40 e-foldings of the slowest mode (of the k-scaled Jacobian) end there too
    slowest = -full_k.jacobian_eigenvalues.real.max()
    A = slow.advance(isotropic_fabric(d, 60), L, 40.0 / slowest)
    np.testing.assert_allclose(A, Ass, atol=1e-10)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("method", ["exp", "rk4", "ssprk3"])
def test_rate_factor_advance_matches_dop853(d, method):
    """advance() against scipy's DOP853 on dA/dt = k RHS written out by hand (random A0, L)."""
    rng = np.random.default_rng(3)
    k = 0.45
    model = RateFactorFabric(R05.lam, R05.psi, k)
    A0 = random_fabrics(rng, 3, d)
    L = random_gradients(rng, 3, d)
    dt = 0.8
    substeps = 1 if method == "exp" else 400
    got = model.advance(A0, L, dt, method=method, substeps=substeps)
    tol = {"exp": 1e-12, "rk4": 1e-11, "ssprk3": 1e-8}[method]
    for i in range(3):
        ref = ivp(A0[i], L[i], dt, lambda A, L: k * nadler_by_hand(A, L, R05.lam, R05.psi))
        np.testing.assert_allclose(got[i], ref, atol=tol)
    # its RHS is k times Nadler's, by the same hand-written formula
    np.testing.assert_allclose(
        model.rhs(A0, L)[0], k * nadler_by_hand(A0[0], L[0], R05.lam, R05.psi), atol=1e-15
    )


@pytest.mark.parametrize("k", [0.5, 1.0 / 3.2])
def test_rate_factor_transient_is_nadler_s_at_strain_k_gamma(k):
    """A_k(γ) = A_Nadler(kγ): the 0-D model under shear and a reversal, run to strain 8/k and 8."""
    slow = RateFactorFabric.from_shape(R05, k)
    T = 8.0
    runs = {}
    for name, model, scale in (("slow", slow, 1.0 / k), ("nadler", R05.fabric_model(), 1.0)):
        flow = ShearReversal(1.0, reversal_strain=3.0 * scale)
        cfg = HomogeneousConfig(LAW, model, flow, t_end=T * scale, dt=0.05 * scale, wall_pressure=0.1)
        runs[name] = run_homogeneous(cfg)
    s, n = runs["slow"], runs["nadler"]
    np.testing.assert_allclose(k * s.strain, n.strain, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(s.A, n.A, rtol=0, atol=1e-13)
    np.testing.assert_allclose(s.T, n.T, rtol=0, atol=1e-13)  # the stress follows the fabric
    # the slower alignment is visible: at the same strain the slow fabric is farther from steady
    Ass = R05.fabric_model().steady(SimpleShear(1.0).L(0.0))
    at, ref_at = np.searchsorted(s.strain, 1.0), np.searchsorted(n.strain, 1.0)
    assert np.abs(s.A[at] - Ass).max() > np.abs(n.A[ref_at] - Ass).max()


def test_rate_factor_in_the_channel_equals_its_0d_model():
    """run_channel takes any model: a linear start stays homogeneous and follows run_homogeneous."""
    law, _ = thesis_channel_law(0.5, "unit")
    slow = RateFactorFabric.from_shape(R05, 0.4)
    res = run_channel(ChannelConfig(law, slow, t_end=2.0, n_cells=8, n_output=21, rtol=1e-10, atol=1e-12))
    ref = run_homogeneous(
        HomogeneousConfig(law, slow, SimpleShear(-2.0), t_end=2.0, dt=0.1, wall_pressure=0.1)
    )
    np.testing.assert_allclose(res.A, np.broadcast_to(ref.A[:, None], res.A.shape), rtol=0, atol=2e-8)
    np.testing.assert_allclose(res.T12_wall, ref.T[:, 0, 1], rtol=0, atol=2e-9)


# --- a new model is one class: defined here, used by the 0-D model, the channel and the FE transient ---


@dataclass(frozen=True)
class Relaxation(FabricModel):
    """Pure relaxation dA/dt = -c|D|(A - 1/d): A(t) = 1/d + (A0 - 1/d) exp(-c|D|t) in closed form.

    Unregistered (no ``name``): a caller needs only the object.
    """

    c: float

    @property
    def needs_fabric(self) -> bool:
        return False

    def rhs(self, A, L, xp=NUMPY, delta=0.0):
        D = 0.5 * (L + xp.transpose(L))
        d = A.shape[-1]
        return xp.smul(-self.c * xp.sqrt(xp.inner(D, D)), A - xp.identity(d) / d)

    def advance(self, A, L, dt, method="exp", substeps=1):
        D = 0.5 * (L + np.swapaxes(L, -1, -2))
        decay = np.exp(-self.c * np.sqrt(np.einsum("...ij,...ij->...", D, D)) * dt)
        d = A.shape[-1]
        return np.eye(d) / d + decay[..., None, None] * (A - np.eye(d) / d)

    def steady(self, L, A0=None, **options):
        return isotropic_fabric(np.shape(L)[-1])


def relaxed(A0, c, nD, t):
    """The closed-form fabric of :class:`Relaxation` at the times t (one |D| for all)."""
    d = A0.shape[-1]
    return np.eye(d) / d + np.exp(-c * nD * np.asarray(t))[..., None, None] * (A0 - np.eye(d) / d)


def test_a_model_defined_in_one_place_registers_and_runs_everywhere():
    """Registered by a name, the test model runs through the 0-D model and the 1-D channel unchanged."""

    @dataclass(frozen=True)
    class Registered(Relaxation):
        name: ClassVar[str] = "test_relaxation"

    try:
        assert FABRIC_MODELS["test_relaxation"] is Registered
        assert fabric_model("test_relaxation", c=0.7) == Registered(0.7)
        with pytest.raises(ValueError, match="taken"):

            @dataclass(frozen=True)
            class Other(Relaxation):
                name: ClassVar[str] = "test_relaxation"

        model = Registered(0.7)
        A0 = np.array([[0.8, 0.15], [0.15, 0.2]])
        res = run_homogeneous(
            HomogeneousConfig(LAW, model, SimpleShear(2.0), t_end=3.0, dt=0.1, pressure=1.0, A0=A0)
        )
        assert res.fabric_carried  # the law is anisotropic, so A is integrated
        np.testing.assert_allclose(res.A, relaxed(A0, 0.7, math.sqrt(2.0), res.t), rtol=0, atol=1e-15)
        law, _ = thesis_channel_law(0.5, "unit")
        ch = run_channel(ChannelConfig(law, model, t_end=1.0, n_cells=4, n_output=11, A0=A0, rtol=1e-11))
        exact = relaxed(A0, 0.7, math.sqrt(2.0), ch.t)
        np.testing.assert_allclose(ch.A, np.broadcast_to(exact[:, None], ch.A.shape), rtol=0, atol=1e-8)
    finally:
        FABRIC_MODELS.pop("test_relaxation", None)


@pytest.mark.fem
def test_a_model_defined_here_runs_through_the_fe_transient():
    """TransientFlow takes the test model as it is (no edit to fem/): the channel's homogeneous shear.

    From the linear start the flow stays homogeneous (uniform stress, so the
    linear velocity solves the momentum equation at every step), |D| = 2V/(H√2),
    and the relaxation's exact step makes the FE fabric the closed form at
    every node to the coupling and Newton tolerances.
    """
    pytest.importorskip("dolfinx")
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.material import Material
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel, channel_law

    cfg = ShearChannel(r_g=0.5, ny=2, nx=1)
    law, _ = channel_law(cfg)
    model = Relaxation(0.7)
    t_end = cfg.time_of_strain(2.0)
    flow = build_shear_channel(cfg, TimeStepping(dt=t_end / 8, t_end=t_end), material=Material(law, model))
    assert flow.has_fabric and flow.fabric_model is model
    A0 = np.array([[0.8, 0.15], [0.15, 0.2]])
    n = flow.fabric.values().shape[0]
    flow.fabric.set(np.broadcast_to(A0, (n, 2, 2)))
    times, fabrics = [], []

    def record(f, info):
        times.append(f.t)
        fabrics.append(f.fabric.values())

    flow.run(callback=record)
    assert len(times) == 8 and math.isclose(times[-1], t_end)
    nD = abs(cfg.shear_rate) / math.sqrt(2.0)
    exact = relaxed(A0, 0.7, nD, times)
    np.testing.assert_allclose(np.stack(fabrics), np.broadcast_to(exact[:, None], (8, n, 2, 2)), atol=1e-10)
    assert abs(fabrics[-1][0, 0, 0] - 0.5) < 0.5 * abs(A0[0, 0] - 0.5)  # it did relax

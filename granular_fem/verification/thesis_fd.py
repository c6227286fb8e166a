"""The thesis's explicit finite-difference scheme for the shear channel, as a timing and accuracy baseline.

Thesis section 3.3.1.6 (with eqs. 3.30-3.31, 3.35-3.37 and appendix A.1), as it
describes it: all unknowns (v, P, A11, A22, A12) at the same N + 1 nodes
``y_i = i h`` of [0, H]; first derivatives by second-order differences
(3.41 forward at y = 0, 3.43 central inside, 3.42 backward at y = H); explicit
Euler in time (3.44). One step, from the state at t_n:

1. ``γ̇_i = ∂v/∂y`` at every node (walls included) by those differences;
2. ``P_i`` from the wall condition: 3.30 says ``∂T22/∂y = 0`` and 3.40 fixes
   ``T22 = -P_wall`` at the wall, so ``-P + τ22(P) = -P_wall`` at every node
   (closed form for constant μ, a few vectorised Newton steps otherwise);
3. ``T12_i = P_i μ(I_i) S12_i`` and the momentum balance 3.31 at the interior
   nodes, in the thesis's product-rule form
   ``ρ ∂v/∂t = s ∂P/∂y + P ∂s/∂y`` with ``s = T12/P`` (``flux_form="product"``),
   or as ``∂T12/∂y`` (``"conservative"``), both by central differences;
4. the fabric 3.35-3.37 at every node;
5. ``X^{n+1} = X^n + Δt (∂X/∂t)^n``; the wall velocities stay prescribed.

The model is the library's, not the thesis's printed component equations:
the stress is :func:`granular_fem.stress.deviatoric_stress`'s law (c = sqrt(2),
φ_library = φ_thesis/sqrt(2), the chosen ν weight, the regularised |D|_δ, any
μ(I)), the fabric is :func:`granular_fem.fabric.fabric_rhs`. For speed both are
evaluated here in their closed simple-shear component form (``L = γ̇ e1⊗e2``)::

    n = (γ̇/2)/|D|_δ,  |D| = |γ̇|/sqrt(2),  w = |D|/|D|_δ ("unit") or |D|/γ̇_ref ("rate")
    S12 = c φ [n (1 + η (A11 + A22)) + ν w A12],   S22 = c φ ν w (A22 - 1/2)
    dA11/dt = γ̇ (1 + λ) A12 - 2 λ γ̇ A12 A11 - ψ |D| (A11 - 1/2)
    dA22/dt = γ̇ (λ - 1) A12 - 2 λ γ̇ A12 A22 - ψ |D| (A22 - 1/2)
    dA12/dt = γ̇ [(A22 - A11)/2 + λ (A11 + A22)/2 - 2 λ A12²] - ψ |D| A12

which ``tests/test_channel1d.py`` checks against the library's tensor forms.

Where the thesis's component equations differ from the library's tensor form:

* the ν-term: 3.30, 3.31, 3.40, A.1 and A.2 carry ``η P A_kl`` with no |D|
  factor (and the wall condition 3.40 ``P μ φ η (A22 - 1/2)``), although its
  tensor law 3.12 has ``ν |D| A^dev``; the components are the library's
  ``"unit"`` weight (w = 1 while flowing), not ``"rate"``;
* c: the components use ``μ φ/sqrt(2)`` for the N-term (thesis units; the library's
  ``c φ_library`` is the thesis's φ, so they agree once φ is converted);
* the signs: 3.35-3.37 hold for γ̇ > 0; A.3-A.5 for γ̇ < 0 equal the library's
  equation only if their prefactor ``∂v/∂x2`` is read as ``|∂v/∂x2|`` (read
  literally they are the time-reversed equation, with anti-diffusion ``+ψ|γ̇|``);
  the component form above holds for either sign;
* misprints of the difference formulas: 3.43 prints ``f_{i+1} + f_{i-1}`` and
  3.42 prints ``- f_{i-2}``; the second-order formulas used are
  ``(f_{i+1} - f_{i-1})/(2h)`` and ``(3 f_i - 4 f_{i-1} + f_{i-2})/(2h)``;
* 3.40 prints ``e2·T e2 = +P_boundary``; the confining condition is ``-P_wall``.

Stability of the scheme: the collocated central differences of a central
difference give the wide stencil ``(v_{i+2} - 2 v_i + v_{i-2})/(4h²)``
(odd-even decoupled: the grid-scale mode is not damped at all), and explicit
Euler of ``ρ v_t = ∂_y(κ ∂_y v)``, κ = ∂T12/∂γ̇ > 0, needs
``Δt ≤ 2ρ/(κ max|λ|)``; inside ``max|λ| = 1/h²``, and the one-sided wall
closures raise it to ``4/(3h²)``, so ``Δt ≤ 1.5 ρ h²/κ`` (checked by the
tests). The fabric ODE adds a grid-independent bound of order 1/|γ̇| (Euler
leaves the PSD cone beyond it). With a rate-independent τ12 (constant μ, the
thesis's case) κ ≈ 0 and the limit comes from the coupled fabric-momentum
modes, whose eigenvalues are imaginary (waves) or real positive (fabric
softening, ``MODEL.md`` 7) and grow like 1/h: Euler then needs Δt ∝ h, and the
softening modes grow whatever the step.

Mesh-free (NumPy only); the command line is ``benchmarks/thesis_fd.py``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..channel_setup import STARTS, ChannelSetup, ReversalMode
from ..friction import ConstantFriction
from ..options import check_choice, choices
from ..shape import GrainShape
from ..stress import StressLaw
from ..validate import instance_of, integer, positive

__all__ = [
    "FLUX_FORMS",
    "STARTS",
    "FDConfig",
    "FDResult",
    "first_derivative",
    "shear_stress_factors",
    "fabric_rhs_components",
    "run_thesis_fd",
    "largest_stable_step",
    "step_for_accuracy",
    "wall_stress_error",
]

SQRT2 = math.sqrt(2.0)
FluxForm = Literal["product", "conservative"]
FLUX_FORMS = choices(FluxForm)


@dataclass(frozen=True)
class FDConfig(ChannelSetup):
    """Settings of one run of the thesis's explicit scheme (units as in :mod:`granular_fem.channel1d`).

    The walls, confinement, density, start and reversal are the keyword-only fields
    of :class:`~granular_fem.channel_setup.ChannelSetup`; here the reversal
    (rounded to a step) defaults to ``reversal_mode="field"``.

    Attributes:
        law: the stress law.
        shape: grain shape (λ, ψ).
        n_intervals: N, number of grid intervals (N + 1 nodes), ≥ 4.
        dt: time step Δt > 0 (the last step is shortened to end at t_end).
        t_end: final time > 0.
        flux_form: ``"product"`` (thesis 3.31) or ``"conservative"``.
        record_every: record the wall stress every this many steps (≥ 1).
        check_every: test for blow-up (non-finite, |v| too large, A not PSD) every
            this many steps (≥ 1; default every step, which costs about 10 %).
        blowup_factor: the run is declared unstable when max |v| exceeds this
            factor times max(|v_bottom|, |v_top|) (> 1).
    """

    law: StressLaw
    shape: GrainShape
    n_intervals: int
    dt: float
    t_end: float
    reversal_mode: ReversalMode = field(default="field", kw_only=True)
    flux_form: FluxForm = "product"
    record_every: int = 1
    check_every: int = 1
    blowup_factor: float = 1.5

    def __post_init__(self) -> None:
        owner = "FDConfig"
        instance_of(owner, "law", self.law, StressLaw)
        instance_of(owner, "shape", self.shape, GrainShape)
        for name in ("dt", "t_end"):
            object.__setattr__(self, name, positive(owner, name, getattr(self, name)))
        for name, low in (("n_intervals", 4), ("record_every", 1), ("check_every", 1)):
            integer(owner, name, getattr(self, name), low)
        self._check_setup(owner, self.t_end)
        check_choice(owner, "flux_form", self.flux_form, FluxForm)
        if not self.blowup_factor > 1.0:
            raise ValueError(f"{owner}: blowup_factor = {self.blowup_factor!r} must be > 1")

    @property
    def h(self) -> float:
        """Grid spacing H/N."""
        return self.height / self.n_intervals


@dataclass(frozen=True)
class FDResult:
    """Output of :func:`run_thesis_fd`.

    Attributes:
        config: the settings.
        t: recorded times.
        strain: ∫ |V_top - V_bottom|/H dt at those times.
        T12_bottom: wall shear stress at y = 0 (the wall node's T12).
        T12_top: wall shear stress at y = H.
        T12_wall: their mean.
        stable: False if the run blew up (non-finite, |v| beyond the bound, or A not PSD).
        reason: why it was declared unstable ("" if stable).
        n_steps: steps taken (up to the failure).
        wall_time: seconds of the time loop.
        y: (N + 1,) node positions.
        v: final velocity (N + 1,).
        A: final fabric (N + 1, 2, 2).
        p: final pressure (N + 1,).
        homogeneity: max_i |v_i - v_linear(y_i)| at the end (meaningful for the linear start).
    """

    config: FDConfig
    t: np.ndarray
    strain: np.ndarray
    T12_bottom: np.ndarray
    T12_top: np.ndarray
    T12_wall: np.ndarray
    stable: bool
    reason: str
    n_steps: int
    wall_time: float
    y: np.ndarray
    v: np.ndarray
    A: np.ndarray
    p: np.ndarray
    homogeneity: float = field(default=math.nan)

    @property
    def wall_stress_ratio(self) -> np.ndarray:
        """|T12_wall|/P_wall."""
        return np.abs(self.T12_wall) / self.config.p_wall


# ---------------------------------------------------------------------------
# The pieces of one step
# ---------------------------------------------------------------------------


def first_derivative(f: np.ndarray, h: float) -> np.ndarray:
    """Second-order first derivative on a uniform grid (thesis 3.41-3.43, misprints corrected).

    ``(-f_2 + 4 f_1 - 3 f_0)/(2h)`` at the first node, ``(f_{i+1} - f_{i-1})/(2h)``
    inside, ``(3 f_N - 4 f_{N-1} + f_{N-2})/(2h)`` at the last.
    """
    d = np.empty_like(f)
    d[1:-1] = f[2:] - f[:-2]
    d[0] = -f[2] + 4.0 * f[1] - 3.0 * f[0]
    d[-1] = 3.0 * f[-1] - 4.0 * f[-2] + f[-3]
    d *= 0.5 / h
    return d


def shear_stress_factors(
    law: StressLaw, gamma_dot: np.ndarray, A11: np.ndarray, A22: np.ndarray, A12: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S = τ/(p μ) of the library law in simple shear L = γ̇ e1⊗e2, and |D|_δ.

    Returns:
        (S12, S22, |D|_δ) with ``S12 = c φ [n (1 + η (A11 + A22)) + ν w A12]``,
        ``S22 = c φ ν w (A22 - 1/2)``, ``n = (γ̇/2)/|D|_δ``.
    """
    g2 = 0.5 * gamma_dot * gamma_dot
    nDd = np.sqrt(g2 + law.delta * law.delta)
    k = law.c * law.phi
    kn = (0.5 * k) * gamma_dot / nDd  # c φ n
    if law.nu_weight == "unit":
        kw = (k * law.nu) * np.sqrt(g2) / nDd  # c φ ν w
    else:
        kw = (k * law.nu / law.gamma_dot_ref) * np.sqrt(g2)
    S12 = kn * (1.0 + law.eta * (A11 + A22)) + kw * A12
    S22 = kw * (A22 - 0.5)
    return S12, S22, nDd


def fabric_rhs_components(
    gamma_dot: np.ndarray, A11: np.ndarray, A22: np.ndarray, A12: np.ndarray, lam: float, psi: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nadler's RHS in simple shear (thesis 3.35-3.37, for either sign of γ̇): (dA11, dA22, dA12)."""
    q = (psi / SQRT2) * np.abs(gamma_dot)
    gA12 = gamma_dot * A12
    dA11 = gA12 * ((1.0 + lam) - (2.0 * lam) * A11) - q * (A11 - 0.5)
    dA22 = gA12 * ((lam - 1.0) - (2.0 * lam) * A22) - q * (A22 - 0.5)
    dA12 = gamma_dot * (0.5 * ((lam - 1.0) * A11 + (lam + 1.0) * A22) - (2.0 * lam) * A12 * A12) - q * A12
    return dA11, dA22, dA12


def _pressure(law: StressLaw, S22: np.ndarray, nDd: np.ndarray, p_wall: float, p0: np.ndarray) -> np.ndarray:
    """The pressure with p (1 - μ(I(p)) S22) = P_wall: closed form for constant μ, else Newton from p0.

    At most 30 iterations and no error when they do not converge: an unstable run is
    detected afterwards by the blow-up checks of :func:`run_thesis_fd`.
    """
    f = law.friction
    if isinstance(f, ConstantFriction):
        return p_wall / (1.0 - f.mu_s * S22)
    I1 = SQRT2 * nDd * law.d_g * math.sqrt(law.rho_s)  # I = I1/sqrt(p)
    p = p0
    for _ in range(30):
        I = I1 / np.sqrt(p)
        mu = f.mu(I)
        dmu = f.dmu_dI(I)
        g = p * (1.0 - mu * S22) - p_wall
        p_new = p - g / (1.0 - S22 * (mu - 0.5 * I * dmu))
        if np.max(np.abs(p_new - p)) <= 1e-14 * p_wall:
            return p_new
        p = p_new
    return p


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


def run_thesis_fd(cfg: FDConfig) -> FDResult:
    """Run the thesis's explicit scheme (module docstring) from 0 to t_end.

    Args:
        cfg: the settings.

    Returns:
        The wall-stress history and the final state; ``stable`` says whether it blew up.
    """
    law, N, h, dt = cfg.law, cfg.n_intervals, cfg.h, cfg.dt
    assert cfg.shape.lam is not None and cfg.shape.psi is not None  # GrainShape sets both
    lam, psi, rho = float(cfg.shape.lam), float(cfg.shape.psi), cfg.rho
    mu_of = law.friction.mu
    constant_mu = isinstance(law.friction, ConstantFriction)
    y = np.linspace(0.0, cfg.height, N + 1)
    v_lin = cfg.linear_velocity(y)
    v = cfg.initial_velocity(y)
    A11 = np.full(N + 1, 0.5)
    A22 = np.full(N + 1, 0.5)
    A12 = np.zeros(N + 1)
    p = np.full(N + 1, cfg.p_wall)
    n_steps = max(1, math.ceil(cfg.t_end / dt - 1e-9))
    n_rev = None if cfg.t_reversal is None else int(round(cfg.t_reversal / dt))
    vmax = cfg.blowup_factor * max(abs(cfg.v_bottom), abs(cfg.v_top))
    product = cfg.flux_form == "product"
    n_rec = n_steps // cfg.record_every + 2
    t_rec = np.empty(n_rec)
    Tb = np.empty(n_rec)
    Tt = np.empty(n_rec)
    k_rec = 0
    stable, reason = True, ""
    t = 0.0
    step = 0
    clock = time.perf_counter()
    with np.errstate(all="ignore"):
        while True:
            g = first_derivative(v, h)
            S12, S22, nDd = shear_stress_factors(law, g, A11, A22, A12)
            p = _pressure(law, S22, nDd, cfg.p_wall, p)
            if constant_mu:
                s = law.friction.mu_s * S12
            else:
                s = mu_of(SQRT2 * nDd * law.d_g * np.sqrt(law.rho_s / p)) * S12
            T12 = p * s
            if step % cfg.record_every == 0 or step == n_steps:
                t_rec[k_rec], Tb[k_rec], Tt[k_rec] = t, T12[0], T12[-1]
                k_rec += 1
            if step == n_steps:
                break
            if step % cfg.check_every == 0 or step == n_steps - 1:
                bad = ""
                if not (np.all(np.isfinite(v)) and np.all(np.isfinite(T12))):
                    bad = "non-finite values"
                elif np.max(np.abs(v)) > vmax:
                    bad = f"max |v| = {np.max(np.abs(v)):.3g} exceeds {vmax:.3g}"
                elif np.min(np.minimum(np.minimum(A11, A22), A11 * A22 - A12 * A12)) < -1e-10:
                    bad = "A left the PSD cone"
                if bad:
                    stable, reason = False, f"step {step} (t = {t:.4g}): {bad}"
                    break
            # interior nodes: central differences (3.43); product form s ∂P + P ∂s is thesis 3.31
            if product:
                dT = s[1:-1] * (p[2:] - p[:-2]) + p[1:-1] * (s[2:] - s[:-2])
            else:
                dT = T12[2:] - T12[:-2]
            d11, d22, d12 = fabric_rhs_components(g, A11, A22, A12, lam, psi)
            tau = min(dt, cfg.t_end - t)
            dT *= tau / (2.0 * h * rho)
            v[1:-1] += dT
            A11 += tau * d11
            A22 += tau * d22
            A12 += tau * d12
            t += tau
            step += 1
            if n_rev is not None and step == n_rev:
                if cfg.reversal_mode == "field":
                    v *= -1.0
                else:
                    v[0], v[-1] = -v[0], -v[-1]
                v_lin = -v_lin
    wall_time = time.perf_counter() - clock
    A = np.empty((N + 1, 2, 2))
    A[:, 0, 0], A[:, 1, 1] = A11, A22
    A[:, 0, 1] = A[:, 1, 0] = A12
    t_rec = t_rec[:k_rec]
    return FDResult(
        config=cfg,
        t=t_rec,
        strain=cfg.strain(t_rec),
        T12_bottom=Tb[:k_rec].copy(),
        T12_top=Tt[:k_rec].copy(),
        T12_wall=0.5 * (Tb[:k_rec] + Tt[:k_rec]),
        stable=stable,
        reason=reason,
        n_steps=step,
        wall_time=wall_time,
        y=y,
        v=v.copy(),
        A=A,
        p=p.copy(),
        homogeneity=float(np.max(np.abs(v - v_lin))) if stable else math.inf,
    )


def largest_stable_step(
    cfg: FDConfig,
    dt_start: float | None = None,
    rel_tol: float = 0.02,
    min_steps: int = 200,
    max_runs: int = 60,
) -> tuple[float, FDResult]:
    """Largest Δt for which the scheme does not blow up, by bisection in log Δt.

    "Stable" is :attr:`FDResult.stable` (finite, |v| bounded, A PSD). Each
    probe runs ``cfg`` with its dt replaced and for at least ``min_steps`` steps
    (its t_end is extended to ``min_steps Δt`` if that is longer), so that an
    unstable mode has time to grow from the start's perturbation; give the
    start a perturbation (:attr:`FDConfig.perturbation`) to seed it. The search
    halves Δt from ``dt_start`` (default t_end/4) until a probe is stable,
    doubles it while it stays stable, then bisects to the relative width ``rel_tol``.

    Args:
        cfg: the run (its dt is ignored).
        dt_start: first step tried.
        rel_tol: relative width of the final bracket.
        min_steps: shortest probe, in steps.
        max_runs: limit on the number of probes.

    Returns:
        (Δt_max, the run of ``cfg`` itself, to its own t_end, at Δt_max).
    """
    from dataclasses import replace

    dt = cfg.t_end / 4.0 if dt_start is None else float(dt_start)
    runs = 0

    def stable(dt: float) -> bool:
        nonlocal runs
        runs += 1
        if runs > max_runs:
            raise RuntimeError("largest_stable_step: too many runs")
        return run_thesis_fd(replace(cfg, dt=dt, t_end=max(cfg.t_end, min_steps * dt))).stable

    if stable(dt):
        lo, hi = dt, None
        while hi is None and lo < 1e6 * cfg.t_end:
            if stable(2.0 * lo):
                lo = 2.0 * lo
            else:
                hi = 2.0 * lo
        if hi is None:
            return lo, run_thesis_fd(replace(cfg, dt=lo))
    else:
        hi, lo = dt, None
        while lo is None:
            if stable(0.5 * hi):
                lo = 0.5 * hi
            else:
                hi = 0.5 * hi
    assert lo is not None and hi is not None  # each branch above leaves both set
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, run_thesis_fd(replace(cfg, dt=lo))


# ---------------------------------------------------------------------------
# Step searches and the error against a reference
# ---------------------------------------------------------------------------


def wall_stress_error(res: FDResult, t_ref: np.ndarray, T12_ref: np.ndarray, t_min: float = 0.0) -> float:
    """The largest |T12_wall - T12_ref|/P_wall over the recorded times ≥ t_min.

    The reference is interpolated linearly to the recorded times.

    A start from rest has a singular wall stress at t = 0 (the wall jump sits in
    one cell); ``t_min`` > 0 leaves that initial layer out.
    """
    keep = res.t >= t_min
    diff = np.interp(res.t[keep], t_ref, T12_ref) - res.T12_wall[keep]
    return float(np.max(np.abs(diff)) / res.config.p_wall)


def step_for_accuracy(
    cfg: FDConfig,
    t_ref: np.ndarray,
    T12_ref: np.ndarray,
    target: float,
    dt_max: float,
    rel_tol: float = 0.02,
    t_min: float = 0.0,
) -> tuple[float, FDResult]:
    """Largest stable Δt ≤ dt_max whose wall-stress error is ≤ target, by bisection in log Δt.

    Assumes the error grows with Δt (true for explicit Euler in its stable range).

    Raises:
        RuntimeError: no step down to dt_max/2^20 reaches the target (the spatial
            error of the grid exceeds it).
    """
    from dataclasses import replace

    def ok(dt: float) -> tuple[bool, FDResult]:
        r = run_thesis_fd(replace(cfg, dt=dt))
        return r.stable and wall_stress_error(r, t_ref, T12_ref, t_min) <= target, r

    good, res = ok(dt_max)
    if good:
        return dt_max, res
    hi, lo = dt_max, None
    for _ in range(20):
        cand = 0.5 * hi
        good, r = ok(cand)
        if good:
            lo, res = cand, r
            break
        hi = cand
    if lo is None:
        raise RuntimeError(f"step_for_accuracy: no step reaches the error {target:g} on this grid")
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        good, r = ok(mid)
        if good:
            lo, res = mid, r
        else:
            hi = mid
    return lo, res

"""Well-posedness of the stress laws, mesh-free (``MODEL.md`` section 7).

Four questions, one tool each:

1. **Isotropic μ(I)** (Barker, Schaeffer, Bohorquez & Gray 2015, J. Fluid Mech. 779,
   in the form of Barker & Gray 2017 eq. 3.9): with ν̂ = I μ'(I)/μ,
   ``C = 4ν̂² - 4ν̂ + μ²(1 - ν̂/2)²``, ill-posed where C > 0
   (:func:`barker_coefficient`, :func:`is_well_posed`, :func:`well_posed_window`).
   Jop's glass-bead values are well-posed only for 0.0194 < I < 0.852; constant
   μ (ν̂ = 0, C = μ² > 0) is ill-posed everywhere; the Barker–Gray law is
   well-posed at small I.

2. **Rate sensitivity in plane shear at fixed fabric**
   (:func:`shear_rate_sensitivity`): ∂τ12/∂γ̇ in simple shear v = γ̇ x2 e1 at fixed
   A and fixed p. Negative means that the momentum balance ρ ∂u/∂t = ∂τ12/∂x2 is
   a backward diffusion equation for short layered waves (Hadamard ill-posed).
   With the thesis's "rate" weight and ν = η < 0 this happens once γ̇ ≫ δ; the
   "unit" weight removes it. ``hold="T22"`` instead keeps the normal stress
   -T22 fixed (p adjusts, as in a channel confined by a wall pressure): that is
   the exact short-wave modulus for waves with k ∥ e2, and for the thesis's
   2-D law the pressure feedback makes it positive even with the "rate" weight.

3. **All short waves at fixed fabric** (:func:`short_wave_stability`): the
   high-wavenumber linearisation of ρ dv/dt = -grad p + div τ(L, A, p), div v = 0,
   about a homogeneous state. For a wave vector k (|k| = 1) and amplitude v̂ ⊥ k,
   ``p̂ = i (k·M[v̂⊗k]k)/(1 - k·τ_p k)`` and ``ρσ v̂ = -|k|² G v̂`` with
   ``G v̂ = P_k [M[v̂⊗k] k + τ_p k (k·M[v̂⊗k] k)/(1 - k·τ_p k)]``, where
   M = ∂τ/∂L and τ_p = ∂τ/∂p (by central differences of
   :func:`~granular_fem.stress.deviatoric_stress`) and P_k projects onto the
   plane ⊥ k. The growth rate is unbounded in |k| (Hadamard ill-posed) if G has
   an eigenvalue with negative real part for some k. The fabric is frozen
   because its response to a perturbation is O(1/|k|²) smaller. For the
   isotropic law this reproduces Barker et al.'s criterion (tested); for the
   anisotropic law it is the generalisation. With constant μ (thesis 3.16) the
   thesis's 2-D law is ill-posed with either weight, as isotropic constant μ is;
   with its φ = 4.01/sqrt(2) it stays ill-posed with Jop's glass-bead μ(I) too
   (the effective friction c φ μ is far above Barker's window).

4. **Fabric softening** (:func:`fabric_softening_modulus`): dτ12/dγ along the
   homogeneous fabric path A(γ) (given as an input array). A negative modulus H
   localises shear. Layered modes then obey ρσ² + k² τ_γ̇ σ + k² H = 0
   (τ_γ̇ = ∂τ12/∂γ̇): a growth rate bounded by -H/τ_γ̇ when τ_γ̇ > 0, but σ ∝ |k|
   (ill-posed) when the law is rate-independent (τ_γ̇ = 0).

All functions work on NumPy and need neither dolfinx nor UFL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

from .confinement import confining_pressure
from .friction import FrictionLaw, bisect_log, illposedness_coefficient
from .kinematics import regularised_norm, simple_shear_gradient, strain_rate
from .stress import StressLaw, deviatoric_stress
from .validate import positive

if TYPE_CHECKING:
    from .n1_stress import N1StressLaw

__all__ = [
    "barker_coefficient",
    "is_well_posed",
    "well_posed_intervals",
    "well_posed_window",
    "PlaneShearSensitivity",
    "shear_rate_sensitivity",
    "FabricSoftening",
    "fabric_softening_modulus",
    "ShortWaveStability",
    "short_wave_stability",
    "HOLDS",
]

Hold = Literal["p", "T22"]
"""What the plane-shear sensitivity holds fixed: the pressure or the normal stress -T22."""
HOLDS = ("p", "T22")
_FD = 1e-6  # relative step of the central differences (error ~1e-10 relative)
_RATE_TOL = 1e-8  # |γ̇ τ_γ̇/τ12| below this: rate-independent (marginal)


# ---------------------------------------------------------------------------
# 1. isotropic μ(I): Barker et al. (2015)
# ---------------------------------------------------------------------------


def barker_coefficient(friction: FrictionLaw, I: ArrayLike) -> np.ndarray:
    """C(I) = 4ν̂² - 4ν̂ + μ²(1 - ν̂/2)², ν̂ = I μ'(I)/μ (Barker et al. 2015; Barker & Gray 2017 eq. 3.9).

    Args:
        friction: the friction law.
        I: inertial numbers, > 0.

    Returns:
        C, an array of I's shape; C > 0 means ill-posed.
    """
    I = np.asarray(I, dtype=float)
    mu = friction.mu(I)
    return illposedness_coefficient(mu, I * friction.dmu_dI(I) / mu)


def is_well_posed(friction: FrictionLaw, I: ArrayLike) -> np.ndarray:
    """Boolean array: True where the isotropic μ(I) law is well-posed (C ≤ 0) at inertial number I."""
    return barker_coefficient(friction, I) <= 0.0


def well_posed_intervals(
    friction: FrictionLaw, I_min: float = 1e-8, I_max: float = 1e3, n: int = 2001
) -> list[tuple[float, float]]:
    """The intervals of I in [I_min, I_max] where the isotropic law is well-posed (C ≤ 0).

    A log-spaced scan of n points finds the sign changes of C, each refined by
    bisection. An interval that reaches I_min (or I_max) has that scan bound as
    its end: it extends at least that far.

    Returns:
        A list of (I_low, I_high), increasing; empty if C > 0 on the whole scan.
    """
    if not (0.0 < I_min < I_max and math.isfinite(I_max)):
        raise ValueError(
            f"well_posed_intervals: need 0 < I_min < I_max < inf, got I_min={I_min}, I_max={I_max}"
        )
    I = np.geomspace(I_min, I_max, n)
    ok = is_well_posed(friction, I)

    def C(x: float) -> float:
        return float(barker_coefficient(friction, x))

    intervals = []
    k = 0
    while k < n:
        if not ok[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and ok[j + 1]:
            j += 1
        lo = I_min if k == 0 else bisect_log(C, I[k - 1], I[k])
        hi = I_max if j == n - 1 else bisect_log(C, I[j], I[j + 1])
        intervals.append((lo, hi))
        k = j + 1
    return intervals


def well_posed_window(
    friction: FrictionLaw, I_min: float = 1e-8, I_max: float = 1e3, n: int = 2001
) -> tuple[float, float]:
    """The widest (in log I) interval where the isotropic law is well-posed: (I_low, I_high).

    Jop's glass beads (μ_s = tan 20.9°, μ_2 = tan 32.76°, I_0 = 0.279) give
    about (0.0194, 0.852). An end equal to I_min or I_max means the window
    reaches the scan bound.

    Raises:
        ValueError: if the law is ill-posed on the whole scan (e.g. constant μ).
    """
    intervals = well_posed_intervals(friction, I_min, I_max, n)
    if not intervals:
        raise ValueError(
            f"{friction!r} is ill-posed (C > 0) for every I in [{I_min:g}, {I_max:g}]; "
            "a rate-independent friction (constant mu) is ill-posed everywhere"
        )
    return max(intervals, key=lambda ab: math.log(ab[1] / ab[0]))


# ---------------------------------------------------------------------------
# plane shear helpers
# ---------------------------------------------------------------------------


def _check_hold(hold: Hold) -> None:
    if hold not in HOLDS:
        raise ValueError(f"hold = {hold!r} is unknown; valid: {', '.join(map(repr, HOLDS))}")


def _plane_shear_tau12(
    law: StressLaw, A: np.ndarray | None, p: float | np.ndarray, gamma_dot: float, d: int, hold: Hold
) -> tuple[np.ndarray, float | np.ndarray]:
    L = simple_shear_gradient(gamma_dot, d)
    if hold == "T22":
        p = confining_pressure(law, L, A, p)
    return deviatoric_stress(law, L, A, p)[..., 0, 1], p


def _dim_of(A: ArrayLike | None, d: int | None) -> int:
    if A is not None:
        return int(np.shape(A)[-1])
    return 2 if d is None else int(d)


# ---------------------------------------------------------------------------
# 2. rate sensitivity at fixed fabric
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PlaneShearSensitivity:
    """∂τ12/∂γ̇ of simple shear v = γ̇ x2 e1 at fixed fabric (and fixed p or -T22).

    Attributes:
        well_posed: False when ∂τ12/∂γ̇ < 0 (backward diffusion of layered short waves).
        reason: a sentence saying why.
        gamma_dot: shear rate γ̇ = ∂v1/∂x2, 1/s.
        p: the pressure at that state, Pa.
        tau12: τ12, Pa.
        dtau12_dgamma_dot: ∂τ12/∂γ̇, Pa s.
        relative: γ̇ ∂τ12/∂γ̇ / τ12, dimensionless (the analogue of ν̂; ≈ 0 when rate-independent).
        hold: ``"p"`` (fixed pressure) or ``"T22"`` (fixed normal stress -T22).
    """

    well_posed: bool
    reason: str
    gamma_dot: float
    p: float
    tau12: float
    dtau12_dgamma_dot: float
    relative: float
    hold: Hold


def shear_rate_sensitivity(
    law: StressLaw,
    A: ArrayLike | None,
    p: float = 1.0,
    gamma_dot: float = 1.0,
    *,
    d: int | None = None,
    hold: Hold = "p",
) -> PlaneShearSensitivity:
    """∂τ12/∂γ̇ in simple shear at fixed fabric A; negative ⇒ ill-posed (``MODEL.md`` section 7).

    For the thesis's 2-D law in simple shear, τ12 = c p μ φ [(1 + η) n + ν w A12]
    with n = γ̇/(2|D|_δ); with "rate" weight w = γ̇/(sqrt(2) γ̇_ref), so for γ̇ ≫ δ
    and constant μ, ∂τ12/∂γ̇ → c p μ φ ν A12/(sqrt(2) γ̇_ref) < 0 when ν = η < 0;
    with "unit" weight it is c p μ φ δ²/|D|_δ³ [(1 + η)/2 + ν A12/sqrt(2)] ≥ 0.

    Args:
        law: the stress law.
        A: fabric (d, d) (``None`` if the law does not depend on it; then give d).
        p: the pressure (hold="p") or the confining normal stress -T22 (hold="T22"), Pa, > 0.
        gamma_dot: shear rate γ̇ > 0, 1/s.
        d: dimension, only used when A is None (default 2).
        hold: ``"p"`` (fixed pressure, the default) or ``"T22"``.

    Returns:
        A :class:`PlaneShearSensitivity`.
    """
    _check_hold(hold)
    positive("shear_rate_sensitivity", "gamma_dot", gamma_dot)
    dim = _dim_of(A, d)
    A = None if A is None else np.asarray(A, dtype=float)
    tau12_at, p_state = _plane_shear_tau12(law, A, p, gamma_dot, dim, hold)
    h = _FD * gamma_dot
    tp, _ = _plane_shear_tau12(law, A, p, gamma_dot + h, dim, hold)
    tm, _ = _plane_shear_tau12(law, A, p, gamma_dot - h, dim, hold)
    slope = float((tp - tm) / (2.0 * h))
    tau12 = float(tau12_at)
    relative = gamma_dot * slope / tau12 if tau12 != 0.0 else math.copysign(math.inf, slope) if slope else 0.0
    at = "fixed fabric and pressure" if hold == "p" else "fixed fabric and normal stress -T22"
    if relative < -_RATE_TOL:
        ok = False
        reason = (
            f"d tau12/d gamma_dot = {slope:.4g} < 0 at {at}: the shear stress falls as the shear rate rises, "
            "so layered short waves obey a backward diffusion equation (Hadamard ill-posed)"
        )
    elif relative <= _RATE_TOL:
        ok = True
        reason = (
            f"d tau12/d gamma_dot = {slope:.3g} ~ 0 at {at}: tau12 is rate-independent here; no backward "
            "diffusion, but no rate stabilisation either (see short_wave_stability and the Barker criterion)"
        )
    else:
        ok = True
        reason = f"d tau12/d gamma_dot = {slope:.4g} > 0 at {at}: forward diffusion of layered short waves"
    return PlaneShearSensitivity(
        ok, reason, float(gamma_dot), float(p_state), tau12, slope, float(relative), hold
    )


# ---------------------------------------------------------------------------
# 3. all short waves at fixed fabric
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ShortWaveStability:
    """High-wavenumber stability of a homogeneous state at fixed fabric.

    Attributes:
        well_posed: False when some wave grows at a rate unbounded in |k|.
        reason: a sentence saying why.
        min_modulus: min over directions of Re eig(G)/η_eff (dimensionless; 1 for a
            Newtonian fluid, < 0 ill-posed).
        worst_direction: the unit wave vector k̂ of that minimum.
        min_pressure_denominator: min over directions of 1 - k̂·∂τ/∂p·k̂ (≤ 0: the
            pressure perturbation is not determined, also ill-posed).
        effective_viscosity: η_eff = |τ|/(2|D|_δ), Pa s, the scale of G.
        directions: the unit wave vectors examined, (n, d).
        moduli: min Re eig(G)/η_eff for each direction, (n,).
    """

    well_posed: bool
    reason: str
    min_modulus: float
    worst_direction: np.ndarray
    min_pressure_denominator: float
    effective_viscosity: float
    directions: np.ndarray
    moduli: np.ndarray


def _directions(d: int, n: int) -> np.ndarray:
    """Unit vectors covering directions up to sign: a half circle (d = 2) or hemisphere (d = 3)."""
    if d == 2:
        theta = np.linspace(0.0, np.pi, n, endpoint=False)
        return np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    # Fibonacci points on the sphere, folded to a hemisphere, plus the three coordinate great circles
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - math.sqrt(5.0)) * i
    K = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    t = np.linspace(0.0, np.pi, max(n // 6, 60), endpoint=False)
    c, s, o = np.cos(t), np.sin(t), np.zeros_like(t)
    circles = [np.stack(v, axis=-1) for v in ((c, s, o), (c, o, s), (o, c, s))]
    return np.concatenate([K, *circles])


def _tangent_basis(K: np.ndarray) -> np.ndarray:
    """Orthonormal bases of the planes ⊥ k, shape (n, d-1, d)."""
    n, d = K.shape
    if d == 2:
        return np.stack([-K[:, 1], K[:, 0]], axis=-1)[:, None, :]
    a = np.where(np.abs(K[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = a - np.sum(a * K, axis=-1, keepdims=True) * K
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(K, t1)
    return np.stack([t1, t2], axis=1)


def _tau(law: StressLaw | N1StressLaw, L: np.ndarray, A: np.ndarray | None, p: float) -> np.ndarray:
    """τ of a StressLaw, or of a law with its own ``deviatoric_stress(L, A, p)`` (granular_fem.n1_stress)."""
    if isinstance(law, StressLaw):
        return deviatoric_stress(law, L, A, p)
    return law.deviatoric_stress(L, A, p)


def _growth_moduli(
    law: StressLaw | N1StressLaw, L: np.ndarray, A: np.ndarray | None, p: float, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Smallest Re eig G for each k in K (unscaled), and the pressure denominators 1 - k·τ_p k."""
    T = _tangent_basis(K)  # (n, d-1, d)
    X = T[:, :, :, None] * K[:, None, None, :]  # v̂ ⊗ k, (n, d-1, d, d)
    h = _FD * max(float(np.linalg.norm(L)), law.delta)
    M = (_tau(law, L + h * X, A, p) - _tau(law, L - h * X, A, p)) / (2.0 * h)
    hp = _FD * p
    tau_p = (_tau(law, L, A, p + hp) - _tau(law, L, A, p - hp)) / (2.0 * hp)
    Mk = np.einsum("nbij,nj->nbi", M, K)
    kMk = np.einsum("nbi,ni->nb", Mk, K)
    tpk = np.einsum("ij,nj->ni", tau_p, K)
    denom = 1.0 - np.einsum("ni,ni->n", tpk, K)
    with np.errstate(divide="ignore", invalid="ignore"):
        V = Mk + tpk[:, None, :] * (kMk / denom[:, None])[..., None]
    G = np.einsum("nai,nbi->nab", T, V)
    G = np.where(np.isfinite(G), G, -np.inf)
    eig = np.linalg.eigvals(np.nan_to_num(G, neginf=-1e300)).real.min(axis=-1)
    return eig, denom


def short_wave_stability(
    law: StressLaw | N1StressLaw,
    L: ArrayLike,
    A: ArrayLike | None,
    p: float,
    n_directions: int = 720,
    tol: float = 1e-7,
) -> ShortWaveStability:
    """Hadamard stability of a homogeneous state (L, A, p) at fixed fabric, over all wave directions.

    See the module docstring (point 3) for the linearisation; G is built from
    central differences of :func:`~granular_fem.stress.deviatoric_stress`, so it
    applies to any StressLaw (and :class:`~granular_fem.n1_stress.N1StressLaw`), in 2-D and 3-D. In 2-D
    the worst direction of the coarse scan is refined on a finer grid.

    Args:
        law: the stress law.
        L: base velocity gradient (d, d), isochoric (tr L = 0).
        A: fabric (d, d), or ``None`` if the law does not depend on it.
        p: base pressure, Pa, > 0.
        n_directions: number of wave directions in the scan.
        tol: min_modulus below -tol counts as ill-posed.

    Returns:
        A :class:`ShortWaveStability`.
    """
    L = np.asarray(L, dtype=float)
    d = L.shape[-1]
    if L.shape != (d, d) or d not in (2, 3):
        raise ValueError(f"short_wave_stability: L has shape {L.shape}; expected (d, d), d = 2 or 3")
    if abs(np.trace(L)) > 1e-12 * max(1.0, float(np.linalg.norm(L))):
        raise ValueError("short_wave_stability: the base flow must be isochoric (tr L = 0)")
    A = None if A is None else np.asarray(A, dtype=float)
    K = _directions(d, n_directions)
    eig, denom = _growth_moduli(law, L, A, p, K)
    if d == 2:  # refine around the worst direction
        k = int(np.argmin(eig))
        theta0 = math.atan2(K[k, 1], K[k, 0])
        dtheta = np.pi / n_directions
        theta = theta0 + np.linspace(-dtheta, dtheta, 201)
        K2 = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        eig2, denom2 = _growth_moduli(law, L, A, p, K2)
        K, eig, denom = np.concatenate([K, K2]), np.concatenate([eig, eig2]), np.concatenate([denom, denom2])
    tau = _tau(law, L, A, p)
    eta_eff = float(np.linalg.norm(tau)) / (2.0 * float(regularised_norm(strain_rate(L), law.delta)))
    if eta_eff <= 0.0:
        raise ValueError("short_wave_stability: the stress vanishes at this state (mu = 0 or phi = 0)")
    moduli = eig / eta_eff
    k = int(np.argmin(moduli))
    min_denom = float(denom.min())
    if min_denom <= 0.0:
        ok = False
        kd = K[int(np.argmin(denom))]
        reason = (
            f"1 - k.(d tau/d p).k = {min_denom:.3g} <= 0 for k = {np.round(kd, 4).tolist()}: the pressure "
            "perturbation of that wave is not determined (the normal stress does not rise with p): ill-posed"
        )
    elif moduli[k] < -tol:
        ok = False
        reason = (
            f"min Re eig G/eta_eff = {moduli[k]:.4g} < 0 for k = {np.round(K[k], 4).tolist()}: that short "
            "wave grows at a rate proportional to |k|^2 (Hadamard ill-posed)"
        )
    else:
        ok = True
        reason = (
            f"min Re eig G/eta_eff = {moduli[k]:.4g} >= 0: every short wave decays "
            "(well-posed at fixed fabric)"
        )
    return ShortWaveStability(ok, reason, float(moduli[k]), K[k].copy(), min_denom, eta_eff, K, moduli)


# ---------------------------------------------------------------------------
# 4. fabric softening along the homogeneous path
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FabricSoftening:
    """dτ12/dγ along a homogeneous simple-shear fabric path A(γ).

    Attributes:
        well_posed: False when the path softens (H < 0) and τ12 is rate-independent
            (growth ∝ |k|); True otherwise (a softening path with τ_γ̇ > 0 is a
            localisation instability of bounded growth rate, not ill-posed).
        reason: a sentence saying why.
        softening: True if H < 0 somewhere on the path.
        strain: γ, (n,).
        tau12: τ12(γ), Pa, (n,).
        modulus: H = dτ12/dγ, Pa, (n,) (second-order differences).
        min_modulus: min H, Pa.
        strain_at_min: γ where H is smallest.
        softening_range: (start, end) of the first stretch of strain with H < 0, or None.
        dtau12_dgamma_dot_at_min: τ_γ̇ = ∂τ12/∂γ̇ at fixed fabric, at strain_at_min, Pa s.
        growth_rate_bound: -H_min/τ_γ̇ (1/s) when softening with τ_γ̇ > 0, else None
            (inf when rate-independent).
    """

    well_posed: bool
    reason: str
    softening: bool
    strain: np.ndarray
    tau12: np.ndarray
    modulus: np.ndarray
    min_modulus: float
    strain_at_min: float
    softening_range: tuple[float, float] | None
    dtau12_dgamma_dot_at_min: float
    growth_rate_bound: float | None


def fabric_softening_modulus(
    law: StressLaw,
    strain: ArrayLike,
    A_path: ArrayLike,
    p: float = 1.0,
    gamma_dot: float = 1.0,
    *,
    hold: Hold = "p",
) -> FabricSoftening:
    """Softening modulus H = dτ12/dγ along a homogeneous fabric path (``MODEL.md`` section 7).

    Args:
        law: the stress law.
        strain: shear strain γ along the path, increasing, (n,).
        A_path: the fabric at each strain, (n, d, d) (e.g. from the homogeneous
            model; the rate does not matter, the fabric evolves with strain).
        p: pressure (hold="p") or confining normal stress -T22 (hold="T22"), Pa.
        gamma_dot: shear rate γ̇ > 0 at which τ12 is evaluated, 1/s.
        hold: ``"p"`` or ``"T22"``.

    Returns:
        A :class:`FabricSoftening`.
    """
    _check_hold(hold)
    strain = np.asarray(strain, dtype=float)
    A_path = np.asarray(A_path, dtype=float)
    if strain.ndim != 1 or strain.size < 3 or A_path.shape[:1] != strain.shape:
        raise ValueError(
            f"fabric_softening_modulus: strain {strain.shape} and A_path {A_path.shape} must be (n,) and "
            "(n, d, d) with n >= 3"
        )
    if np.any(np.diff(strain) <= 0.0):
        raise ValueError("fabric_softening_modulus: strain must be strictly increasing")
    d = A_path.shape[-1]
    tau12, _ = _plane_shear_tau12(law, A_path, p, gamma_dot, d, hold)
    tau12 = np.broadcast_to(tau12, strain.shape).astype(float)  # a law without fabric gives one value
    H = np.gradient(tau12, strain)
    soft = H < -1e-9 * float(np.max(np.abs(tau12)))
    k = int(np.argmin(H))
    rate = shear_rate_sensitivity(law, A_path[k], p, gamma_dot, hold=hold)
    softening = bool(soft.any())
    window = None
    if softening:  # the first contiguous stretch of softening
        first = int(np.argmax(soft))
        last = first
        while last + 1 < soft.size and soft[last + 1]:
            last += 1
        window = (float(strain[first]), float(strain[last]))
    bound = None
    if not softening:
        ok, reason = True, "tau12 does not fall along the fabric path (no fabric softening)"
    elif rate.relative > _RATE_TOL:
        assert window is not None  # set above when softening
        bound = -float(H[k]) / rate.dtau12_dgamma_dot
        ok = True
        reason = (
            f"fabric softening for strain in [{window[0]:.3g}, {window[1]:.3g}] (min H = {H[k]:.4g}): shear "
            f"localises with a growth rate bounded by -H/tau_gamma_dot = {bound:.3g} 1/s; results must be "
            "checked under mesh refinement"
        )
    else:
        assert window is not None  # set above when softening
        bound = math.inf
        ok = False
        reason = (
            f"fabric softening for strain in [{window[0]:.3g}, {window[1]:.3g}] (min H = {H[k]:.4g}) with a "
            "rate-independent tau12 (d tau12/d gamma_dot ~ 0): layered waves grow at a rate proportional "
            "to |k| (Hadamard ill-posed); results depend on the mesh"
        )
    return FabricSoftening(
        ok,
        reason,
        softening,
        strain,
        tau12,
        H,
        float(H[k]),
        float(strain[k]),
        window,
        rate.dtau12_dgamma_dot,
        bound,
    )

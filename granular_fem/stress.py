"""The anisotropic μ(I) stress law, one definition for d = 2 and 3, on NumPy batches and as UFL.

``MODEL.md`` section 3 (thesis eqs. 2.20, 2.29, 3.10–3.12):

    T = -p 1 + τ,
    τ = c p μ(I) φ [ N + η (N A + A N - (2/d)(N:A) 1) + ν w (A - 1/d) ],

with ``N = D/|D|_δ``, ``|D|_δ = sqrt(D:D + δ²)``, ``γ̇ = sqrt(2)|D|_δ``,
``I = γ̇ d_g / sqrt(p/ρ_s)`` (:mod:`granular_fem.kinematics`) and

* ``c = sqrt(2)`` (default), so that φ = 1, η = ν = 0 is exactly Jop's μ(I) law
  ``τ = μ p 2D/sqrt(2 D:D)``, i.e. T12 = μ p in simple shear. The thesis's own
  form (c = 1 in this notation) gives T12 = μ p/sqrt(2) (its eq. 2.36); thesis
  values convert as ``φ_library = φ_thesis/sqrt(2)`` (:func:`phi_from_thesis`),
  η and ν unchanged, and then reproduce the thesis's stresses exactly.
* the weight of the ν-term: ``w = |D|/|D|_δ`` (``nu_weight="unit"``, the default:
  dimensionless, zero at rest, rate-independent while flowing) or
  ``w = |D|/γ̇_ref`` (``"rate"``, the thesis's ``|D| A^dev``, which is not
  dimensionless and, with ν = η < 0, makes τ12 fall as γ̇ rises at fixed fabric:
  ``MODEL.md`` section 7 and :mod:`granular_fem.wellposed`).

Special cases:

* isotropic μ(I) (spheres, r_g = 0): φ = 1, η = ν = 0; no fabric is needed
  (:meth:`StressLaw.isotropic`);
* thesis 3-D law (2.29): ν = 0 (:meth:`StressLaw.thesis_3d`). In simple shear it
  gives N1 = T11 - T22 = 0 for every A (N A + A N has equal 11 and 22 entries),
  and N2 ∝ η A12: the thesis's T11 "deficit" is structural (``MODEL.md`` section 7);
* thesis 2-D law (3.12): ν = η (:meth:`StressLaw.thesis_2d`, thesis eq. 3.11);
* extension (``MODEL.md`` section 7): ν ≠ 0 in 3-D, normally with the "unit"
  weight, adds a rate-independent A^dev term (a further term of the
  representation 2.18) that gives N1 ≠ 0. It is not part of the thesis's 3-D law
  (its dissipation argument sets ν = 0) and its dissipation must be checked
  pointwise with :func:`dissipation_density`.

Dissipation (thesis 2.21–2.25), for isochoric flow (tr D = 0):

    T:D = c p μ φ [ |D|²/|D|_δ + 2η (D²:A)/|D|_δ + ν w (A - 1/d):D ]
        = c p μ φ (|D|²/|D|_δ) F,   F = A:(1 + 2η N̂² + ν ω N̂),

with N̂ = D/|D| (traceless, unit) and ω = w |D|_δ/|D| (1 for the "unit" weight,
|D|_δ/γ̇_ref for "rate"). F is linear in A, so over the unit-trace PSD fabrics
its minimum is the smallest eigenvalue of 1 + 2η N̂² + ν ω N̂, i.e. the minimum
of g(x) = 1 + 2η x² + ν ω x over the eigenvalues x of N̂. These lie in
[-√(2/3), √(2/3)] in 3-D (the ends are uniaxial extension and compression) and
are exactly ±1/√2 in 2-D. The exact conditions for T:D ≥ 0 for every fabric and
every isochoric flow (:func:`dissipation_margin`, :func:`is_dissipative`,
:func:`dissipation_region`; derivation in docs/calibration.md, "The exact
dissipation bound"):

* ν = 0: η ≥ -3/4 in 3-D, η ≥ -1 in 2-D (:data:`ETA_MIN`). The thesis's η ≥ -1/2
  (its 2.25–2.28, and ``MODEL.md`` section 5) is sufficient, not exact: it
  treats D² as an arbitrary PSD tensor, but a traceless D has
  λ_max(D²) ≤ (2/3)|D|²;
* 3-D, "unit" weight: |ν| ≤ √(3/2)(1 + 4η/3) for -3/4 ≤ η ≤ 3/4, ν² ≤ 8η beyond;
* 2-D: 1 + η ≥ |ν| ω/√2 (the thesis's 2-D law ν = η, "unit": η ≥ -(2 - √2));
* "rate" weight: ω grows without bound with the rate, so no ν ≠ 0 is
  dissipative at every rate (at a given rate, the region above with that ω).

At a given fabric A (ν = 0) the binding flow is the uniaxial extension along
A's principal axes that maximises N̂²:A = (1 + S_e)/3, S_e = √(3/2)|A^dev| ∈ [0, 1]
(3-D), so T:D ≥ 0 for every flow at that fabric ⇔ η ≥ -3/(2(1 + S_e))
(:func:`eta_min_at_fabric`); in 2-D N̂² = 1/2 and the bound is -1 at every fabric.

:class:`StressLaw` checks its (η, ν) against this region (3-D's, the smaller,
when ``dim`` is None). For the "rate" weight it checks the rate-free part (η);
the ν-term's rate limit (``ω ≤ √2 (1 + η)/|ν|`` in 2-D) is a property of the
flow, checked pointwise by the FE problems through :func:`dissipation_density`.

Conventions: L = grad v, ``L[i, j] = ∂v_i/∂x_j``; d is read from L's shape.
On NumPy, tensors are arrays of shape (..., d, d) and scalars broadcast over the
leading axes; on UFL, tensors are UFL expressions of shape (d, d).
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .backend import NUMPY, ArrayNamespace, Scalar, Tensor
from .friction import FrictionLaw
from .kinematics import inertial_number, regularised_norm, shear_rate, strain_rate
from .options import NuWeight

__all__ = [
    "StressLaw",
    "NonDissipativeWarning",
    "NU_WEIGHTS",
    "deviatoric_stress",
    "cauchy_stress",
    "inertial_number_of",
    "nu_term_weight",
    "dissipation_density",
    "stress_over_pressure",
    "phi_from_thesis",
    "ETA_MIN",
    "DissipationRegion",
    "dissipation_region",
    "dissipation_margin",
    "is_dissipative",
    "eta_min_at_fabric",
]

SQRT2 = math.sqrt(2.0)
NU_WEIGHTS = ("unit", "rate")
ETA_MIN: dict[int, float] = {2: -1.0, 3: -0.75}
"""The exact bound on η for ν = 0, per dimension: T:D ≥ 0 for every fabric and flow ⇔ η ≥ ETA_MIN[d]."""

_X3 = math.sqrt(2.0 / 3.0)  # the largest |eigenvalue| of a traceless unit tensor in 3-D
_X2 = 1.0 / SQRT2  # |eigenvalue| of a traceless unit tensor in 2-D


class NonDissipativeWarning(UserWarning):
    """Built with (η, ν) outside the exact dissipation region (T:D < 0 somewhere, thesis 2.21)."""


def phi_from_thesis(phi_thesis: float, c: float = SQRT2) -> float:
    """φ of this library for the thesis's φ: φ_library = φ_thesis/c (= φ_thesis/sqrt(2)).

    The thesis's law has no factor c; with ``c·φ_library = φ_thesis`` every term of
    τ is the thesis's (``MODEL.md`` section 3). Thesis Table 3.2: 4.01 → 2.836.
    """
    return phi_thesis / c


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"StressLaw: {name} = {value!r} must be a real number")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"StressLaw: {name} = {value!r} must be finite (NaN and Inf are rejected)")
    return value


@dataclass(frozen=True)
class StressLaw:
    """Parameters of the anisotropic stress law τ(L, A, p) (``MODEL.md`` section 3).

    Attributes:
        friction: the friction law μ(I) (:mod:`granular_fem.friction`).
        phi: φ, interlocking factor, dimensionless, ≥ 0 (library convention:
            φ_thesis/sqrt(2), see :func:`phi_from_thesis`).
        eta: η, alignment parameter, dimensionless; with ν, inside the exact
            dissipation region (:func:`dissipation_region`: η ≥ -3/4 in 3-D for
            ν = 0) unless ``allow_non_dissipative``.
        nu: ν, weight of the A^dev term, dimensionless (thesis 3-D: 0; 2-D: η).
        nu_weight: ``"unit"`` (w = |D|/|D|_δ) or ``"rate"`` (w = |D|/γ̇_ref).
        gamma_dot_ref: γ̇_ref, 1/s, > 0; only used by ``"rate"``.
        delta: δ of |D|_δ = sqrt(D:D + δ²), 1/s, > 0.
        d_g: grain diameter, m, > 0.
        rho_s: grain density, kg/m³, > 0.
        c: normalisation, dimensionless, > 0; sqrt(2) makes φ = 1, η = ν = 0 Jop's law.
        allow_non_dissipative: accept (η, ν) outside the dissipation region with a
            :class:`NonDissipativeWarning` instead of an error (unconstrained 3-D fits
            to DEM data give η < -3/4 for long grains).
        dim: the spatial dimension the law was made for (2 or 3), or None for
            either; :meth:`thesis_2d` sets 2, :meth:`thesis_3d` 3, and the FE
            problems refuse a law made for the other dimension.
    """

    friction: FrictionLaw
    phi: float = 1.0
    eta: float = 0.0
    nu: float = 0.0
    nu_weight: NuWeight = "unit"
    gamma_dot_ref: float = 1.0
    delta: float = 1e-6
    d_g: float = 1.0
    rho_s: float = 1.0
    c: float = SQRT2
    allow_non_dissipative: bool = False
    dim: int | None = None

    def __post_init__(self) -> None:
        f = self.friction
        if not (callable(getattr(f, "mu", None)) and callable(getattr(f, "dmu_dI", None))):
            raise ValueError(
                f"StressLaw: friction = {f!r} is not a friction law (needs mu(I, xp) and dmu_dI(I, xp); "
                "see granular_fem.friction)"
            )
        for name in ("phi", "eta", "nu", "gamma_dot_ref", "delta", "d_g", "rho_s", "c"):
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        for name in ("gamma_dot_ref", "delta", "d_g", "rho_s", "c"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"StressLaw: {name} = {getattr(self, name)!r} must be positive (> 0)")
        if self.phi < 0.0:
            raise ValueError(
                f"StressLaw: phi = {self.phi!r} is negative; valid range phi >= 0 "
                "(dissipation inequality, thesis 2.25)"
            )
        if not isinstance(self.allow_non_dissipative, bool):
            raise ValueError(
                f"StressLaw: allow_non_dissipative = {self.allow_non_dissipative!r} must be True or False"
            )
        if self.dim not in (None, 2, 3):
            raise ValueError(f"StressLaw: dim = {self.dim!r}; use 2, 3 or None")
        if self.nu_weight not in NU_WEIGHTS:
            raise ValueError(
                f"StressLaw: nu_weight = {self.nu_weight!r} is unknown; "
                f"valid: {', '.join(map(repr, NU_WEIGHTS))}"
            )
        d = 3 if self.dim is None else self.dim
        nu = self.nu if self.nu_weight == "unit" else 0.0  # "rate": its rate limit is the flow's
        if dissipation_margin(self.eta, nu, d) < 0.0:
            region = dissipation_region(d, self.nu_weight)
            message = (
                f"StressLaw: (eta, nu) = ({self.eta!r}, {self.nu!r}) is outside the exact dissipation "
                f"region of the {d}-D law ({region.description}): T:D < 0 for some fabric and flow "
                "(docs/calibration.md, 'The exact dissipation bound')"
            )
            if not self.allow_non_dissipative:
                raise ValueError(message + "; pass allow_non_dissipative=True to accept it")
            warnings.warn(
                message + "; accepted (allow_non_dissipative=True)", NonDissipativeWarning, stacklevel=3
            )

    @classmethod
    def isotropic(cls, friction: FrictionLaw, **kw: Any) -> StressLaw:
        """The isotropic μ(I) law (spheres, r_g = 0): φ = 1, η = ν = 0; τ = μ p 2D/(sqrt(2)|D|_δ)."""
        _no_overrides("isotropic", kw, ("phi", "eta", "nu"))
        return cls(friction, phi=1.0, eta=0.0, nu=0.0, **kw)

    @classmethod
    def thesis_3d(cls, friction: FrictionLaw, phi: float, eta: float, **kw: Any) -> StressLaw:
        """The thesis's 3-D law (eq. 2.29): ν = 0; φ in library units (φ_thesis/sqrt(2))."""
        _no_overrides("thesis_3d", kw, ("nu",))
        kw.setdefault("dim", 3)
        return cls(friction, phi=phi, eta=eta, nu=0.0, **kw)

    @classmethod
    def thesis_2d(
        cls, friction: FrictionLaw, phi: float, eta: float, nu_weight: NuWeight = "unit", **kw: Any
    ) -> StressLaw:
        """The thesis's 2-D law (eq. 3.12): ν = η (eq. 3.11); φ in library units (φ_thesis/sqrt(2)).

        ``nu_weight="rate"`` with ``gamma_dot_ref=1`` is the thesis's |D| A^dev term
        literally; the default ``"unit"`` is the dimensionless weight of ``MODEL.md``.
        """
        _no_overrides("thesis_2d", kw, ("nu",))
        kw.setdefault("dim", 2)
        return cls(friction, phi=phi, eta=eta, nu=eta, nu_weight=nu_weight, **kw)

    def check_dimension(self, d: int) -> None:
        """Raise if the law was made for another spatial dimension than d."""
        if self.dim is not None and self.dim != d:
            raise ValueError(
                f"StressLaw: this law was made for {self.dim}-D (thesis_{self.dim}d) and the mesh is {d}-D; "
                f"build it with StressLaw.thesis_{d}d (the 2-D law has ν = η, the 3-D law ν = 0), or set "
                "dim=None to use it anyway"
            )

    @property
    def is_isotropic(self) -> bool:
        """True for the isotropic μ(I) law (φ = 1, η = ν = 0): no fabric is needed."""
        return self.phi == 1.0 and self.eta == 0.0 and self.nu == 0.0

    @property
    def needs_fabric(self) -> bool:
        """True when τ depends on A (η ≠ 0 or ν ≠ 0)."""
        return self.eta != 0.0 or self.nu != 0.0


def _no_overrides(method: str, kw: dict[str, Any], fixed: tuple[str, ...]) -> None:
    clash = [k for k in fixed if k in kw]
    if clash:
        raise ValueError(
            f"StressLaw.{method}: {', '.join(clash)} is fixed by this constructor and cannot be given"
        )


def _shape(T: Tensor) -> tuple[int, ...]:
    shape = getattr(T, "ufl_shape", None)
    return tuple(shape) if shape is not None else np.shape(T)


def _dimension(L: Tensor) -> int:
    shape = _shape(L)
    if len(shape) < 2 or shape[-1] != shape[-2] or shape[-1] not in (2, 3):
        raise ValueError(f"velocity gradient L has shape {shape}; expected (..., d, d) with d = 2 or 3")
    return shape[-1]


def _fabric(law: StressLaw, A: Tensor | None, d: int) -> Tensor | None:
    """A, checked; ``None`` is accepted only when the law does not depend on A."""
    if A is None:
        if law.needs_fabric:
            raise ValueError(
                f"the stress law depends on the fabric (eta = {law.eta}, nu = {law.nu}): A must be given"
            )
        return None
    if _shape(A)[-2:] != (d, d):
        raise ValueError(f"fabric A has shape {_shape(A)}; expected (..., {d}, {d}) to match L")
    return A


def _check_pressure(p: Scalar, xp: ArrayNamespace) -> None:
    if xp is NUMPY and not np.all(np.asarray(p) > 0.0):
        raise ValueError("pressure p must be positive (> 0) everywhere: I = γ̇ d_g/sqrt(p/ρ_s) needs p > 0")


def _flow_norm(D: Tensor, xp: ArrayNamespace) -> Scalar:
    """|D| = sqrt(D:D), written so that its UFL derivative at rest is 0 instead of 0/0."""
    DD = xp.inner(D, D)
    return xp.where(xp.gt(DD, 0.0), xp.sqrt(DD), 0.0)


def nu_term_weight(law: StressLaw, L: Tensor, xp: ArrayNamespace = NUMPY) -> Scalar:
    """Weight w of the ν-term: |D|/|D|_δ ("unit") or |D|/γ̇_ref ("rate"); ``MODEL.md`` section 3.

    The "rate" weight is the thesis's ``‖D‖`` in front of ``ν A^dev`` (eqs. 2.20, 3.10, 3.12).
    """
    D = strain_rate(L, xp)
    if law.nu_weight == "unit":
        return _flow_norm(D, xp) / regularised_norm(D, law.delta, xp)
    return _flow_norm(D, xp) / law.gamma_dot_ref


def inertial_number_of(law: StressLaw, L: Tensor, p: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
    """I = γ̇ d_g/sqrt(p/ρ_s) with γ̇ = sqrt(2)|D|_δ (``MODEL.md`` section 1; Jop et al. 2006).

    The thesis's eq. 1.5 uses |D^dev| in place of γ̇, smaller by sqrt(2).
    """
    _check_pressure(p, xp)
    D = strain_rate(L, xp)
    return inertial_number(shear_rate(D, law.delta, xp), p, law.d_g, law.rho_s, xp)


def deviatoric_stress(
    law: StressLaw, L: Tensor, A: Tensor | None, p: Scalar, xp: ArrayNamespace = NUMPY
) -> Tensor:
    """τ = c p μ(I) φ [N + η (N A + A N - (2/d)(N:A) 1) + ν w (A - 1/d)] (thesis 2.20, 2.29, 3.12).

    τ is traceless and objective (τ(Q L Qᵀ, Q A Qᵀ) = Q τ Qᵀ for orthogonal Q).

    Args:
        law: the stress-law parameters.
        L: velocity gradient grad v, (..., d, d) array or UFL (d, d); d = 2 or 3.
        A: fabric tensor (tr A = 1), same shape as L; ``None`` only if the law
            does not depend on it (η = ν = 0, e.g. :meth:`StressLaw.isotropic`).
        p: pressure, Pa, > 0 (array broadcasting over L's leading axes, or UFL scalar).
        xp: :data:`~granular_fem.backend.NUMPY` or :data:`~granular_fem.backend.UFL`.

    Returns:
        τ, Pa, same kind and shape as L.
    """
    d = _dimension(L)
    A = _fabric(law, A, d)
    _check_pressure(p, xp)
    D = strain_rate(L, xp)
    N = xp.smul(1.0 / regularised_norm(D, law.delta, xp), D)
    one = xp.identity(d)
    bracket = N
    if law.eta != 0.0:
        sym = xp.dot(N, A) + xp.dot(A, N) - xp.smul((2.0 / d) * xp.inner(N, A), one)
        bracket = bracket + law.eta * sym
    if law.nu != 0.0:
        bracket = bracket + xp.smul(law.nu * nu_term_weight(law, L, xp), A - one / d)
    mu = law.friction.mu(inertial_number_of(law, L, p, xp), xp)
    return xp.smul(law.c * law.phi * p * mu, bracket)


def cauchy_stress(
    law: StressLaw, L: Tensor, A: Tensor | None, p: Scalar, xp: ArrayNamespace = NUMPY
) -> Tensor:
    """T = -p 1 + τ (thesis 2.16); arguments as :func:`deviatoric_stress`."""
    d = _dimension(L)
    return deviatoric_stress(law, L, A, p, xp) - xp.smul(p, xp.identity(d))


def dissipation_density(
    law: StressLaw, L: Tensor, A: Tensor | None, p: Scalar, xp: ArrayNamespace = NUMPY
) -> Scalar:
    """T:D = c p μ φ [|D|²/|D|_δ + 2η (D²:A)/|D|_δ + ν w (A - 1/d):D] (``MODEL.md`` 3; thesis 2.23, 3.14).

    The closed formula equals T:D for isochoric flow (tr D = 0), where the
    pressure and the (2/d)(N:A) 1 term do no work; it is the intrinsic
    dissipation of the law (W/m³). For a discrete velocity with div v ≠ 0 it
    differs from T:D by -p tr D - c p μ φ η (2/d)(N:A) tr D. Arguments as
    :func:`deviatoric_stress`.
    """
    d = _dimension(L)
    A = _fabric(law, A, d)
    _check_pressure(p, xp)
    D = strain_rate(L, xp)
    Dd = regularised_norm(D, law.delta, xp)
    value = xp.inner(D, D) / Dd
    if law.eta != 0.0:
        value = value + 2.0 * law.eta * xp.inner(xp.dot(D, D), A) / Dd
    if law.nu != 0.0:
        value = value + law.nu * nu_term_weight(law, L, xp) * xp.inner(A - xp.identity(d) / d, D)
    mu = law.friction.mu(inertial_number_of(law, L, p, xp), xp)
    return law.c * law.phi * p * mu * value


def stress_over_pressure(law: StressLaw, L: ArrayLike, A: ArrayLike | None, p: float = 1.0) -> np.ndarray:
    """T/p on NumPy arrays (L, A of shape (..., d, d)); p enters through I = γ̇ d_g/sqrt(p/ρ_s)."""
    L = np.asarray(L, dtype=float)
    A = None if A is None else np.asarray(A, dtype=float)
    p_arr = np.asarray(p, dtype=float)
    return cauchy_stress(law, L, A, p_arr) / p_arr[..., None, None]


# ----------------------------------------------------------------------------
# The exact dissipation region (module docstring; docs/calibration.md)
# ----------------------------------------------------------------------------


def _check_region_args(d: int, nu_weight: NuWeight) -> None:
    if d not in (2, 3):
        raise ValueError(f"dissipation region: d = {d!r}; use 2 or 3")
    if nu_weight not in NU_WEIGHTS:
        raise ValueError(
            f"dissipation region: nu_weight = {nu_weight!r} is unknown; "
            f"valid: {', '.join(map(repr, NU_WEIGHTS))}"
        )


def dissipation_margin(
    eta: ArrayLike, nu: ArrayLike = 0.0, d: int = 3, omega: ArrayLike = 1.0
) -> float | np.ndarray:
    """The minimum of F over every unit-trace PSD fabric A and isochoric flow direction N̂ (module docstring).

    F = A:(1 + 2η N̂² + ν ω N̂) = T:D / (c p μ φ |D|²/|D|_δ), so T:D ≥ 0 for every
    fabric and flow ⇔ the margin is ≥ 0. Its value is min g(x), g(x) = 1 + 2η x² + ν ω x,
    over the eigenvalues x of a traceless unit N̂:

    * 3-D, x ∈ [-√(2/3), √(2/3)]: min(1 + 4η/3 - |ν ω| √(2/3), 1 - (ν ω)²/(8η) if η > 0
      and the vertex |ν ω|/(4η) ≤ √(2/3));
    * 2-D, x = ±1/√2: 1 + η - |ν ω|/√2.

    Args:
        eta: η (scalar or array, broadcast with ν).
        nu: ν.
        d: 2 or 3.
        omega: ω = w |D|_δ/|D|, 1 for the "unit" weight, |D|_δ/γ̇_ref for "rate".

    Returns:
        The margin (float or array): ≥ 0 exactly where the law dissipates for every A, N.
    """
    _check_region_args(d, "unit")
    eta = np.asarray(eta, dtype=float)
    b = np.abs(np.asarray(nu, dtype=float) * np.asarray(omega, dtype=float))
    if d == 2:
        out = 1.0 + eta - b * _X2
    else:
        out = 1.0 + 4.0 * eta / 3.0 - b * _X3
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = (eta > 0.0) & (b <= 4.0 * eta * _X3)
            vertex = np.where(inside, 1.0 - b**2 / (8.0 * np.where(eta > 0.0, eta, 1.0)), np.inf)
        out = np.minimum(out, vertex)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class DissipationRegion:
    """The exact set of (η, ν) for which T:D ≥ 0 for every fabric and every isochoric flow.

    Attributes:
        d: 2 or 3.
        nu_weight: "unit" or "rate" (rate: only ν = 0 is dissipative at every rate).
    """

    d: int
    nu_weight: NuWeight = "unit"

    def __post_init__(self) -> None:
        _check_region_args(self.d, self.nu_weight)

    @property
    def eta_min(self) -> float:
        """The smallest admissible η (reached with ν = 0): -3/4 in 3-D, -1 in 2-D."""
        return ETA_MIN[self.d]

    def nu_max(self, eta: ArrayLike) -> float | np.ndarray:
        """The largest admissible |ν| at η (NaN below :attr:`eta_min`).

        3-D "unit": √(3/2)(1 + 4η/3) for η ≤ 3/4, √(8η) beyond (the two meet at
        η = 3/4, ν = √6, where the vertex of g leaves [-√(2/3), √(2/3)]); 2-D "unit":
        √2 (1 + η); "rate": 0.
        """
        eta = np.asarray(eta, dtype=float)
        if self.nu_weight == "rate":
            value = np.zeros_like(eta)
        elif self.d == 2:
            value = SQRT2 * (1.0 + eta)
        else:
            value = np.where(
                eta <= 0.75, math.sqrt(1.5) * (1.0 + 4.0 * eta / 3.0), np.sqrt(8.0 * np.maximum(eta, 0.0))
            )
        value = np.where(eta >= self.eta_min, value, np.nan)
        return float(value) if value.ndim == 0 else value

    def contains(self, eta: ArrayLike, nu: ArrayLike = 0.0, tol: float = 0.0) -> bool | np.ndarray:
        """Whether (η, ν) lies in the region (margin ≥ -tol; "rate": ν = 0 and η ≥ η_min)."""
        if self.nu_weight == "rate":
            ok = (np.asarray(nu) == 0.0) & (np.asarray(eta, dtype=float) >= self.eta_min - tol)
        else:
            ok = np.asarray(dissipation_margin(eta, nu, self.d)) >= -tol
        return bool(ok) if np.ndim(ok) == 0 else ok

    @property
    def description(self) -> str:
        """The region in words (for messages)."""
        if self.nu_weight == "rate":
            return f"eta >= {self.eta_min:g} and nu = 0 (the 'rate' weight: no nu != 0 at every rate)"
        if self.d == 2:
            return "1 + eta >= |nu|/sqrt(2) (nu = 0: eta >= -1)"
        return "eta >= -3/4, |nu| <= sqrt(3/2)(1 + 4 eta/3) up to eta = 3/4, nu^2 <= 8 eta beyond"


def dissipation_region(d: int, nu_weight: NuWeight = "unit") -> DissipationRegion:
    """The exact (η, ν) dissipation region of the law in d dimensions (:class:`DissipationRegion`)."""
    return DissipationRegion(d, nu_weight)


def is_dissipative(eta: float, nu: float = 0.0, d: int = 3, nu_weight: NuWeight = "unit") -> bool:
    """T:D ≥ 0 for every fabric and every isochoric flow (at every rate for the "rate" weight)?

    The exact condition (module docstring): e.g. 3-D, ν = 0: η ≥ -3/4.
    """
    return bool(dissipation_region(d, nu_weight).contains(eta, nu))


def eta_min_at_fabric(A: ArrayLike) -> float | np.ndarray:
    """The smallest η (ν = 0) for which T:D ≥ 0 for every isochoric flow at the fabric A.

    3-D: η ≥ -3/(2(1 + S_e)), S_e = √(3/2)|A^dev| (0 isotropic, 1 fully aligned), since
    max over traceless unit N̂ of N̂²:A = 1/3 + max N̂²:A^dev = (1 + S_e)/3 (reached by a
    uniaxial N̂ coaxial with A; von Neumann's trace inequality rules out others).
    2-D: N̂² = 1/2 for every traceless unit N̂, so the bound is -1 at every fabric.

    Args:
        A: fabric (..., d, d), tr A = 1.

    Returns:
        η_min (float, or array over the leading axes).
    """
    A = np.asarray(A, dtype=float)
    d = A.shape[-1]
    if A.ndim < 2 or A.shape[-2] != d or d not in (2, 3):
        raise ValueError(f"eta_min_at_fabric: A has shape {A.shape}; expected (..., d, d) with d = 2 or 3")
    if d == 2:
        out = np.full(A.shape[:-2], -1.0)
    else:
        tr = np.trace(A, axis1=-2, axis2=-1)
        dev = A - tr[..., None, None] * np.eye(3) / 3.0
        S_e = math.sqrt(1.5) * np.sqrt(np.einsum("...ij,...ij->...", dev, dev))
        out = -3.0 / (2.0 * (1.0 + S_e))
    return float(out) if out.ndim == 0 else out

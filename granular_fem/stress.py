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

    T:D = c p μ φ [ |D|²/|D|_δ + 2η (D²:A)/|D|_δ + ν w (A - 1/d):D ].

With ν = 0 it is ≥ 0 for every fabric when φ ≥ 0 and 1 + 2η a ≥ 0 for every
eigenvalue a ≤ 1 of A, i.e. η ≥ -1/2 (thesis 2.28); the library enforces this
3-D bound in every dimension (in 2-D, D² = |D|²/2 · 1 for traceless D, so the
η-term alone only needs η ≥ -1). With ν ≠ 0 (thesis 3.14) the sign can only be
checked pointwise.

Conventions: L = grad v, ``L[i, j] = ∂v_i/∂x_j``; d is read from L's shape.
On NumPy, tensors are arrays of shape (..., d, d) and scalars broadcast over the
leading axes; on UFL, tensors are UFL expressions of shape (d, d).
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass

import numpy as np

from .backend import NUMPY
from .friction import FrictionLaw
from .kinematics import inertial_number, regularised_norm, shear_rate, strain_rate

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
]

SQRT2 = math.sqrt(2.0)
NU_WEIGHTS = ("unit", "rate")
ETA_MIN = -0.5  # thesis 2.28: 1 + 2η a_j ≥ 0 for every eigenvalue a_j ≤ 1 of A


class NonDissipativeWarning(UserWarning):
    """A StressLaw was built with parameters that can violate T:D ≥ 0 (thesis 2.21)."""


def phi_from_thesis(phi_thesis: float, c: float = SQRT2) -> float:
    """φ of this library for the thesis's φ: φ_library = φ_thesis/c (= φ_thesis/sqrt(2)).

    The thesis's law has no factor c; with ``c·φ_library = φ_thesis`` every term of
    τ is the thesis's (``MODEL.md`` section 3). Thesis Table 3.2: 4.01 → 2.836.
    """
    return phi_thesis / c


def _real(name: str, value) -> float:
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
        eta: η, alignment parameter, dimensionless, ≥ -1/2 unless
            ``allow_non_dissipative``.
        nu: ν, weight of the A^dev term, dimensionless (thesis 3-D: 0; 2-D: η).
        nu_weight: ``"unit"`` (w = |D|/|D|_δ) or ``"rate"`` (w = |D|/γ̇_ref).
        gamma_dot_ref: γ̇_ref, 1/s, > 0; only used by ``"rate"``.
        delta: δ of |D|_δ = sqrt(D:D + δ²), 1/s, > 0.
        d_g: grain diameter, m, > 0.
        rho_s: grain density, kg/m³, > 0.
        c: normalisation, dimensionless, > 0; sqrt(2) makes φ = 1, η = ν = 0 Jop's law.
        allow_non_dissipative: accept η < -1/2 with a :class:`NonDissipativeWarning`
            instead of an error (the thesis's 3-D fit has η < -1/2 for long grains).
        dim: the spatial dimension the law was made for (2 or 3), or None for
            either; :meth:`thesis_2d` sets 2, :meth:`thesis_3d` 3, and the FE
            problems refuse a law made for the other dimension.
    """

    friction: FrictionLaw
    phi: float = 1.0
    eta: float = 0.0
    nu: float = 0.0
    nu_weight: str = "unit"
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
        if self.eta < ETA_MIN:
            message = (
                f"StressLaw: eta = {self.eta!r} is below the dissipation bound eta >= -1/2 "
                "(thesis 2.28: T:D >= 0 for every fabric needs 1 + 2 eta a >= 0 for each eigenvalue a of A)"
            )
            if not self.allow_non_dissipative:
                raise ValueError(message + "; pass allow_non_dissipative=True to accept it")
            warnings.warn(
                message + "; accepted (allow_non_dissipative=True)", NonDissipativeWarning, stacklevel=3
            )
        if self.dim not in (None, 2, 3):
            raise ValueError(f"StressLaw: dim = {self.dim!r}; use 2, 3 or None")
        if self.nu_weight not in NU_WEIGHTS:
            raise ValueError(
                f"StressLaw: nu_weight = {self.nu_weight!r} is unknown; "
                f"valid: {', '.join(map(repr, NU_WEIGHTS))}"
            )

    @classmethod
    def isotropic(cls, friction: FrictionLaw, **kw) -> StressLaw:
        """The isotropic μ(I) law (spheres, r_g = 0): φ = 1, η = ν = 0; τ = μ p 2D/(sqrt(2)|D|_δ)."""
        _no_overrides("isotropic", kw, ("phi", "eta", "nu"))
        return cls(friction, phi=1.0, eta=0.0, nu=0.0, **kw)

    @classmethod
    def thesis_3d(cls, friction: FrictionLaw, phi: float, eta: float, **kw) -> StressLaw:
        """The thesis's 3-D law (eq. 2.29): ν = 0; φ in library units (φ_thesis/sqrt(2))."""
        _no_overrides("thesis_3d", kw, ("nu",))
        kw.setdefault("dim", 3)
        return cls(friction, phi=phi, eta=eta, nu=0.0, **kw)

    @classmethod
    def thesis_2d(
        cls, friction: FrictionLaw, phi: float, eta: float, nu_weight: str = "unit", **kw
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


def _no_overrides(method: str, kw: dict, fixed: tuple[str, ...]) -> None:
    clash = [k for k in fixed if k in kw]
    if clash:
        raise ValueError(
            f"StressLaw.{method}: {', '.join(clash)} is fixed by this constructor and cannot be given"
        )


def _shape(T) -> tuple[int, ...]:
    shape = getattr(T, "ufl_shape", None)
    return tuple(shape) if shape is not None else np.shape(T)


def _dimension(L) -> int:
    shape = _shape(L)
    if len(shape) < 2 or shape[-1] != shape[-2] or shape[-1] not in (2, 3):
        raise ValueError(f"velocity gradient L has shape {shape}; expected (..., d, d) with d = 2 or 3")
    return shape[-1]


def _fabric(law: StressLaw, A, d: int):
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


def _check_pressure(p, xp) -> None:
    if xp is NUMPY and not np.all(np.asarray(p) > 0.0):
        raise ValueError("pressure p must be positive (> 0) everywhere: I = γ̇ d_g/sqrt(p/ρ_s) needs p > 0")


def _flow_norm(D, xp):
    """|D| = sqrt(D:D), written so that its UFL derivative at rest is 0 instead of 0/0."""
    DD = xp.inner(D, D)
    return xp.where(xp.gt(DD, 0.0), xp.sqrt(DD), 0.0)


def nu_term_weight(law: StressLaw, L, xp=NUMPY):
    """Weight w of the ν-term: |D|/|D|_δ ("unit") or |D|/γ̇_ref ("rate"); ``MODEL.md`` section 3.

    The "rate" weight is the thesis's ``‖D‖`` in front of ``ν A^dev`` (eqs. 2.20, 3.10, 3.12).
    """
    D = strain_rate(L, xp)
    if law.nu_weight == "unit":
        return _flow_norm(D, xp) / regularised_norm(D, law.delta, xp)
    return _flow_norm(D, xp) / law.gamma_dot_ref


def inertial_number_of(law: StressLaw, L, p, xp=NUMPY):
    """I = γ̇ d_g/sqrt(p/ρ_s) with γ̇ = sqrt(2)|D|_δ (``MODEL.md`` section 1; Jop et al. 2006).

    The thesis's eq. 1.5 uses |D^dev| in place of γ̇, smaller by sqrt(2).
    """
    _check_pressure(p, xp)
    D = strain_rate(L, xp)
    return inertial_number(shear_rate(D, law.delta, xp), p, law.d_g, law.rho_s, xp)


def deviatoric_stress(law: StressLaw, L, A, p, xp=NUMPY):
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


def cauchy_stress(law: StressLaw, L, A, p, xp=NUMPY):
    """T = -p 1 + τ (thesis 2.16); arguments as :func:`deviatoric_stress`."""
    d = _dimension(L)
    return deviatoric_stress(law, L, A, p, xp) - xp.smul(p, xp.identity(d))


def dissipation_density(law: StressLaw, L, A, p, xp=NUMPY):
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


def stress_over_pressure(law: StressLaw, L, A, p: float = 1.0) -> np.ndarray:
    """T/p on NumPy arrays (L, A of shape (..., d, d)); p enters through I = γ̇ d_g/sqrt(p/ρ_s)."""
    L = np.asarray(L, dtype=float)
    A = None if A is None else np.asarray(A, dtype=float)
    p = np.asarray(p, dtype=float)
    return cauchy_stress(law, L, A, p) / p[..., None, None]

"""Two 3-D stress laws with a normal-stress difference N1 ≠ 0 in simple shear, on NumPy batches and as UFL.

The thesis's 3-D law (2.29) gives N1 = T11 - T22 = 0 for every fabric
(:mod:`granular_fem.stress`). A further term of the representation of isotropic
functions of (N, A) (thesis 2.18) gives N1 ≠ 0; :class:`StressLaw`'s ν-term
ν w A^dev is one (its dissipation region :func:`~granular_fem.stress.dissipation_region`).
This module adds two more, each with one extra parameter ν, T = -p 1 + τ:

* ``"work_free"``: the ν-term with its component along the flow removed,

      τ = c p μ(I) φ [ 𝒜[N] + ν w (A^dev - (A:N̂) N̂) ],
      𝒜[X] = X + η (X A + A X - (2/3)(X:A) 1),   N = D/|D|_δ,  N̂ = D/|D|,  w = |D|/|D|_δ,

  written as ν [(D:D) A^dev - (A:D) D]/(|D| |D|_δ). The extra term does no
  work (D:[(D:D) A^dev - (A:D) D] = 0), so T:D is the thesis law's and the
  exact dissipation region is η ≥ -3/4 for every ν (``MODEL.md`` section 7).
  In simple shear it adds ν w (A11 - A22) to N1.

* ``"potential"``: an associated law, τ = c p μ(I) φ ∂Ψ/∂D with the potential

      Ψ(D) = sqrt(D:𝒞[D] + δ²),   𝒞[X] = 𝒜[X] + ν (A^dev:X) A^dev,
      τ = c p μ φ 𝒞[D]/sqrt(D:𝒞[D] + δ²).

  𝒜 is symmetric (X:𝒜[Y] = X:Y + η A:(XY + YX)) and so is 𝒞, so at fixed μ
  the tangent ∂τ/∂D is the Hessian of Ψ: symmetric. Where 𝒞 is positive on
  traceless tensors, Ψ is a norm (convex) and the law at fixed μ and fabric is
  monotone with T:D = c p μ φ D:𝒞[D]/sqrt(D:𝒞[D] + δ²) ≥ 0. N̂:𝒞[N̂] =
  F + ν (A:N̂)², F = 1 + 2η N̂²:A the thesis law's dissipation factor; both
  F ≥ 1 + 4η/3 (η ≤ 0) and ν (A:N̂)² ≥ (2/3) ν (ν < 0) are reached together at
  A = e1 ⊗ e1 with uniaxial extension N̂ = diag(2, -1, -1)/√6, so for η ≤ 0 the
  exact region is η ≥ -3/4 and ν ≥ -(3/2)(1 + 4η/3) (:func:`n1_dissipation_margin`;
  for η > 0 the bound used, ν ≥ -3/2, is sufficient). In simple shear the ν-part
  adds ν √2 A12 (A11 - A22)/sqrt(N̂:𝒞[N̂]) to N1; at the isotropic fabric
  τ = c p μ φ sqrt(1 + 2η/3) N, so φ sqrt(1 + 2η/3) plays the thesis law's φ (1 + 2η/3).

μ = μ(I) with I of :func:`~granular_fem.stress.inertial_number_of`. The
parameters other than ν (friction, φ, η, δ, d_g, ρ_s, c) are those of a
:class:`~granular_fem.stress.StressLaw` with ν = 0. The forms are 3-D only.
Derivations and the calibration: docs/calibration.md, "Laws with N1".
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import Literal, TypeAlias, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike

from . import stress
from .backend import NUMPY, ArrayNamespace, Scalar, Tensor
from .friction import FrictionLaw
from .kinematics import regularised_norm, strain_rate
from .options import NuWeight, check_choice
from .stress import StressLaw, _flow_norm, dissipation_margin, inertial_number_of

__all__ = [
    "N1Form",
    "N1StressLaw",
    "AnyStressLaw",
    "law_deviatoric_stress",
    "law_cauchy_stress",
    "law_dissipation_density",
    "law_with_delta",
    "law_with_friction",
    "alignment_operator",
    "work_free_term",
    "potential_bracket",
    "n1_dissipation_margin",
    "potential_nu_min",
]

N1Form = Literal["work_free", "potential"]
"""The form of the N1 term (module docstring)."""


def alignment_operator(X: Tensor, A: Tensor, eta: float, xp: ArrayNamespace = NUMPY) -> Tensor:
    """𝒜[X] = X + η (X A + A X - (2/3)(X:A) 1), the thesis law's operator (2.29) on a traceless X."""
    if eta == 0.0:
        return X
    return X + eta * (xp.dot(X, A) + xp.dot(A, X) - xp.smul((2.0 / 3.0) * xp.inner(X, A), xp.identity(3)))


def work_free_term(D: Tensor, A: Tensor, delta: float, xp: ArrayNamespace = NUMPY) -> Tensor:
    """The work-free term w (A^dev - (A:N̂) N̂) = [(D:D) A^dev - (A:D) D]/(|D| |D|_δ); D:(it) = 0."""
    Adev = A - xp.identity(3) / 3.0
    DD = xp.inner(D, D)
    num = xp.smul(DD, Adev) - xp.smul(xp.inner(A, D), D)
    nD = _flow_norm(D, xp)
    scale = xp.where(xp.gt(DD, 0.0), 1.0 / (xp.max(nD, 1e-300) * regularised_norm(D, delta, xp)), 0.0)
    return xp.smul(scale, num)


def potential_bracket(
    D: Tensor, A: Tensor, eta: float, nu: float, delta: float, xp: ArrayNamespace = NUMPY
) -> Tensor:
    """∂Ψ/∂D = 𝒞[D]/sqrt(D:𝒞[D] + δ²), 𝒞[X] = 𝒜[X] + ν (A^dev:X) A^dev (module docstring).

    Where D:𝒞[D] < 0 (outside the region) there is no real potential: the root is then taken of 0.
    """
    CD = alignment_operator(D, A, eta, xp)
    if nu != 0.0:
        Adev = A - xp.identity(3) / 3.0
        CD = CD + xp.smul(nu * xp.inner(Adev, D), Adev)
    return xp.smul(1.0 / xp.sqrt(xp.max(xp.inner(D, CD), 0.0) + delta**2), CD)


def potential_nu_min(eta: ArrayLike) -> float | np.ndarray:
    """The smallest admissible ν of the potential form at η: -(3/2)(1 + 4η/3) (η ≤ 0), -3/2 above.

    Exact for -3/4 ≤ η ≤ 0 (module docstring), sufficient for η > 0; NaN below -3/4.
    """
    eta = np.asarray(eta, dtype=float)
    out = np.where(eta >= -0.75, -1.5 * np.minimum(1.0, 1.0 + 4.0 * eta / 3.0), np.nan)
    return float(out) if out.ndim == 0 else out


def n1_dissipation_margin(form: N1Form, eta: ArrayLike, nu: ArrayLike) -> float | np.ndarray:
    """A lower bound (exact for η ≤ 0) of the least dissipation factor over every fabric and isochoric flow.

    The factor is T:D/(c p μ φ |D|²/|D|_δ) in the rate-independent limit; ≥ 0 ⇔ T:D ≥ 0
    for every A and flow. ``"work_free"``: the thesis law's F, 1 + 4η/3 for η ≤ 0
    (:func:`~granular_fem.stress.dissipation_margin` with ν = 0), whatever ν.
    ``"potential"``: of N̂:𝒞[N̂] = F + ν (A:N̂)², min(1, 1 + 4η/3) + (2/3) min(ν, 0)
    (its sign is that of the factor sqrt(N̂:𝒞[N̂])).
    """
    check_choice("n1_dissipation_margin", "form", form, N1Form)
    eta = np.asarray(eta, dtype=float)
    nu = np.asarray(nu, dtype=float)
    if form == "work_free":
        out = np.asarray(dissipation_margin(eta, 0.0, 3)) + 0.0 * nu
    else:
        out = np.minimum(1.0, 1.0 + 4.0 * eta / 3.0) + (2.0 / 3.0) * np.minimum(nu, 0.0)
    return float(out) if np.ndim(out) == 0 else out


@dataclass(frozen=True)
class N1StressLaw:
    """A 3-D stress law with N1 ≠ 0 in simple shear: a :class:`StressLaw` (ν = 0) plus an N1 term.

    Attributes:
        base: friction, φ, η, δ, d_g, ρ_s, c of the law; its ν must be 0 and its
            η inside the thesis law's bound η ≥ -3/4 unless ``allow_non_dissipative``.
        nu: ν, weight of the N1 term, dimensionless.
        form: ``"work_free"`` or ``"potential"`` (module docstring).
        allow_non_dissipative: accept (η, ν) outside the form's dissipation region.
    """

    base: StressLaw
    nu: float = 0.0
    form: N1Form = "work_free"
    allow_non_dissipative: bool = False

    def __post_init__(self) -> None:
        check_choice("N1StressLaw", "form", self.form, N1Form)
        if not isinstance(self.base, StressLaw) or self.base.nu != 0.0:
            raise ValueError(
                "N1StressLaw: base must be a StressLaw with nu = 0 (the N1 term is this law's nu)"
            )
        if self.base.dim not in (None, 3):
            raise ValueError("N1StressLaw: the N1 forms are 3-D laws; base.dim must be 3 or None")
        nu = float(self.nu)
        if not math.isfinite(nu):
            raise ValueError(f"N1StressLaw: nu = {self.nu!r} must be finite")
        object.__setattr__(self, "nu", nu)
        if not self.allow_non_dissipative and self.dissipation_margin < 0.0:
            raise ValueError(
                f"N1StressLaw: (eta, nu) = ({self.base.eta}, {nu}) is outside the dissipation region of the "
                f"{self.form!r} form (docs/calibration.md, 'Laws with N1'); pass allow_non_dissipative=True"
            )

    @property
    def eta(self) -> float:
        """η of the base law."""
        return self.base.eta

    @property
    def phi(self) -> float:
        """φ of the base law."""
        return self.base.phi

    @property
    def delta(self) -> float:
        """δ of |D|_δ, 1/s (the base law's)."""
        return self.base.delta

    @property
    def friction(self) -> FrictionLaw:
        """μ(I) of the base law."""
        return self.base.friction

    @property
    def c(self) -> float:
        """The normalisation c of the base law."""
        return self.base.c

    @property
    def d_g(self) -> float:
        """Grain diameter, m (the base law's)."""
        return self.base.d_g

    @property
    def rho_s(self) -> float:
        """Grain density, kg/m³ (the base law's)."""
        return self.base.rho_s

    @property
    def dim(self) -> int:
        """The N1 forms are 3-D laws."""
        return 3

    @property
    def nu_weight(self) -> NuWeight:
        """The N1 term is rate-independent while flowing: the "unit" weight w = |D|/|D|_δ."""
        return "unit"

    @property
    def needs_fabric(self) -> bool:
        """True: τ depends on A."""
        return True

    @property
    def is_isotropic(self) -> bool:
        """False: the law depends on the fabric."""
        return False

    def check_dimension(self, d: int) -> None:
        """Raise unless d = 3 (the forms are 3-D)."""
        if d != 3:
            raise ValueError(f"N1StressLaw: the N1 forms are 3-D laws and the mesh is {d}-D; use a StressLaw")

    @property
    def dissipation_margin(self) -> float:
        """:func:`n1_dissipation_margin` of (η, ν): ≥ 0 ⇔ T:D ≥ 0 for every fabric and flow."""
        return float(n1_dissipation_margin(self.form, self.base.eta, self.nu))

    def bracket(self, L: Tensor, A: Tensor, xp: ArrayNamespace = NUMPY) -> Tensor:
        """τ/(c p μ φ): the part of the law that depends on the flow direction and the fabric."""
        if tuple(getattr(L, "ufl_shape", None) or np.shape(L))[-2:] != (3, 3):
            raise ValueError("N1StressLaw: the N1 forms are 3-D; L must be (..., 3, 3)")
        D = strain_rate(L, xp)
        delta = self.base.delta
        if self.form == "potential":
            return potential_bracket(D, A, self.base.eta, self.nu, delta, xp)
        N = xp.smul(1.0 / regularised_norm(D, delta, xp), D)
        out = alignment_operator(N, A, self.base.eta, xp)
        if self.nu != 0.0:
            out = out + self.nu * work_free_term(D, A, delta, xp)
        return out

    def deviatoric_stress(self, L: Tensor, A: Tensor, p: Scalar, xp: ArrayNamespace = NUMPY) -> Tensor:
        """τ = c p μ(I) φ × :meth:`bracket` (module docstring); L, A (..., 3, 3) or UFL, p > 0."""
        law = self.base
        mu = law.friction.mu(inertial_number_of(law, L, p, xp), xp)
        return xp.smul(law.c * law.phi * p * mu, self.bracket(L, A, xp))

    def cauchy_stress(self, L: Tensor, A: Tensor, p: Scalar, xp: ArrayNamespace = NUMPY) -> Tensor:
        """T = -p 1 + τ."""
        return self.deviatoric_stress(L, A, p, xp) - xp.smul(p, xp.identity(3))

    def dissipation_density(self, L: Tensor, A: Tensor, p: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """T:D = τ:D for isochoric flow (W/m³)."""
        return xp.inner(self.deviatoric_stress(L, A, p, xp), strain_rate(L, xp))


AnyStressLaw: TypeAlias = StressLaw | N1StressLaw
"""A stress law the FE problems and the 0-D model take: the thesis's family or an N1 form."""


def law_deviatoric_stress(
    law: AnyStressLaw, L: Tensor, A: Tensor | None, p: Scalar, xp: ArrayNamespace = NUMPY
) -> Tensor:
    """τ of either kind of law: :func:`~granular_fem.stress.deviatoric_stress` or the N1 form's own."""
    if isinstance(law, N1StressLaw):
        if A is None:
            raise ValueError("N1StressLaw: the law depends on the fabric: A must be given")
        return law.deviatoric_stress(L, A, p, xp)
    return stress.deviatoric_stress(law, L, A, p, xp)


def law_cauchy_stress(
    law: AnyStressLaw, L: Tensor, A: Tensor | None, p: Scalar, xp: ArrayNamespace = NUMPY
) -> Tensor:
    """T = -p 1 + τ of either kind of law."""
    if isinstance(law, N1StressLaw):
        return law_deviatoric_stress(law, L, A, p, xp) - xp.smul(p, xp.identity(3))
    return stress.cauchy_stress(law, L, A, p, xp)


def law_dissipation_density(
    law: AnyStressLaw, L: Tensor, A: Tensor | None, p: Scalar, xp: ArrayNamespace = NUMPY
) -> Scalar:
    """T:D (W/m³) of either kind of law (isochoric flow)."""
    if isinstance(law, N1StressLaw):
        if A is None:
            raise ValueError("N1StressLaw: the law depends on the fabric: A must be given")
        return law.dissipation_density(L, A, p, xp)
    return stress.dissipation_density(law, L, A, p, xp)


LawT = TypeVar("LawT", bound=AnyStressLaw)
"""A stress law of either kind (the law of a :class:`~granular_fem.material.Material`)."""


@overload
def law_with_delta(law: StressLaw, delta: object) -> StressLaw: ...
@overload
def law_with_delta(law: N1StressLaw, delta: object) -> N1StressLaw: ...
@overload
def law_with_delta(law: AnyStressLaw, delta: object) -> AnyStressLaw: ...


def law_with_delta(law: AnyStressLaw, delta: object) -> AnyStressLaw:
    """The law with δ replaced by ``delta`` (e.g. a ``fem.Constant``) without re-validation.

    A shallow copy (the frozen dataclass's validation has run on the original;
    δ only enters the arithmetic). For an N1 law δ is its base law's.
    """
    if isinstance(law, N1StressLaw):
        out = copy.copy(law)
        object.__setattr__(out, "base", law_with_delta(law.base, delta))
        return out
    out_law = copy.copy(law)
    object.__setattr__(out_law, "delta", delta)
    return out_law


@overload
def law_with_friction(law: StressLaw, friction: FrictionLaw) -> StressLaw: ...
@overload
def law_with_friction(law: N1StressLaw, friction: FrictionLaw) -> N1StressLaw: ...
@overload
def law_with_friction(law: AnyStressLaw, friction: FrictionLaw) -> AnyStressLaw: ...


def law_with_friction(law: AnyStressLaw, friction: FrictionLaw) -> AnyStressLaw:
    """The law with another μ(I) (its admissibility does not depend on μ, so no new check is needed)."""
    if isinstance(law, N1StressLaw):
        base = replace(law.base, friction=friction)
        return N1StressLaw(base, law.nu, law.form, allow_non_dissipative=True)
    return replace(law, friction=friction)

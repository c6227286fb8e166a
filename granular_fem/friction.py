"""Friction laws μ(I): the effective friction coefficient as a function of the inertial number.

Every law is a frozen dataclass, validated on construction, with

* ``mu(I, xp=NUMPY)`` (also ``law(I, xp)``): μ(I), on NumPy arrays or as UFL;
* ``dmu_dI(I, xp=NUMPY)``: the analytic derivative μ'(I), which the
  well-posedness criterion needs (:mod:`granular_fem.wellposed`);
* ``nu_hat(I, xp=NUMPY)``: the rate sensitivity ν̂ = I μ'(I)/μ(I);
* the attribute ``mu_s``: the quasi-static friction μ(0).

The laws (``MODEL.md`` section 2; equation numbers are the thesis's):

* :class:`ConstantFriction`: μ = μ_s (thesis 3.16, the I → 0 limit of chapter 3);
* :class:`JopFriction`: μ = μ_s + (μ_2 - μ_s) I/(I_0 + I) (thesis 1.3, Jop et al. 2006);
* :class:`PowerLawFriction`: μ = μ_s + μ_1 I^α (thesis 1.6 / 3.15; Nagy et al. 2017 use α = 0.4);
* :class:`TrulssonFriction`: μ = μ_s + c_μ/(1 + (I_0/I)^β) (thesis 1.7, Trulsson 2018);
* :class:`BarkerGrayFriction`: the partially regularised law of Barker & Gray
  (2017, J. Fluid Mech. 828), well-posed for small I.

Every law is written so that I = 0 is a valid argument of its UFL form (no
division by I); in the finite-element solver I > 0 anyway, because the shear
rate is regularised (γ̇ = sqrt(2)|D|_δ ≥ sqrt(2) δ). Where μ'(I) is unbounded
as I → 0 (power law with α < 1, Trulsson with β < 1, Barker–Gray) ``dmu_dI``
returns ``inf`` or ``nan`` at I = 0 exactly.
"""

from __future__ import annotations

import contextlib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .backend import NUMPY, ArrayNamespace, Scalar
from .registry import build
from .validate import finite

__all__ = [
    "FrictionLaw",
    "ConstantFriction",
    "JopFriction",
    "PowerLawFriction",
    "TrulssonFriction",
    "BarkerGrayFriction",
    "friction_law",
    "illposedness_coefficient",
    "FRICTION_LAWS",
]


def illposedness_coefficient(mu: Scalar, nu_hat: Scalar) -> Scalar:
    """C = 4ν̂² - 4ν̂ + μ²(1 - ν̂/2)², the ill-posedness coefficient of incompressible μ(I).

    Barker, Schaeffer, Bohorquez & Gray (2015, J. Fluid Mech. 779) show that the
    two-dimensional incompressible μ(I) rheology is Hadamard ill-posed where
    C > 0; the form is Barker & Gray (2017, J. Fluid Mech. 828) eq. 3.9, as coded
    in OpenFOAM-muI. ν̂ = I μ'(I)/μ is the rate sensitivity.

    Args:
        mu: friction μ (array or float).
        nu_hat: ν̂ = I μ'(I)/μ (array or float).

    Returns:
        C, same shape as the broadcast arguments.
    """
    return 4.0 * nu_hat * nu_hat - 4.0 * nu_hat + mu * mu * (1.0 - 0.5 * nu_hat) ** 2


def _quiet(xp: ArrayNamespace) -> contextlib.AbstractContextManager[Any]:
    """Silence NumPy's divide/invalid warnings for the I → 0 limits (no-op for UFL)."""
    if xp is NUMPY:
        return np.errstate(divide="ignore", invalid="ignore")
    return contextlib.nullcontext()


def bisect_log(
    f: Callable[[float], Any], a: float, b: float, iterations: int = 100, tol: float = 1e-14
) -> float:
    """Root of f on [a, b] (0 < a < b, f changes sign), bisected in ln I to a bracket below ``tol``."""
    la, lb = math.log(a), math.log(b)
    fa = f(a) > 0.0
    for _ in range(iterations):
        m = 0.5 * (la + lb)
        if (f(math.exp(m)) > 0.0) == fa:
            la = m
        else:
            lb = m
        if lb - la < tol:
            break
    return math.exp(0.5 * (la + lb))


#: The lower bounds a parameter may have, with their tests (value, law) -> bool.
_BOUND_TESTS: dict[str, Callable[[float, FrictionLaw], bool]] = {
    ">= 0": lambda v, law: v >= 0.0,
    "> 0": lambda v, law: v > 0.0,
    ">= mu_s": lambda v, law: v >= law.mu_s,
}


def _validate(law: FrictionLaw) -> None:
    """Check each parameter of ``law._bounds`` (in order) against its bound and store it as a float."""
    owner = type(law).__name__
    for name, bound in law._bounds:
        value = finite(owner, name, getattr(law, name))
        if not _BOUND_TESTS[bound](value, law):
            valid = f"{name} {bound}" + (f" = {law.mu_s}" if bound == ">= mu_s" else "")
            raise ValueError(f"{owner}: {name} = {value!r} is out of range; valid: {valid}")
        object.__setattr__(law, name, value)


class FrictionLaw(ABC):
    """Interface of a friction law μ(I); subclasses are frozen dataclasses with a field ``mu_s``.

    A subclass lists its parameters' bounds in ``_bounds``, (name, ``">= 0"``,
    ``"> 0"`` or ``">= mu_s"``) pairs checked in order on construction.
    """

    mu_s: float
    _bounds: ClassVar[tuple[tuple[str, str], ...]] = (("mu_s", ">= 0"),)

    def __post_init__(self) -> None:
        _validate(self)

    @abstractmethod
    def mu(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ(I), dimensionless, for I ≥ 0 (NumPy array/float or UFL scalar)."""

    @abstractmethod
    def dmu_dI(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """The analytic derivative μ'(I)."""

    def __call__(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ(I) (same as :meth:`mu`)."""
        return self.mu(I, xp)

    def nu_hat(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """ν̂ = I μ'(I)/μ(I), the rate sensitivity of Barker et al. (2015)."""
        return I * self.dmu_dI(I, xp) / self.mu(I, xp)


@dataclass(frozen=True)
class ConstantFriction(FrictionLaw):
    """Rate-independent friction μ = μ_s (thesis eq. 3.16, the quasi-static limit of chapter 3).

    Note: by the criterion of Barker et al. (2015) (ν̂ = 0, C = μ_s² > 0) the
    incompressible law with constant μ is ill-posed at every state.

    Attributes:
        mu_s: friction coefficient, dimensionless, ≥ 0.
    """

    mu_s: float

    def mu(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ(I) = μ_s (broadcast to the shape of I)."""
        return self.mu_s + 0.0 * I

    def dmu_dI(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ'(I) = 0."""
        return 0.0 * I


@dataclass(frozen=True)
class JopFriction(FrictionLaw):
    """μ(I) = μ_s + (μ_2 - μ_s) I/(I_0 + I) (Jop, Forterre & Pouliquen 2006; thesis eq. 1.3).

    The thesis writes (μ_2 - μ_s)/(I_0/I + 1); the form I/(I_0 + I) is the same
    and is defined at I = 0.

    Attributes:
        mu_s: friction at I → 0, ≥ 0.
        mu_2: friction at I → ∞, ≥ mu_s.
        I_0: inertial-number scale, > 0.
    """

    mu_s: float
    mu_2: float
    I_0: float

    _bounds = (("mu_s", ">= 0"), ("I_0", "> 0"), ("mu_2", ">= mu_s"))

    def mu(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ_s + (μ_2 - μ_s) I/(I_0 + I)."""
        return self.mu_s + (self.mu_2 - self.mu_s) * I / (self.I_0 + I)

    def dmu_dI(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ'(I) = (μ_2 - μ_s) I_0/(I_0 + I)²."""
        return (self.mu_2 - self.mu_s) * self.I_0 / (self.I_0 + I) ** 2


@dataclass(frozen=True)
class PowerLawFriction(FrictionLaw):
    """μ(I) = μ_s + μ_1 I^α (thesis eqs. 1.6 and 3.15; Nagy et al. 2017 take α = 0.4).

    μ'(I) = α μ_1 I^(α-1) is unbounded at I = 0 when α < 1.

    Attributes:
        mu_s: friction at I → 0, ≥ 0.
        mu_1: coefficient, ≥ 0.
        alpha: exponent, > 0.
    """

    mu_s: float
    mu_1: float
    alpha: float

    _bounds = (("mu_s", ">= 0"), ("mu_1", ">= 0"), ("alpha", "> 0"))

    def mu(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ_s + μ_1 I^α."""
        return self.mu_s + self.mu_1 * xp.power(I, self.alpha)

    def dmu_dI(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ'(I) = α μ_1 I^(α-1)."""
        with _quiet(xp):
            return self.alpha * self.mu_1 * xp.power(I, self.alpha - 1.0)


@dataclass(frozen=True)
class TrulssonFriction(FrictionLaw):
    """μ(I) = μ_s + c_μ/(1 + (I_0/I)^β) (Trulsson 2018; thesis eq. 1.7).

    Evaluated as μ_s + c_μ I^β/(I^β + I_0^β), the same function, defined at I = 0.

    Attributes:
        mu_s: friction at I → 0, ≥ 0.
        c_mu: rise of μ from I = 0 to I = ∞, ≥ 0.
        I_0: inertial-number scale, > 0.
        beta: exponent β^μ of the thesis, > 0.
    """

    mu_s: float
    c_mu: float
    I_0: float
    beta: float

    _bounds = (("mu_s", ">= 0"), ("c_mu", ">= 0"), ("I_0", "> 0"), ("beta", "> 0"))

    def mu(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ_s + c_μ I^β/(I^β + I_0^β)."""
        Ib = xp.power(I, self.beta)
        return self.mu_s + self.c_mu * Ib / (Ib + self.I_0**self.beta)

    def dmu_dI(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ'(I) = c_μ β I^(β-1) I_0^β/(I^β + I_0^β)²."""
        I0b = self.I_0**self.beta
        with _quiet(xp):
            Ib = xp.power(I, self.beta)
            return self.c_mu * self.beta * xp.power(I, self.beta - 1.0) * I0b / (Ib + I0b) ** 2


@dataclass(frozen=True)
class BarkerGrayFriction(FrictionLaw):
    """Partially regularised μ(I) of Barker & Gray (2017, J. Fluid Mech. 828), as in OpenFOAM-muI.

    For I ≥ I_1^N:  μ = (μ_s I_0 + μ_2 I + μ_∞ I²)/(I_0 + I);
    for I < I_1^N:  μ = sqrt(α / ln(A_-/I)),

    with A_- = I_1^N exp[α (I_0 + I_1^N)² / (μ_s I_0 + μ_2 I_1^N + μ_∞ (I_1^N)²)²],
    which makes μ continuous at I_1^N, and I_1^N the lower root of
    C(I) = 4ν̂² - 4ν̂ + μ²(1 - ν̂/2)² = 0 for the unregularised (upper) law, the
    point below which that law is ill-posed. The lower branch tends to 0 as
    I → 0 and has ν̂ = 1/(2 ln(A_-/I)); it is well-posed for α < 2 (α = 2 is
    the marginal case of the small-I expansion). The upper branch stays
    ill-posed beyond a large I (μ ~ μ_∞ I there).

    Attributes:
        mu_s: friction parameter μ_s of the upper branch, ≥ 0.
        mu_2: friction parameter μ_2, ≥ mu_s.
        mu_inf: coefficient μ_∞ of the I² term, ≥ 0.
        alpha: regularisation parameter α, > 0 (Barker & Gray use 1.9).
        I_0: inertial-number scale, > 0.
        I_1N: I_1^N, computed on construction (not an argument).
        A_minus: A_-, computed on construction (not an argument).

    Example (OpenFOAM-muI tutorial): ``BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069)``
    has I_1N ≈ 0.00396.
    """

    mu_s: float
    mu_2: float
    mu_inf: float
    alpha: float
    I_0: float
    I_1N: float = field(init=False, compare=False)
    A_minus: float = field(init=False, compare=False)

    _bounds = (("mu_s", ">= 0"), ("mu_inf", ">= 0"), ("alpha", "> 0"), ("I_0", "> 0"), ("mu_2", ">= mu_s"))

    def __post_init__(self) -> None:
        super().__post_init__()
        I1 = self._lower_root()
        n1 = self.mu_s * self.I_0 + self.mu_2 * I1 + self.mu_inf * I1 * I1
        A_minus = I1 * math.exp(self.alpha * (self.I_0 + I1) ** 2 / n1**2)
        object.__setattr__(self, "I_1N", I1)
        object.__setattr__(self, "A_minus", A_minus)

    # the unregularised law (the upper branch for every I)
    def _mu_upper(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        return (self.mu_s * self.I_0 + self.mu_2 * I + self.mu_inf * I * I) / (self.I_0 + I)

    def _dmu_upper(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        n = self.mu_s * self.I_0 + self.mu_2 * I + self.mu_inf * I * I
        return ((self.mu_2 + 2.0 * self.mu_inf * I) * (self.I_0 + I) - n) / (self.I_0 + I) ** 2

    def _C_upper(self, I: Scalar) -> Scalar:
        mu = self._mu_upper(I)
        return illposedness_coefficient(mu, I * self._dmu_upper(I) / mu)

    def _lower_root(self, I_lo: float = 1e-12, I_hi: float = 1e3, n: int = 1501) -> float:
        """Lower root of C = 0: a log-spaced scan for the first sign change, then bisection."""
        I = np.geomspace(I_lo, I_hi, n)
        negative = self._C_upper(I) <= 0.0
        if not negative.any():
            raise ValueError(
                f"BarkerGrayFriction: the unregularised law (mu_s={self.mu_s}, mu_2={self.mu_2}, "
                f"mu_inf={self.mu_inf}, I_0={self.I_0}) is ill-posed for every I in [{I_lo:g}, {I_hi:g}], "
                "so it has no lower well-posedness bound I_1^N to regularise below"
            )
        k = int(np.argmax(negative))
        if k == 0:
            raise ValueError(
                f"BarkerGrayFriction: the unregularised law is already well-posed at I = {I_lo:g}; "
                "no lower well-posedness bound I_1^N was found"
            )
        return bisect_log(self._C_upper, float(I[k - 1]), float(I[k]), iterations=200, tol=1e-15)

    def mu(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ(I), piecewise: sqrt(α/ln(A_-/I)) below I_1^N, the rational law above."""
        with _quiet(xp):
            I_low = xp.min(I, self.I_1N)  # keeps ln(A_-/I) > 0 in the branch not taken
            lower = xp.sqrt(self.alpha / xp.log(self.A_minus / I_low))
            return xp.where(xp.lt(I, self.I_1N), lower, self._mu_upper(I, xp))

    def dmu_dI(self, I: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
        """μ'(I): μ/(2 I ln(A_-/I)) below I_1^N, the rational law's derivative above."""
        with _quiet(xp):
            I_low = xp.min(I, self.I_1N)
            ell = xp.log(self.A_minus / I_low)
            lower = xp.sqrt(self.alpha / ell) / (2.0 * I_low * ell)
            return xp.where(xp.lt(I, self.I_1N), lower, self._dmu_upper(I, xp))


FRICTION_LAWS: dict[str, type[FrictionLaw]] = {
    "constant": ConstantFriction,
    "jop": JopFriction,
    "power_law": PowerLawFriction,
    "trulsson": TrulssonFriction,
    "barker_gray": BarkerGrayFriction,
}


def friction_law(name: str, **params: float) -> FrictionLaw:
    """Build a friction law by name: ``friction_law("jop", mu_s=0.38, mu_2=0.64, I_0=0.3)``.

    Args:
        name: one of ``"constant"``, ``"jop"``, ``"power_law"``, ``"trulsson"``,
            ``"barker_gray"`` (case and "-"/"_" are ignored).
        **params: the law's parameters, by field name.

    Returns:
        The validated friction law.

    Raises:
        ValueError: unknown name, unknown or missing parameter, or invalid value.
    """
    return build("friction law", FRICTION_LAWS, name, params)

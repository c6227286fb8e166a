"""Laws with N1 ≠ 0 fitted to DEM states, with their admissibility and well-posedness (issue 15, item 2).

Four laws, each fitted per shape by the project's cost (2.34) weighted by the
DEM standard errors, C_σ = Σ α (ΔT12/σ12)² + β (ΔT11/σ11)² + κ (ΔT33/σ33)²
(α, β, κ = 3, 1, 1; :mod:`granular_fem.calibration.law_fit`), with the model
normalised to T22 = -1 and μ frozen at μ(I) of each state:

* ``"thesis"``: the thesis's 3-D law (2.29, ν = 0), η ≥ -3/4; 2 parameters (φ, η);
* ``"nu"``: :class:`~granular_fem.stress.StressLaw`'s unit-weight ν-term ν w A^dev,
  (η, ν) in the exact region of :func:`~granular_fem.stress.dissipation_region`;
* ``"work_free"`` and ``"potential"``: the forms of :mod:`granular_fem.n1_stress`,
  inside their dissipation regions (:func:`~granular_fem.n1_stress.n1_dissipation_margin`).

ν is fitted as ν = ν_lo(η) + t (ν_hi(η) - ν_lo(η)), t ∈ [0, 1], so every fit is
admissible (T:D ≥ 0 for every fabric and flow) by construction. An optional cap
|ν| ≤ ν_cap narrows the range; :func:`fit_well_posed` bisects the largest cap
whose fit is well-posed at every calibration state.

Each fit is then checked, with the law's μ(I) (not frozen) at each state's I:

* **monotone**: the symmetric part of the fixed-fabric, fixed-p tangent ∂τ/∂D on
  traceless symmetric tensors is positive definite (:func:`tangent_modulus`);
* **Hadamard** stability at fixed fabric over all wave directions in 3-D
  (:func:`~granular_fem.wellposed.short_wave_stability`),

at the calibration states (simple shear, steady Nadler fabric) and at the
fabrics Nadler's equation reaches (:func:`reachable_fabrics`: steady fabrics of
simple shear, planar and uniaxial extension, uniaxial compression and
shear with stretching, the transient from the isotropic fabric and after a
reversal), each under every one of those flows.

Information criteria: for independent Gaussian errors with the DEM standard
errors, T12's variance divided by α (the cost's weight), -2 ln L = C_σ + const,
so AIC = C_σ + 2k and BIC = C_σ + k ln n (n fitted data, k parameters).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.optimize import least_squares

from ..friction import ConstantFriction, FrictionLaw
from ..n1_stress import N1Form, N1StressLaw, n1_dissipation_margin, potential_nu_min
from ..options import check_choice
from ..shape import GrainShape
from ..stress import NonDissipativeWarning, StressLaw, deviatoric_stress, dissipation_region, is_dissipative
from .dem import DemState
from .model import _state_fabric, _state_flow
from .n1_wellposed import (
    WellPosedness,
    check_well_posed,
    count_well_posed,
    reachable_fabrics,
    unit_rate_flows,
)

__all__ = [
    "LawName",
    "LAW_NAMES",
    "N_PARAMETERS",
    "information_criteria",
    "build_law",
    "is_admissible",
    "N1Fit",
    "fit_n1_law",
    "fit_well_posed",
    "Constraint",
    "Variant",
    "compare_n1_laws",
    "LawTotal",
    "law_totals",
    "default_law",
]

LawName = Literal["thesis", "nu", "work_free", "potential"]
"""The laws compared (module docstring)."""
LAW_NAMES: tuple[LawName, ...] = ("thesis", "nu", "work_free", "potential")
N_PARAMETERS = {"thesis": 2, "nu": 3, "work_free": 3, "potential": 3}
"""Parameters per shape: φ, η (and ν)."""
NU_CAP = 100.0  # |ν| bound of an uncapped fit
_STARTS = ((1.0, 0.0, 0.0), (2.0, -0.3, 0.3), (3.0, -0.7, 0.5), (1.5, -0.6, -0.3), (0.5, 0.3, 1.0))


def information_criteria(objective: float, k: int, n: int) -> tuple[float, float]:
    """(AIC, BIC) = (C_σ + 2k, C_σ + k ln n) for -2 ln L = C_σ + const (module docstring)."""
    if k < 0 or n <= 0:
        raise ValueError(f"information_criteria: need k >= 0 and n > 0, got k = {k}, n = {n}")
    return objective + 2.0 * k, objective + k * math.log(n)


def build_law(
    name: LawName, friction: FrictionLaw, phi: float, eta: float, nu: float = 0.0, **kw: Any
) -> StressLaw | N1StressLaw:
    """The law ``name`` with parameters (φ, η, ν) (ν ignored for "thesis"); kw go to StressLaw."""
    check_choice("build_law", "name", name, LawName)
    allow = bool(kw.pop("allow_non_dissipative", False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonDissipativeWarning)
        if name in ("thesis", "nu"):
            return StressLaw(
                friction,
                phi=phi,
                eta=eta,
                nu=nu if name == "nu" else 0.0,
                dim=3,
                allow_non_dissipative=allow,
                **kw,
            )
        base = StressLaw(friction, phi=phi, eta=eta, dim=3, allow_non_dissipative=True, **kw)
        form: N1Form = "potential" if name == "potential" else "work_free"
        return N1StressLaw(base, nu=nu, form=form, allow_non_dissipative=allow)


def is_admissible(name: LawName, eta: float, nu: float = 0.0, tol: float = 1e-12) -> bool:
    """T:D ≥ 0 for every fabric and isochoric flow (the exact regions of the module docstring)."""
    check_choice("is_admissible", "name", name, LawName)
    if name == "thesis":
        return is_dissipative(eta + tol, 0.0, 3)
    if name == "nu":
        return bool(dissipation_region(3).contains(eta, nu, tol))
    return bool(n1_dissipation_margin(name, eta, nu) >= -tol)


def _nu_range(name: LawName, eta: float, cap: float) -> tuple[float, float]:
    if name == "thesis":
        return 0.0, 0.0
    if name == "nu":
        top = min(float(dissipation_region(3).nu_max(eta)), cap)
        return -top, top
    if name == "potential":
        return max(float(potential_nu_min(eta)), -cap), cap
    return -cap, cap


# ----------------------------------------------------------------------------- the fit


@dataclass(frozen=True, eq=False)
class N1Fit:
    """One law fitted to the states of one shape (:func:`fit_n1_law`).

    Attributes:
        name: the law.
        r_g: the shape.
        phi, eta, nu: the parameters (ν = 0 for "thesis").
        cost: the unweighted thesis cost (2.34).
        objective: C_σ, the minimised cost (module docstring).
        chi2: Σ ((model - data)/σ)² over the fitted components (weights 1).
        n_data: number of fitted components; k: number of parameters.
        model: (n, 3, 3) the model stresses T/|T22|.
        n1_within: states with |N1_model - N1_DEM| ≤ 2 σ(T11).
        admissible: T:D ≥ 0 for every fabric and flow.
        states: :class:`WellPosedness` at each calibration state.
        reachable: (well-posed, total) over the reachable fabrics × flows × I, or None if not checked.
        nu_cap: the |ν| bound of the fit.
        success: the optimiser's flag.
    """

    name: str
    r_g: float
    phi: float
    eta: float
    nu: float
    cost: float
    objective: float
    chi2: float
    n_data: int
    k: int
    model: np.ndarray
    n1_within: int
    admissible: bool
    states: tuple[WellPosedness, ...]
    reachable: tuple[int, int] | None
    nu_cap: float
    success: bool

    @property
    def reduced_chi2(self) -> float:
        """χ²/(n - k)."""
        return self.chi2 / (self.n_data - self.k) if self.n_data > self.k else math.nan

    @property
    def aic(self) -> float:
        """C_σ + 2k."""
        return information_criteria(self.objective, self.k, self.n_data)[0]

    @property
    def bic(self) -> float:
        """C_σ + k ln n."""
        return information_criteria(self.objective, self.k, self.n_data)[1]

    @property
    def monotone_states(self) -> bool:
        """Monotone at every calibration state."""
        return all(w.monotone for w in self.states)

    @property
    def well_posed_states(self) -> bool:
        """Monotone and Hadamard-stable at every calibration state."""
        return all(w.well_posed for w in self.states)

    @property
    def well_posed_reachable(self) -> bool | None:
        """Well-posed at every reachable fabric, flow and I (None if not checked)."""
        return None if self.reachable is None else self.reachable[0] == self.reachable[1]


def _sigma(rows: list[DemState]) -> np.ndarray:
    """(n, 3) standard errors of (T11, T12, T33); 1 everywhere when no row gives any."""
    got = np.array(
        [[np.nan if r.stderr(c) is None else r.stderr(c) for c in ("T11", "T12", "T33")] for r in rows]
    )
    if np.isnan(got).all():
        return np.ones_like(got)
    if np.isnan(got).any():
        raise ValueError("fit_n1_law: standard errors are given for some fitted data but not all")
    return got


def fit_n1_law(
    rows: list[DemState],
    friction: FrictionLaw,
    name: LawName,
    *,
    weights: tuple[float, float, float] = (3.0, 1.0, 1.0),
    shape: GrainShape | None = None,
    nu_cap: float = NU_CAP,
    check_reachable: bool = True,
    x0: tuple[float, float, float] | None = None,
) -> N1Fit:
    """Fit the law ``name`` to the 3-D states of one shape, admissible by construction (module docstring).

    Args:
        rows: 3-D DEM states of one r_g, each with T11, T12, T33 and I.
        friction: μ(I) of the law (frozen at each state's I in the fit).
        name: "thesis", "nu", "work_free" or "potential".
        weights: (α, β, κ) of the cost (2.34).
        shape: λ, ψ of the steady fabric (default Nadler's of r_g) where a row has no fabric.
        nu_cap: bound on |ν|.
        check_reachable: also check well-posedness along :func:`reachable_fabrics`.
        x0: a further start (φ, η, ν).

    Returns:
        An :class:`N1Fit`.
    """
    check_choice("fit_n1_law", "name", name, LawName)
    rows = list(rows)
    if not rows or any(r.dim != 3 or r.T33 is None or r.I is None for r in rows):
        raise ValueError("fit_n1_law: give 3-D states with T33 and I")
    if len({float(r.r_g) for r in rows}) != 1:
        raise ValueError("fit_n1_law: the states mix shapes; fit one r_g at a time")
    shape = shape if shape is not None else GrainShape(float(rows[0].r_g))
    Ls = np.array([_state_flow(r, 1.0) for r in rows])
    As = np.array([_state_fabric(r, L, shape) for r, L in zip(rows, Ls, strict=True)])
    mu = np.array([float(friction.mu(r.I)) for r in rows])
    data = np.array([[r.T11, r.T12, r.T33] for r in rows])
    sigma = _sigma(rows)
    sw = np.sqrt([weights[1], weights[0], weights[2]])
    unit = ConstantFriction(1.0)
    eta_lo, eta_hi = -0.75, 5.0

    def params(x: np.ndarray) -> tuple[float, float, float]:
        lo, hi = _nu_range(name, x[1], nu_cap)
        return x[0], x[1], lo + x[2] * (hi - lo)

    def model(phi: float, eta: float, nu: float) -> np.ndarray:
        law = build_law(name, unit, 1.0, eta, nu, allow_non_dissipative=True)
        tau = (
            law.deviatoric_stress(Ls, As, 1.0)
            if isinstance(law, N1StressLaw)
            else deviatoric_stress(law, Ls, As, 1.0)
        )
        T = -np.eye(3) + (phi * mu)[:, None, None] * tau  # T/p with μ(I) of each state
        return T / -np.minimum(T[:, 1:2, 1:2], -1e-3)  # T22 = -1 (kept finite where T22 >= 0)

    def components(T: np.ndarray) -> np.ndarray:
        return np.stack([T[:, 0, 0], T[:, 0, 1], T[:, 2, 2]], axis=-1)

    def residual(x: np.ndarray) -> np.ndarray:
        return (sw * (components(model(*params(x))) - data) / sigma).ravel()

    def start(s: Sequence[float]) -> np.ndarray:
        lo, hi = _nu_range(name, float(np.clip(s[1], eta_lo, eta_hi)), nu_cap)
        t = 0.5 if hi <= lo else (float(np.clip(s[2], lo, hi)) - lo) / (hi - lo)
        return np.clip([s[0], s[1], t], [0.0, eta_lo, 0.0], [1e3, eta_hi, 1.0])

    best = None
    for s in (*_STARTS, *(() if x0 is None else (x0,))):
        sol = least_squares(
            residual, start(s), bounds=([0.0, eta_lo, 0.0], [1e3, eta_hi, 1.0]), x_scale="jac", max_nfev=500
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    phi, eta, nu = (float(v) for v in params(best.x))
    T = model(phi, eta, nu)
    res = components(T) - data
    w = np.array([weights[1], weights[0], weights[2]])
    n1_model, n1_data = T[:, 0, 0] - T[:, 1, 1], data[:, 0] + 1.0
    law_at = _law_at_state(name, friction, phi, eta, nu)
    return N1Fit(
        name=name,
        r_g=float(rows[0].r_g),
        phi=phi,
        eta=eta,
        nu=nu,
        cost=float(np.sum(w * res**2)),
        objective=float(np.sum(w * (res / sigma) ** 2)),
        chi2=float(np.sum((res / sigma) ** 2)),
        n_data=res.size,
        k=N_PARAMETERS[name],
        model=T,
        n1_within=int(np.sum(np.abs(n1_model - n1_data) <= 2.0 * sigma[:, 0])),
        admissible=is_admissible(name, eta, nu),
        states=tuple(check_well_posed(law_at(r), L, A) for r, L, A in zip(rows, Ls, As, strict=True)),
        reachable=_reachable(law_at, rows, shape) if check_reachable else None,
        nu_cap=float(nu_cap),
        success=bool(best.success),
    )


def _reachable(
    law_at: Callable[[DemState], StressLaw | N1StressLaw], rows: list[DemState], shape: GrainShape
) -> tuple[int, int]:
    """(well-posed, total) over the reachable fabrics × flows × the states' I."""
    fabrics = [A for _, A in reachable_fabrics(shape)]
    counts = [count_well_posed(law_at(r), fabrics, unit_rate_flows().values()) for r in rows]
    return sum(c[0] for c in counts), sum(c[1] for c in counts)


def _law_at_state(
    name: LawName, friction: FrictionLaw, phi: float, eta: float, nu: float
) -> Callable[[DemState], StressLaw | N1StressLaw]:
    """State -> the law with its μ(I), d_g = I so that unit-rate flows at p = 1 have the state's I."""

    def law_at(state: DemState) -> StressLaw | N1StressLaw:
        assert state.I is not None  # fit_n1_law requires it
        return build_law(name, friction, phi, eta, nu, d_g=float(state.I), allow_non_dissipative=True)

    return law_at


def fit_well_posed(
    rows: list[DemState],
    friction: FrictionLaw,
    name: LawName,
    *,
    steps: int = 10,
    free: N1Fit | None = None,
    **kwargs: Any,
) -> N1Fit | None:
    """The fit with the largest |ν| cap that is well-posed at every calibration state (bisection), or None.

    None when even ν = 0 is not well-posed there. ``free``: the uncapped fit, if
    already made; kwargs go to :func:`fit_n1_law`.
    """
    check_reachable = kwargs.pop("check_reachable", True)
    if free is None:
        free = fit_n1_law(rows, friction, name, check_reachable=False, **kwargs)
    if free.well_posed_states and (free.reachable is not None or not check_reachable):
        return free
    if free.well_posed_states:
        return fit_n1_law(rows, friction, name, check_reachable=check_reachable, **kwargs)
    lo, hi, good = 0.0, abs(free.nu), None
    low = fit_n1_law(rows, friction, name, nu_cap=0.0, check_reachable=False, **kwargs)
    if not low.well_posed_states:
        return None
    good = low
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        f = fit_n1_law(
            rows,
            friction,
            name,
            nu_cap=mid,
            check_reachable=False,
            x0=(good.phi, good.eta, good.nu),
            **kwargs,
        )
        if f.well_posed_states:
            lo, good = mid, f
        else:
            hi = mid
    return fit_n1_law(
        rows,
        friction,
        name,
        nu_cap=good.nu_cap,
        check_reachable=check_reachable,
        x0=(good.phi, good.eta, good.nu),
        **kwargs,
    )


# ----------------------------------------------------------------------------- the comparison

Constraint = Literal["admissible", "well-posed at the states"]
"""How a law was fitted: inside its dissipation region, and also well-posed at the calibration states."""
Variant = tuple[LawName, Constraint]
"""(law name, constraint)."""


def compare_n1_laws(
    states: list[DemState],
    friction: FrictionLaw,
    *,
    weights: tuple[float, float, float] = (3.0, 1.0, 1.0),
    check_reachable: bool = True,
) -> dict[Variant, dict[float, N1Fit | None]]:
    """Every law fitted to every elongated shape (r_g > 0) of 3-D states: {(name, constraint): {r_g: fit}}.

    Each law is fitted admissible; an N1 law that is ill-posed at some calibration
    state is also fitted with the largest well-posed |ν| cap (:func:`fit_well_posed`;
    None where even ν = 0 is ill-posed). Spheres are left out: at their isotropic
    fabric ν has no effect and η is not identifiable. ``check_reachable=False``
    skips the checks along the reachable fabrics (:func:`default_law` does not use them).
    """
    groups: dict[float, list[DemState]] = {}
    for s in states:
        if s.r_g > 0.0:
            groups.setdefault(float(s.r_g), []).append(s)
    out: dict[Variant, dict[float, N1Fit | None]] = {}
    for name in LAW_NAMES:
        fits = {
            rg: fit_n1_law(rows, friction, name, weights=weights, check_reachable=check_reachable)
            for rg, rows in sorted(groups.items())
        }
        out[(name, "admissible")] = dict(fits)
        if name != "thesis" and not all(f.well_posed_states for f in fits.values()):
            out[(name, "well-posed at the states")] = {
                rg: fit_well_posed(
                    groups[rg], friction, name, weights=weights, free=f, check_reachable=check_reachable
                )
                for rg, f in fits.items()
            }
    return out


@dataclass(frozen=True)
class LawTotal:
    """One law variant over every shape of one friction (:func:`law_totals`).

    Attributes:
        variant: (name, constraint).
        complete: every shape has a fit (a well-posed variant may have none).
        objective: Σ C_σ; k: Σ parameters; n_data: Σ fitted data.
        admissible, well_posed_states: for every shape.
        reachable: (well-posed, total) checks along the reachable fabrics, summed.
        n1_within: states with N1 within 2σ; n_states: states.
    """

    variant: Variant
    complete: bool
    objective: float
    k: int
    n_data: int
    admissible: bool
    well_posed_states: bool
    reachable: tuple[int, int]
    n1_within: int
    n_states: int

    @property
    def aic(self) -> float:
        """Σ C_σ + 2 Σ k (NaN unless complete: totals over fewer shapes do not compare)."""
        return information_criteria(self.objective, self.k, self.n_data)[0] if self.complete else math.nan

    @property
    def bic(self) -> float:
        """Σ C_σ + Σ k ln(Σ n) (NaN unless complete)."""
        return information_criteria(self.objective, self.k, self.n_data)[1] if self.complete else math.nan


def law_totals(results: dict[Variant, dict[float, N1Fit | None]]) -> dict[Variant, LawTotal]:
    """The totals over the shapes of each variant of :func:`compare_n1_laws`."""
    out = {}
    for variant, fits in results.items():
        got = [f for f in fits.values() if f is not None]
        reach = [f.reachable for f in got if f.reachable is not None]
        out[variant] = LawTotal(
            variant=variant,
            complete=len(got) == len(fits),
            objective=sum(f.objective for f in got),
            k=sum(f.k for f in got),
            n_data=sum(f.n_data for f in got),
            admissible=all(f.admissible for f in got),
            well_posed_states=all(f.well_posed_states for f in got),
            reachable=(sum(r[0] for r in reach), sum(r[1] for r in reach)),
            n1_within=sum(f.n1_within for f in got),
            n_states=sum(len(f.states) for f in got),
        )
    return out


def default_law(totals: dict[Variant, LawTotal]) -> Variant:
    """The variant of least total AIC among the complete, admissible laws well-posed at every state fitted.

    The thesis law stays the default when no N1 law qualifies and beats it.
    """
    ok = [t for t in totals.values() if t.complete and t.admissible and t.well_posed_states]
    thesis: Variant = ("thesis", "admissible")
    if not ok:
        return thesis
    return min(ok, key=lambda t: t.aic).variant

"""The fit of the stress law to DEM states: φ, η (optionally ν) by the thesis's cost (2.34).

The model stress of each state is :func:`~granular_fem.calibration.model.model_stress`
(normalised so that the model's T22 = -1 like the data's). The parameters
minimise the thesis's cost (2.34), summed over the states::

    C = α (T12_m - T12_e)² + β (T11_m - T11_e)² + κ (T33_m - T33_e)²,   α = 3, β = κ = 1,

without the T33 term for 2-D data. ν follows the thesis unless fitted: ν = 0
in 3-D (eq. 2.29), ν = η in 2-D (eq. 3.11).

Since τ/p = φ [S0 + η S1 + ν S2] with S0, S1, S2 the stresses of the law at
(φ, η, ν) = (1, 0, 0), (1, 1, 0) - S0, (1, 0, 1) - S0 (evaluated once per state
with :func:`granular_fem.stress.deviatoric_stress`), the fit needs no further
calls of the law; the result is re-evaluated with the full law at the end.

Standard errors, where the rows give them, weight the fit (``use_se``): each
term of (2.34) is divided by the variance of its datum,
``C_σ = Σ α (ΔT12/σ12)² + β (ΔT11/σ11)² + κ (ΔT33/σ33)²`` (α, β, κ still weight
the components; weights = (1, 1, 1) is the plain χ²), and the standard errors
of the fitted parameters propagate them (linearised, sandwich form
``H⁻¹ Jᵀ Σ J H⁻¹`` with J the Jacobian of the weighted residuals, H = JᵀJ).
Without standard errors the parameters' covariance uses the residual scatter.
:attr:`FitResult.cost` is always the unweighted thesis cost (2.34).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from ..friction import FrictionLaw
from ..options import NuWeight
from ..shape import GrainShape
from ..stress import (
    StressLaw,
    deviatoric_stress,
    dissipation_density,
    dissipation_margin,
    dissipation_region,
    is_dissipative,
)
from .dem import DemState
from .model import (
    Normalisation,
    _check_normalisation,
    _law_at_state,
    _law_stress,
    _quiet_replace,
    _state_fabric,
    _state_flow,
)

__all__ = ["FitResult", "fit_parameters", "fit_by_shape"]


def _basis(law: StressLaw, state: DemState, L: np.ndarray, A: np.ndarray) -> np.ndarray:
    """(3, d, d): τ/p for (φ, η, ν) = (1, 0, 0); and the η and ν parts at unit coefficient."""
    base = _quiet_replace(_law_at_state(law, state), phi=1.0, eta=0.0, nu=0.0)
    S0 = deviatoric_stress(base, L, A, 1.0)
    S1 = deviatoric_stress(_quiet_replace(base, eta=1.0), L, A, 1.0) - S0
    S2 = deviatoric_stress(_quiet_replace(base, nu=1.0), L, A, 1.0) - S0
    return np.stack([S0, S1, S2])


@dataclass(frozen=True)
class FitResult:
    """Result of :func:`fit_parameters`.

    Attributes:
        phi: φ (library convention; ``phi_thesis = c φ``).
        eta: η.
        nu: ν (= η in 2-D and 0 in 3-D unless fitted).
        cost: the thesis's cost (2.34) summed over the states.
        residuals: (n, 3) model - data for (T11, T12, T33), normalised by |T22|
            (NaN where the data have no such component).
        relative_errors: (n, 3) |model - data| / |data| for (T11, T12, T33).
        model: (n, d, d) normalised model stresses.
        law: the fitted :class:`~granular_fem.stress.StressLaw`.
        fabric: (n, d, d) the fabrics used (measured or steady).
        weights: (α, β, κ).
        nu_weight: "unit" or "rate".
        fit_nu: whether ν was a free parameter.
        normalisation: "T22" or "p" (see :func:`model_stress`).
        dissipative: φ ≥ 0, (η, ν) inside the exact dissipation region of the law
            (:func:`~granular_fem.stress.is_dissipative`: T:D ≥ 0 for every fabric and
            flow; 3-D, ν = 0: η ≥ -3/4) and T:D ≥ 0 at every fitted state.
        success: the optimiser's flag.
        message: the optimiser's message.
        se_weighted: whether the residuals were divided by the data's standard errors.
        objective: the minimised cost (= cost unless se_weighted: then C_σ of the
            module docstring).
        covariance: covariance of the fitted parameters (φ, η[, ν]), linearised at
            the optimum: propagated from the data's standard errors if
            se_weighted, else from the residual scatter (NaN without spare data).
        reduced_chi2: Σ ((model - data)/σ)² / (n - p) over the fitted components
            if se_weighted (≫ 1: the model does not fit within the errors), else NaN.
        constrained: whether the fit was constrained (``eta_bounds`` or ``admissible``).
        at_bound: the optimum lies on a constraint (η on a bound, or |ν| = ν_max(η));
            the covariance is then the linearised one of the unconstrained problem
            at that point, not a confidence region of the constrained fit.
    """

    phi: float
    eta: float
    nu: float
    cost: float
    residuals: np.ndarray
    relative_errors: np.ndarray
    model: np.ndarray
    law: StressLaw
    fabric: np.ndarray
    weights: tuple[float, float, float]
    nu_weight: NuWeight
    fit_nu: bool
    normalisation: Normalisation
    dissipative: bool
    success: bool
    message: str
    se_weighted: bool = False
    objective: float = float("nan")
    covariance: np.ndarray | None = None
    reduced_chi2: float = float("nan")
    constrained: bool = False
    at_bound: bool = False

    @property
    def phi_thesis(self) -> float:
        """φ in the thesis's convention, c φ (= sqrt(2) φ by default)."""
        return self.law.c * self.phi

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of (φ, η[, ν]) from :attr:`covariance` (NaN if unknown)."""
        if self.covariance is None:
            return np.full(3 if self.fit_nu else 2, np.nan)
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def fit_parameters(
    rows: list[DemState],
    law_template: StressLaw | FrictionLaw | None = None,
    nu_weight: NuWeight | None = None,
    fit_nu: bool = False,
    weights: tuple[float, float, float] = (3.0, 1.0, 1.0),
    *,
    friction: FrictionLaw | None = None,
    gamma_dot: float = 1.0,
    shape: GrainShape | None = None,
    x0: tuple[float, ...] | None = None,
    normalisation: Normalisation = "T22",
    use_se: bool | None = None,
    eta_bounds: tuple[float, float] | None = None,
    admissible: bool = False,
) -> FitResult:
    """Fit φ, η (and optionally ν) of the stress law to DEM states by minimising (2.34).

    All rows share one set of parameters (fit one shape ratio at a time, or use
    :func:`fit_by_shape`). See :mod:`granular_fem.calibration.model` for the model and
    the normalisation (model T22 = -1).

    Args:
        rows: DEM states, all of one dimension.
        law_template: a :class:`StressLaw` whose other settings (friction, c,
            ν weight, γ̇_ref, δ, ...) are kept, or a friction law.
        nu_weight: "unit" or "rate"; overrides the template's.
        fit_nu: fit ν as a third parameter (else ν = η in 2-D, 0 in 3-D). In
            2-D simple shear the η-term equals η N for every fabric (2-D
            identity N A + A N = (N:A) 1 + N for traceless N and tr A = 1), so
            only φ(1 + η) and φν are identifiable (thesis section 3.2): with
            ``fit_nu`` a 2-D fit returns one point of a line of equal cost.
        weights: (α, β, κ) of the cost (2.34).
        friction: alternative to ``law_template``.
        gamma_dot: |γ̇| of the model shear (1/s), for the "rate" weight.
        shape: λ, ψ for the steady fabric (default Nadler's of each row's r_g).
        x0: starting point (φ, η[, ν]); default: several starts.
        normalisation: ``"T22"`` (default, model T22 = -1) or ``"p"`` (model at
            p = |T22_DEM|, the thesis's convention); see :func:`model_stress`.
        use_se: divide each residual by the datum's standard error (module
            docstring). None (default): if every fitted datum (T11, T12 and, in
            3-D, T33 of every row) has one; True: require them; False: ignore them.
        eta_bounds: (lower, upper) bounds on η (either may be ±inf).
        admissible: constrain (η, ν) to the exact dissipation region of the law
            (:func:`~granular_fem.stress.dissipation_region`: T:D ≥ 0 for every
            fabric and flow). With ν fixed it is a bound on η (3-D ν = 0: η ≥ -3/4;
            2-D ν = η, "unit": η ≥ -(2 - √2)); with ``fit_nu`` the fit runs in
            (φ, η, t), ν = t ν_max(η), |t| ≤ 1. The "rate" weight admits no ν ≠ 0,
            so it cannot be combined with a fitted or 2-D (ν = η) ν.

    Returns:
        A :class:`FitResult`.

    Raises:
        ValueError: no rows, mixed dimensions, bad weights, empty bounds, an
            admissible fit that cannot exist (the "rate" weight with ν ≠ 0), or
            standard errors given for some fitted data but not all (with
            ``use_se`` None or True).
    """
    rows = list(rows)
    if not rows:
        raise ValueError("fit_parameters: no DEM states given")
    dims = {r.dim for r in rows}
    if len(dims) != 1:
        raise ValueError(
            f"fit_parameters: the states mix dimensions {sorted(dims)}; fit each dimension separately"
        )
    d = dims.pop()
    if isinstance(law_template, StressLaw):
        template = law_template
    else:
        fr = law_template if law_template is not None else friction
        if fr is None:
            raise ValueError("fit_parameters: give law_template (a StressLaw or a friction law) or friction")
        template = StressLaw(fr)
    if nu_weight is not None:
        template = _quiet_replace(template, nu_weight=nu_weight)
    _check_normalisation(normalisation)
    a_w, b_w, k_w = (float(w) for w in weights)
    if min(a_w, b_w, k_w) < 0.0:
        raise ValueError(f"fit_parameters: weights {weights} must be >= 0")

    fabrics, bases, data_rows = [], [], []
    for r in rows:
        L = _state_flow(r, gamma_dot)
        A = _state_fabric(r, L, shape)
        fabrics.append(A)
        bases.append(_basis(template, r, L, A))
        data_rows.append((r.T11, r.T12, np.nan if r.T33 is None else r.T33))
    data = np.array(data_rows)
    sw = np.sqrt([b_w, a_w, k_w])
    sigma_rows, have = [], 0
    for r in rows:
        comps = ("T11", "T12") + (("T33",) if r.dim == 3 and r.T33 is not None else ())
        got = [r.stderr(c) for c in comps]
        have += sum(g is not None for g in got)
        sigma_rows.append([np.nan if g is None else g for g in got] + [np.nan] * (3 - len(got)))
    sigma = np.array(sigma_rows)
    n_fitted = sum(2 + (r.dim == 3 and r.T33 is not None) for r in rows)
    if use_se is None:
        if 0 < have < n_fitted:
            raise ValueError(
                f"fit_parameters: standard errors are given for {have} of the {n_fitted} fitted data "
                "(T11, T12, T33 of each row); give them for all, or pass use_se=False to ignore them"
            )
        use_se = have == n_fitted
    elif use_se and have < n_fitted:
        raise ValueError(
            f"fit_parameters: use_se=True but only {have} of the {n_fitted} fitted data have a standard error"
        )
    scale = sigma if use_se else np.ones_like(sigma)

    nx = 3 if fit_nu else 2
    lo = [0.0, -5.0, -10.0][:nx]
    hi = [1e3, 5.0, 10.0][:nx]
    if eta_bounds is not None:
        lo[1], hi[1] = max(lo[1], float(eta_bounds[0])), min(hi[1], float(eta_bounds[1]))
    region = dissipation_region(d, template.nu_weight)
    through_t = bool(admissible and fit_nu)  # ν = t ν_max(η), |t| ≤ 1
    if admissible:
        if template.nu_weight == "rate" and (fit_nu or d == 2):
            raise ValueError(
                "fit_parameters: admissible=True with the 'rate' weight allows only nu = 0 (no nu != 0 "
                "dissipates at every rate); use nu_weight='unit', or fit_nu=False in 3-D"
            )
        if d == 2 and not fit_nu:  # ν = η: 1 + η ≥ |η|/√2
            lo[1] = max(lo[1], -1.0 / (1.0 + 1.0 / math.sqrt(2.0)))
        else:
            lo[1] = max(lo[1], region.eta_min)
        if through_t:
            lo[2], hi[2] = -1.0, 1.0
    if lo[1] >= hi[1]:
        raise ValueError(f"fit_parameters: the bounds on eta [{lo[1]:g}, {hi[1]:g}] are empty")

    def params(x: np.ndarray) -> tuple[float, float, float]:
        phi, eta = x[0], x[1]
        if through_t:
            nu = x[2] * region.nu_max(eta)
        else:
            nu = x[2] if fit_nu else (eta if d == 2 else 0.0)
        return phi, eta, nu

    def residual_p(phi: float, eta: float, nu: float) -> np.ndarray:
        out = []
        for S, (t11, t12, t33), sc in zip(bases, data, scale, strict=True):
            d_ = S.shape[-1]
            T = -np.eye(d_) + phi * (S[0] + eta * S[1] + nu * S[2])
            if normalisation == "T22":
                T = T / -min(T[1, 1], -1e-3)  # (kept finite where T22 >= 0)
            out += [sw[0] * (T[0, 0] - t11) / sc[0], sw[1] * (T[0, 1] - t12) / sc[1]]
            if d_ == 3 and not math.isnan(t33):
                out.append(sw[2] * (T[2, 2] - t33) / sc[2])
        return np.array(out)

    def residual(x: np.ndarray) -> np.ndarray:
        return residual_p(*params(x))

    def start(s: Sequence[float]) -> np.ndarray:
        x = np.array(s[:nx], dtype=float)
        if through_t:
            x[2] = x[2] / max(region.nu_max(float(np.clip(x[1], lo[1], hi[1]))), 1e-12)
        return np.clip(x, lo, hi)

    starts = (
        [tuple(x0)]
        if x0 is not None
        else [s[:nx] for s in ((1.0, 0.0, 0.0), (2.0, -0.3, -0.3), (3.0, 0.3, 0.3), (0.5, -0.6, 0.5))]
    )
    best = None
    for s in starts:
        sol = least_squares(
            residual,
            start(s),
            bounds=(lo, hi),
            method="trf",
            x_scale="jac",
            ftol=1e-15,
            xtol=1e-15,
            gtol=1e-15,
            max_nfev=2000,
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None  # starts is never empty
    phi, eta, nu = params(best.x)
    nu_checked = nu if template.nu_weight == "unit" else 0.0  # what StressLaw checks
    law = _quiet_replace(
        template,
        phi=float(phi),
        eta=float(eta),
        nu=float(nu),
        allow_non_dissipative=bool(
            template.allow_non_dissipative or dissipation_margin(eta, nu_checked, template.dim or 3) < 0.0
        ),
    )

    models, res_rows, rel, diss = [], [], [], []
    for r, A, (t11, t12, t33) in zip(rows, fabrics, data, strict=True):
        L = _state_flow(r, gamma_dot)
        T = _law_stress(law, r, L, A, normalisation)  # the full law, not the basis
        diss.append(float(dissipation_density(_law_at_state(law, r), L, A, 1.0)))
        models.append(T)
        m = np.array([T[0, 0], T[0, 1], T[2, 2] if r.dim == 3 else np.nan])
        e = np.array([t11, t12, t33])
        res_rows.append(m - e)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel.append(np.abs(m - e) / np.abs(e))
    res = np.array(res_rows)
    cost = float(np.nansum(np.array([b_w, a_w, k_w]) * res**2))
    objective = float(np.nansum(np.array([b_w, a_w, k_w]) * (res / scale) ** 2))
    if not math.isclose(objective, 2.0 * best.cost, rel_tol=1e-8, abs_tol=1e-14):
        raise RuntimeError(
            f"fit_parameters: the law re-evaluated at the optimum gives cost {objective:.6g}, the fit "
            f"{2 * best.cost:.6g}: the stress law is not linear in (φ, φη, φν) as assumed"
        )
    # linearised covariance (sandwich): δx = -H⁻¹ Jᵀ δr, δr_k = -sqrt(w_k) δe_k / s_k
    J = np.asarray(best.jac) if not through_t else _jacobian(residual_p, (phi, eta, nu))
    wk = np.concatenate([[b_w, a_w] + ([k_w] if not math.isnan(t[2]) else []) for t in data])
    n_data, n_par = J.shape
    H_inv = np.linalg.pinv(J.T @ J)
    if use_se:
        var_r = wk  # Var(δe_k) = σ_k² = s_k²
        dof = n_data - n_par
        chi2 = float(np.nansum((res / sigma) ** 2))
        reduced = chi2 / dof if dof > 0 else float("nan")
    else:
        dof = n_data - n_par
        s2 = float(np.nansum(res**2)) / dof if dof > 0 else float("nan")
        var_r = wk * s2
        reduced = float("nan")
    covariance = H_inv @ (J.T @ (var_r[:, None] * J)) @ H_inv
    dissipative = bool(phi >= 0.0 and is_dissipative(eta, nu, d, template.nu_weight) and min(diss) >= 0.0)
    x = np.asarray(best.x)
    tight = 1e-9 * np.maximum(1.0, np.abs(x))
    on_bound = (np.abs(x - np.asarray(lo)) <= tight) | (np.abs(x - np.asarray(hi)) <= tight)
    constrained = bool(admissible or eta_bounds is not None)
    return FitResult(
        phi=float(phi),
        eta=float(eta),
        nu=float(nu),
        cost=cost,
        residuals=res,
        relative_errors=np.array(rel),
        model=np.array(models),
        law=law,
        fabric=np.array(fabrics),
        weights=(a_w, b_w, k_w),
        nu_weight=law.nu_weight,
        fit_nu=fit_nu,
        normalisation=normalisation,
        dissipative=dissipative,
        success=bool(best.success),
        message=str(best.message),
        se_weighted=bool(use_se),
        objective=objective,
        covariance=covariance,
        reduced_chi2=reduced,
        constrained=constrained,
        at_bound=bool(constrained and on_bound[1:].any()),
    )


def _jacobian(f: Callable[..., np.ndarray], p: ArrayLike, h: float = 1e-7) -> np.ndarray:
    """Central-difference Jacobian of the residual f(φ, η, ν) in (φ, η, ν)."""
    p = np.asarray(p, dtype=float)
    cols = []
    for k in range(p.size):
        e = np.zeros_like(p)
        e[k] = h * max(1.0, abs(p[k]))
        cols.append((f(*(p + e)) - f(*(p - e))) / (2.0 * e[k]))
    return np.column_stack(cols)


def fit_by_shape(
    rows: list[DemState], law_template: StressLaw | FrictionLaw | None = None, **kwargs: Any
) -> dict[float, FitResult]:
    """Fit φ, η per shape ratio (the thesis's procedure, section 2.3): {r_g: FitResult}.

    Args:
        rows: DEM states (one dimension).
        law_template: as in :func:`fit_parameters`.
        **kwargs: passed to :func:`fit_parameters`.
    """
    groups: dict[float, list[DemState]] = {}
    for r in rows:
        groups.setdefault(float(r.r_g), []).append(r)
    return {rg: fit_parameters(g, law_template, **kwargs) for rg, g in sorted(groups.items())}

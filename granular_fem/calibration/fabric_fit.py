"""The fit of λ, ψ of Nadler's fabric equation to measured steady fabrics (thesis 2.30).

The model fabric of a state is the steady fabric of its simple shear
(:func:`~granular_fem.fabric.steady_fabric`); the fit weights each fabric
component by its standard error where the data give them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from ..fabric import steady_fabric
from ..shape import GrainShape
from .dem import FABRIC_INDEX, DemState

__all__ = [
    "FabricFit",
    "SteadyFabricData",
    "fit_fabric_parameters",
    "least_squares_from_starts",
    "steady_fabric_data",
]

_FABRIC_COMPONENTS = {c: FABRIC_INDEX[c] for c in ("A11", "A12", "A22", "A33")}
"""The components a fit can use (A13 = A23 = 0 in simple shear)."""


@dataclass(frozen=True)
class FabricFit:
    """λ, ψ of Nadler's fabric equation fitted to measured steady fabrics (:func:`fit_fabric_parameters`).

    Attributes:
        lam, psi: the fitted tumbling and diffusion parameters.
        covariance: (2, 2) of (λ, ψ), linearised (from the standard errors if
            se_weighted, else scaled by the residual variance).
        chi2: Σ ((A_model - A)/σ)² over the fitted components (σ = 1 without errors).
        dof: data minus 2.
        se_weighted: whether the data's standard errors weighted the fit.
        components: the fitted components (e.g. A11, A12, A22).
        model: (n, 3, 3) steady fabrics of the fit at the states' flows.
        success: the optimiser's flag.
        at_bound: λ ended on its bound |λ| = 1 (the data want more alignment than the
            equation allows; the covariance is then not meaningful for λ).
    """

    lam: float
    psi: float
    covariance: np.ndarray
    chi2: float
    dof: int
    se_weighted: bool
    components: tuple[str, ...]
    model: np.ndarray
    success: bool
    at_bound: bool = False

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of (λ, ψ)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


@dataclass(frozen=True)
class SteadyFabricData:
    """Measured steady fabrics of one shape, as the fits of λ, ψ (and k) compare them with a model.

    Attributes:
        rows: the states.
        components: the fitted components (e.g. A11, A12, A22).
        values: (n, m) measured components.
        sigma: (n, m) their standard errors (ones if not se_weighted).
        se_weighted: whether ``sigma`` are the data's standard errors.
        L: (n, 3, 3) the states' velocity gradients ``±e1⊗e2`` (sign of T12).
    """

    rows: tuple[DemState, ...]
    components: tuple[str, ...]
    values: np.ndarray
    sigma: np.ndarray
    se_weighted: bool
    L: np.ndarray

    def model(self, lam: float, psi: float) -> np.ndarray:
        """(n, 3, 3) steady fabrics of Nadler's equation (thesis 2.30) at the states' flows."""
        return np.asarray(steady_fabric(self.L, lam, psi))

    def residual(self, lam: float, psi: float) -> np.ndarray:
        """((A_model - A)/σ) of the fitted components, flattened; 1e3 where no stable steady fabric exists."""
        try:
            A = self.model(lam, psi)
        except Exception:  # no stable steady state there: far from the data
            return np.full(self.values.size, 1e3)
        m = np.stack([A[:, i, j] for i, j in (_FABRIC_COMPONENTS[c] for c in self.components)], axis=1)
        return ((m - self.values) / self.sigma).ravel()


def steady_fabric_data(
    rows: list[DemState], components: tuple[str, ...], use_se: bool | None, owner: str
) -> SteadyFabricData:
    """Check and collect measured steady fabrics with their standard errors (:class:`SteadyFabricData`).

    Args:
        rows: 3-D states with a measured fabric (one shape).
        components: the fabric components fitted.
        use_se: weight by the standard errors (None: if all fitted components
            have one; True: require them; False: ignore them).
        owner: the caller's name, for the error messages.

    Raises:
        ValueError: no rows, a row without fabric, a 2-D row, an unknown
            component, or partial standard errors.
    """
    rows = list(rows)
    if not rows:
        raise ValueError(f"{owner}: no states given")
    bad = [c for c in components if c not in _FABRIC_COMPONENTS]
    if bad:
        raise ValueError(f"{owner}: unknown components {bad}; use {list(_FABRIC_COMPONENTS)}")
    measured: list[np.ndarray] = []
    for r in rows:
        if r.A is None or r.dim != 3:
            raise ValueError(f"{owner}: the state at r_g = {r.r_g}, I = {r.I} has no measured 3-D fabric")
        measured.append(r.A)
    data = np.array([[A[_FABRIC_COMPONENTS[c]] for c in components] for A in measured])
    se = np.array([[np.nan if r.stderr(c) is None else r.stderr(c) for c in components] for r in rows])
    have = int(np.isfinite(se).sum())
    if use_se is None:
        if 0 < have < se.size:
            raise ValueError(
                f"{owner}: standard errors for {have} of {se.size} fitted components; "
                "give all or pass use_se=False"
            )
        use_se = have == se.size
    elif use_se and have < se.size:
        raise ValueError(f"{owner}: use_se=True but only {have} of {se.size} have errors")
    sig = se if use_se else np.ones_like(data)
    Ls = np.zeros((len(rows), 3, 3))
    Ls[:, 0, 1] = [r.shear_sign for r in rows]
    return SteadyFabricData(tuple(rows), tuple(components), data, sig, bool(use_se), Ls)


def least_squares_from_starts(
    residual: Callable[[np.ndarray], np.ndarray],
    starts: Sequence[Sequence[float | None]],
    lower: Sequence[float],
    upper: Sequence[float],
) -> Any:
    """The best of bounded least-squares solves (scipy ``least_squares``, tolerances 1e-12) from starts.

    Each start is clipped into the bounds; the solution of least cost is returned
    (a scipy ``OptimizeResult``, with ``x``, ``cost`` = χ²/2 and ``jac``).
    """
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    best = None
    for st in starts:
        sol = least_squares(
            residual,
            np.clip(np.array(st, dtype=float), lo, hi),
            bounds=(lo, hi),
            xtol=1e-12,
            ftol=1e-12,
        )
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        raise ValueError("least_squares_from_starts: no start given")
    return best


def fit_fabric_parameters(
    rows: list[DemState],
    components: tuple[str, ...] = ("A11", "A12", "A22"),
    use_se: bool | None = None,
    x0: tuple[float, float] | None = None,
) -> FabricFit:
    """Fit λ, ψ so that the steady fabric of simple shear (thesis 2.30) matches measured fabrics.

    The model fabric is :func:`~granular_fem.fabric.steady_fabric` of
    ``v = ±γ̇ x2 e1`` (sign of each row's T12); it depends on the flow direction
    only, so all rows (e.g. several I of one shape) share it. The cost is
    Σ ((A_model - A)/σ)² over ``components`` (tr A = 1 makes A33 redundant given
    A11, A22; A13 = A23 = 0 in the model).

    Args:
        rows: 3-D states with a measured fabric (one shape).
        components: the fabric components fitted.
        use_se: weight by the standard errors (None: if all fitted components
            have one; True: require them; False: ignore them).
        x0: starting (λ, ψ); default Nadler's of the rows' mean r_g and two others.

    Returns:
        A :class:`FabricFit`.

    Raises:
        ValueError: no rows, a row without fabric, a 2-D row, an unknown
            component, or partial standard errors.
    """
    data = steady_fabric_data(rows, components, use_se, "fit_fabric_parameters")

    def residual(x: np.ndarray) -> np.ndarray:
        return data.residual(float(x[0]), float(x[1]))

    s0 = GrainShape(float(np.mean([r.r_g for r in data.rows])))
    starts = [tuple(x0)] if x0 is not None else [(s0.lam, s0.psi), (0.9, 0.1), (0.5, 0.5)]
    best = least_squares_from_starts(residual, starts, [-1.0, 1e-3], [1.0, 5.0])
    A = data.model(float(best.x[0]), float(best.x[1]))
    chi2 = float(2.0 * best.cost)
    dof = data.values.size - 2
    cov = np.linalg.pinv(best.jac.T @ best.jac)
    if not data.se_weighted:
        cov = cov * (chi2 / dof if dof > 0 else np.nan)
    return FabricFit(
        lam=float(best.x[0]),
        psi=float(best.x[1]),
        covariance=cov,
        chi2=chi2,
        dof=dof,
        se_weighted=data.se_weighted,
        components=tuple(components),
        model=A,
        success=bool(best.success),
        at_bound=bool(abs(best.x[0]) > 1.0 - 1e-6 or best.x[1] <= 1e-3 * (1 + 1e-6)),
    )

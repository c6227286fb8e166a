"""The fit of λ, ψ of Nadler's fabric equation to measured steady fabrics (thesis 2.30).

The model fabric of a state is the steady fabric of its simple shear
(:func:`~granular_fem.fabric.steady_fabric`); the fit weights each fabric
component by its standard error where the data give them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ..fabric import steady_fabric
from ..shape import GrainShape
from .dem import FABRIC_INDEX, DemState

__all__ = ["FabricFit", "fit_fabric_parameters"]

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
    rows = list(rows)
    if not rows:
        raise ValueError("fit_fabric_parameters: no states given")
    bad = [c for c in components if c not in _FABRIC_COMPONENTS]
    if bad:
        raise ValueError(f"fit_fabric_parameters: unknown components {bad}; use {list(_FABRIC_COMPONENTS)}")
    measured: list[np.ndarray] = []
    for r in rows:
        if r.A is None or r.dim != 3:
            raise ValueError(
                f"fit_fabric_parameters: the state at r_g = {r.r_g}, I = {r.I} has no measured 3-D fabric"
            )
        measured.append(r.A)
    data = np.array([[A[_FABRIC_COMPONENTS[c]] for c in components] for A in measured])
    se = np.array([[np.nan if r.stderr(c) is None else r.stderr(c) for c in components] for r in rows])
    have = int(np.isfinite(se).sum())
    if use_se is None:
        if 0 < have < se.size:
            raise ValueError(
                f"fit_fabric_parameters: standard errors for {have} of {se.size} fitted components; "
                "give all or pass use_se=False"
            )
        use_se = have == se.size
    elif use_se and have < se.size:
        raise ValueError(f"fit_fabric_parameters: use_se=True but only {have} of {se.size} have errors")
    sig = se if use_se else np.ones_like(data)
    Ls = np.zeros((len(rows), 3, 3))
    Ls[:, 0, 1] = [r.shear_sign for r in rows]
    idx = [_FABRIC_COMPONENTS[c] for c in components]

    def model(x):
        A = steady_fabric(Ls, float(x[0]), float(x[1]))
        return A, np.stack([A[:, i, j] for i, j in idx], axis=1)

    def residual(x):
        try:
            _, m = model(x)
        except Exception:  # no stable steady state there: far from the data
            return np.full(data.size, 1e3)
        return ((m - data) / sig).ravel()

    s0 = GrainShape(float(np.mean([r.r_g for r in rows])))
    starts = [tuple(x0)] if x0 is not None else [(s0.lam, s0.psi), (0.9, 0.1), (0.5, 0.5)]
    best = None
    for st in starts:
        sol = least_squares(
            residual,
            np.clip(np.array(st, dtype=float), [-1.0, 1e-3], [1.0, 5.0]),
            bounds=([-1.0, 1e-3], [1.0, 5.0]),
            xtol=1e-12,
            ftol=1e-12,
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None  # starts is never empty
    A, _ = model(best.x)
    chi2 = float(2.0 * best.cost)
    dof = data.size - 2
    cov = np.linalg.pinv(best.jac.T @ best.jac)
    if not use_se:
        cov = cov * (chi2 / dof if dof > 0 else np.nan)
    return FabricFit(
        lam=float(best.x[0]),
        psi=float(best.x[1]),
        covariance=cov,
        chi2=chi2,
        dof=dof,
        se_weighted=bool(use_se),
        components=tuple(components),
        model=A,
        success=bool(best.success),
        at_bound=bool(abs(best.x[0]) > 1.0 - 1e-6 or best.x[1] <= 1e-3 * (1 + 1e-6)),
    )

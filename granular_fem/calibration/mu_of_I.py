"""The fit of μ(I) = μ_s + μ_1 I^α to the steady states' friction (weighted least squares).

The friction law's form is :class:`~granular_fem.friction.PowerLawFriction`;
:meth:`MuIFit.friction` returns the fit as one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from ..friction import PowerLawFriction
from .dem import DemState

__all__ = ["MuIFit", "fit_mu_of_I", "reference_friction"]


@dataclass(frozen=True)
class MuIFit:
    """μ(I) = μ_s + μ_1 I^α fitted to steady states (:func:`fit_mu_of_I`).

    Attributes:
        mu_s, mu_1, alpha: the parameters (μ_s is the quasi-static limit I → 0).
        covariance: (3, 3) of (μ_s, μ_1, α); the α row and column are 0 if α was fixed.
        alpha_fixed: whether α was given rather than fitted.
        chi2: Σ ((μ_fit - μ)/σ)² (σ = the standard errors, or 1 without them).
        dof: data minus fitted parameters.
        se_weighted: whether the standard errors weighted the fit (and set the covariance;
            otherwise the residual scatter does, NaN if dof = 0).
        I, mu, mu_se: the data (mu_se None if not given).
    """

    mu_s: float
    mu_1: float
    alpha: float
    covariance: np.ndarray
    alpha_fixed: bool
    chi2: float
    dof: int
    se_weighted: bool
    I: np.ndarray
    mu: np.ndarray
    mu_se: np.ndarray | None

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of (μ_s, μ_1, α) (0 for a fixed α)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def __call__(self, I: ArrayLike) -> np.ndarray:
        """μ at I."""
        return self.mu_s + self.mu_1 * np.asarray(I, dtype=float) ** self.alpha

    def friction(self) -> PowerLawFriction:
        """The fit as a :class:`~granular_fem.friction.PowerLawFriction`."""
        return PowerLawFriction(self.mu_s, self.mu_1, self.alpha)


def fit_mu_of_I(
    I: ArrayLike, mu: ArrayLike, mu_se: ArrayLike | None = None, alpha: float | None = 0.4
) -> MuIFit:
    """Fit μ(I) = μ_s + μ_1 I^α by (weighted) least squares.

    With α fixed the model is linear in (μ_s, μ_1): weighted linear least squares,
    covariance (Mᵀ W M)⁻¹ with W = diag(1/σ²) (exact for Gaussian errors). With
    α free (``alpha=None``) it is solved by non-linear least squares and the
    covariance is the linearised (JᵀJ)⁻¹ of the weighted residuals. Without
    standard errors the covariance is scaled by the residual variance χ²/dof.
    The error of I itself is neglected.

    Args:
        I: inertial numbers (> 0), at least 2 distinct (4 with α free).
        mu: μ = T12/|T22| at those I.
        mu_se: their standard errors (> 0), or None (unweighted).
        alpha: the exponent, or None to fit it.

    Returns:
        A :class:`MuIFit`.

    Raises:
        ValueError: too few or bad data.
    """
    I = np.asarray(I, dtype=float).ravel()
    mu = np.asarray(mu, dtype=float).ravel()
    if I.shape != mu.shape or not (np.all(np.isfinite(I)) and np.all(np.isfinite(mu))):
        raise ValueError(f"fit_mu_of_I: I {I} and mu {mu} must be finite arrays of one length")
    if np.any(I <= 0.0):
        raise ValueError(f"fit_mu_of_I: every I must be positive, got {I}")
    need = 2 if alpha is not None else 4
    if len(np.unique(I)) < need:
        raise ValueError(
            f"fit_mu_of_I: {len(np.unique(I))} distinct inertial numbers; "
            + (
                "μ_s and μ_1 need at least 2"
                if alpha is not None
                else "fitting α too needs at least 4 (3 parameters and one to check them): fix alpha"
            )
        )
    if mu_se is not None:
        sig = np.asarray(mu_se, dtype=float).ravel()
        if sig.shape != mu.shape or not np.all(np.isfinite(sig) & (sig > 0.0)):
            raise ValueError(f"fit_mu_of_I: mu_se {sig} must be positive numbers, one per mu")
    else:
        sig = np.ones_like(mu)
    if alpha is not None:
        if not alpha > 0.0:
            raise ValueError(f"fit_mu_of_I: alpha = {alpha!r} must be positive")
        M = np.column_stack([np.ones_like(I), I**alpha]) / sig[:, None]
        coef, *_ = np.linalg.lstsq(M, mu / sig, rcond=None)
        cov2 = np.linalg.inv(M.T @ M)
        x = np.array([coef[0], coef[1], alpha])
        cov = np.zeros((3, 3))
        cov[:2, :2] = cov2
    else:

        def res(x: np.ndarray) -> np.ndarray:
            return (x[0] + x[1] * I ** x[2] - mu) / sig

        best = None
        for a0 in (0.3, 0.5, 1.0):
            M = np.column_stack([np.ones_like(I), I**a0]) / sig[:, None]
            c0, *_ = np.linalg.lstsq(M, mu / sig, rcond=None)
            sol = least_squares(
                res, [c0[0], c0[1], a0], bounds=([-np.inf, -np.inf, 0.01], [np.inf, np.inf, 5.0]), xtol=1e-14
            )
            if best is None or sol.cost < best.cost:
                best = sol
        assert best is not None  # three starts
        x = best.x
        cov = np.linalg.pinv(best.jac.T @ best.jac)
    chi2 = float(np.sum(((x[0] + x[1] * I ** x[2] - mu) / sig) ** 2))
    dof = len(I) - (2 if alpha is not None else 3)
    if mu_se is None:
        cov = cov * (chi2 / dof if dof > 0 else np.nan)
    return MuIFit(
        mu_s=float(x[0]),
        mu_1=float(x[1]),
        alpha=float(x[2]),
        covariance=cov,
        alpha_fixed=alpha is not None,
        chi2=chi2,
        dof=dof,
        se_weighted=mu_se is not None,
        I=I,
        mu=mu,
        mu_se=None if mu_se is None else sig,
    )


def reference_friction(states: list[DemState], alpha: float = 0.4) -> tuple[PowerLawFriction, MuIFit]:
    """μ(I) = μ_s + μ_1 I^α of the isotropic grains (r_g = 0) among ``states``, at fixed α.

    :func:`fit_mu_of_I` on their T12 (= μ at T22 = -1), weighted by the standard
    errors of T12 where every such state gives one; negative coefficients are
    clipped to 0 (the law needs μ_s, μ_1 ≥ 0). Returns the friction law and the fit.
    """
    spheres = [s for s in states if s.r_g == 0.0 and s.I is not None]
    I = [float(s.I) for s in spheres if s.I is not None]
    se = [s.stderr("T12") for s in spheres]
    known = [e for e in se if e is not None]  # weighted only when every state has its error
    fit = fit_mu_of_I(
        I, [abs(s.T12) for s in spheres], known if known and len(known) == len(se) else None, alpha
    )
    return PowerLawFriction(float(max(fit.mu_s, 0.0)), float(max(fit.mu_1, 0.0)), alpha), fit

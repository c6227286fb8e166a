"""The fit of an exponential relaxation y(γ) = y_inf + dy exp(-(γ - start)/γ_r) along a shear's strain.

:class:`RelaxationFit` carries the strain scale γ_r of a transient and whether
the data pin it down (a γ_r within the strain span, known to a factor 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["RelaxationFit", "fit_relaxation"]


@dataclass(frozen=True)
class RelaxationFit:
    """An exponential relaxation ``y = y_inf + dy exp(-(γ - start)/gamma_r)`` (:func:`fit_relaxation`).

    Attributes:
        y_inf, dy, gamma_r: the fitted asymptote, amplitude and strain scale.
        y_inf_se, gamma_r_se: their standard errors from the fit's covariance
            (scaled by the residual scatter; optimistic for correlated data).
        start: the strain the fit starts at.
        span: the strain range fitted.
        rms: root-mean-square residual.
        resolved: whether the data pin the relaxation down: γ_r positive,
            shorter than the span and known to better than a factor 2. Where
            it is False there is no trend, or one whose end is not in sight,
            and ``y_inf`` is an extrapolation the data do not support.
    """

    y_inf: float
    dy: float
    gamma_r: float
    y_inf_se: float
    gamma_r_se: float
    start: float
    span: float
    rms: float
    resolved: bool

    def __call__(self, strain: ArrayLike) -> np.ndarray:
        """The fitted curve at the given strain(s)."""
        return self.y_inf + self.dy * np.exp(-(np.asarray(strain, dtype=float) - self.start) / self.gamma_r)


def fit_relaxation(strain: ArrayLike, y: ArrayLike, start: float = 0.0) -> RelaxationFit:
    """Fit ``y(γ) = y_inf + dy exp(-(γ - start)/γ_r)`` to the points with γ >= start (least squares).

    Used for the fabric and μ of the DEM shear runs along their strain (how far a
    window is from steady, and how fast the grains align) and for the same
    measure of a model's transient.

    Args:
        strain: (n,) strains γ.
        y: (n,) values.
        start: first strain fitted (to skip an initial layer).

    Returns:
        A :class:`RelaxationFit`; a fit the optimiser cannot close returns
        ``resolved=False`` with NaN errors.

    Raises:
        ValueError: fewer than 4 points past ``start``, or non-finite data.
    """
    from scipy.optimize import curve_fit

    x = np.asarray(strain, dtype=float)
    v = np.asarray(y, dtype=float)
    sel = x >= start
    x, v = x[sel], v[sel]
    if x.size < 4 or not (np.isfinite(x).all() and np.isfinite(v).all()):
        raise ValueError(f"fit_relaxation: needs >= 4 finite points past strain {start}; got {x.size}")
    span = float(x.max() - x.min())

    def model(g: np.ndarray, y_inf: float, dy: float, gamma_r: float) -> np.ndarray:
        return y_inf + dy * np.exp(-(g - start) / gamma_r)

    p0 = (v[-1], v[0] - v[-1], max(0.3 * span, 1e-3))
    try:
        popt, pcov = curve_fit(model, x, v, p0=p0, maxfev=20000)
        se = np.sqrt(np.diag(pcov))
    except RuntimeError:  # no convergence: a flat or noisy series
        popt, se = np.array([float(v.mean()), 0.0, np.inf]), np.full(3, np.nan)
    ok = bool(np.isfinite(se).all() and 0.0 < popt[2] < span and se[2] < 0.5 * popt[2])
    with np.errstate(over="ignore", invalid="ignore"):
        rms = float(np.sqrt(np.mean((model(x, *popt) - v) ** 2))) if np.isfinite(popt[2]) else float(v.std())
    return RelaxationFit(
        y_inf=float(popt[0]),
        dy=float(popt[1]),
        gamma_r=float(popt[2]),
        y_inf_se=float(se[0]),
        gamma_r_se=float(se[2]),
        start=float(start),
        span=span,
        rms=rms,
        resolved=ok,
    )

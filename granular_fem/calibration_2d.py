"""The 2-D calibration: the thesis's 2-D law fitted to the project's 2-D DEM data (docs/calibration.md).

Mesh-free (numpy, scipy). The data, ``data/dem_yade_clumps2d.csv`` (docs/dem.md, "2-D
data"), are steady simple-shear states of a monolayer of rods (r_g = 0.2, 0.5) and of
polydisperse disks (r_g = 0) at several inertial numbers, frictionless and with
interparticle friction μ_p = 0.5, in :func:`granular_fem.calibration.load_dem_csv`'s
schema with dim = 2 (no T33, A in the plane).

The calibration follows the 3-D one (thesis section 2.3, the calibration scene):

1. μ(I) = μ_s + μ_1 I^α (α = 0.4 fixed, Nagy et al. 2017) from the disks' T12/|T22|,
   weighted by their standard errors (:func:`granular_fem.calibration.fit_mu_of_I`);
2. per shape ratio, φ, η, ν of the 2-D law by the thesis's cost (2.34) without the T33
   term, weighted by the standard errors (:func:`granular_fem.calibration.fit_parameters`),
   at the steady fabric of Nadler's λ(r_g), ψ(r_g) (the fabric the channel computes) or at
   the DEM's measured fabric, constrained to the exact 2-D dissipation region
   1 + η ≥ |ν|/√2 (:func:`granular_fem.stress.dissipation_region`), the unconstrained fit
   and the thesis's form ν = η (eq. 3.11) kept beside it.

In 2-D the η-term is η N for every fabric and flow (N A + A N = (N:A) 1 + N for a
traceless N and tr A = 1), so the law depends on (φ, η, ν) only through the products
φ(1 + η) and φν (:func:`products`): the data fix those two, a free ν leaves a line of
equal cost, and every point of that line is the same law. The calibrated parameter
set is the point with η = 0 (:func:`canonical`): φ = φ(1 + η), ν = φν/φ(1 + η). The
dissipation region is invariant along the line (φ > 0). The thesis's ν = η is the
point φ = φ(1 + η) - φν of the line, which exists only when φν < φ(1 + η).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .calibration import (
    DATA_DIR,
    TRULSSON_2018,
    DemState,
    FitResult,
    MuIFit,
    fit_parameters,
    load_dem_csv,
    model_stress,
    reference_friction,
)
from .friction import PowerLawFriction
from .stress import StressLaw

__all__ = [
    "DEM_2D_CSV",
    "DEM_2D_STATS_CSV",
    "ALPHA",
    "Calibration2D",
    "load_dem_2d",
    "fit_friction_2d",
    "calibrate_2d",
    "products",
    "canonical",
    "trulsson_comparison",
]

DEM_2D_CSV = DATA_DIR / "dem_yade_clumps2d.csv"
"""The project's 2-D DEM states (Yade, benchmarks/dem/shear_cell_2d.py), calibration schema, dim = 2."""
DEM_2D_STATS_CSV = DATA_DIR / "dem_yade_clumps2d_stats.csv"
"""Every quantity of those states with standard errors, trends and stationarity flags (not the schema)."""
ALPHA = 0.4
"""The exponent of μ(I) = μ_s + μ_1 I^α (Nagy et al. 2017, as the 3-D calibration)."""


def load_dem_2d(path: str | Path = DEM_2D_CSV, mu_p: float | None = None) -> list[DemState]:
    """The 2-D states of a DEM file, those of interparticle friction ``mu_p`` if given."""
    states = [s for s in load_dem_csv(path) if s.dim == 2]
    if mu_p is not None:
        states = [s for s in states if s.mu_p is not None and math.isclose(s.mu_p, mu_p)]
    if not states:
        raise ValueError(f"load_dem_2d: no 2-D states with mu_p = {mu_p} in {path}")
    return states


def fit_friction_2d(states: list[DemState], alpha: float = ALPHA) -> tuple[PowerLawFriction, MuIFit]:
    """μ(I) = μ_s + μ_1 I^α of the disks (r_g = 0): the isotropic reference of the 2-D law.

    Weighted by the standard errors of T12 (= μ at T22 = -1) where every disk state has one.

    Raises:
        ValueError: fewer than two disk states with distinct I.
    """
    return reference_friction(states, alpha)


@dataclass(frozen=True)
class Calibration2D:
    """The 2-D calibration of one interparticle friction (:func:`calibrate_2d`).

    Attributes:
        mu_p: the interparticle friction of the data.
        friction: μ(I) of the disks.
        mu_fit: its fit (parameters, covariance, χ²).
        fits: {r_g: the admissible fit of φ, η, ν} (a point of the line of equal cost).
        unconstrained: {r_g: the same fit without the dissipation constraint}.
        thesis_form: {r_g: the admissible fit of φ, η with ν = η (thesis eq. 3.11)}.
        measured_fabric: whether the DEM's fabric was used (else Nadler's steady fabric).
    """

    mu_p: float
    friction: PowerLawFriction
    mu_fit: MuIFit
    fits: dict[float, FitResult]
    unconstrained: dict[float, FitResult]
    thesis_form: dict[float, FitResult]
    measured_fabric: bool

    def parameters(self) -> dict[float, tuple[float, float, float]]:
        """{r_g: (φ, 0, ν)}: the canonical point of each admissible fit, library normalisation."""
        return {r_g: canonical(f) for r_g, f in self.fits.items()}

    def thesis_parameters(self) -> dict[float, tuple[float, float, float]]:
        """{r_g: (φ, η, η)}: the thesis's form ν = η of the fits whose line of equal cost contains it.

        That point is the same law as :meth:`parameters` (φ = φ(1 + η) - φν > 0); shapes whose
        fit has φν ≥ φ(1 + η) have none and are left out.
        """
        out = {}
        for r_g, fit in self.fits.items():
            th = self.thesis_form[r_g]
            if math.isclose(th.cost, fit.cost, rel_tol=1e-6, abs_tol=1e-12) and not th.at_bound:
                out[r_g] = (th.phi, th.eta, th.nu)
        return out

    def law(self, r_g: float) -> StressLaw:
        """The calibrated 2-D law of shape r_g (canonical parameters, the disks' μ(I))."""
        phi, eta, nu = canonical(self.fits[r_g])
        return StressLaw(self.friction, phi=phi, eta=eta, nu=nu, dim=2)


def calibrate_2d(
    states: list[DemState], mu_p: float, measured_fabric: bool = False, alpha: float = ALPHA
) -> Calibration2D:
    """Fit μ(I) to the disks and φ, η, ν per rod shape, for the states of friction ``mu_p``.

    Args:
        states: 2-D DEM states (e.g. :func:`load_dem_2d`); those of other frictions are ignored.
        mu_p: the interparticle friction to calibrate.
        measured_fabric: fit at the DEM's fabric instead of Nadler's steady fabric.
        alpha: the exponent of μ(I).
    """
    rows = [s for s in states if s.dim == 2 and s.mu_p is not None and math.isclose(s.mu_p, mu_p)]
    friction, mu_fit = fit_friction_2d(rows, alpha)
    template = StressLaw.thesis_2d(friction, 1.0, 0.0)
    fits, free, thesis = {}, {}, {}
    for r_g in sorted({float(s.r_g) for s in rows if s.r_g > 0.0}):
        group = [s if measured_fabric else replace(s, A=None) for s in rows if float(s.r_g) == r_g]
        fits[r_g] = fit_parameters(group, template, fit_nu=True, admissible=True)
        free[r_g] = fit_parameters(group, template, fit_nu=True)
        thesis[r_g] = fit_parameters(group, template, admissible=True)
    return Calibration2D(mu_p, friction, mu_fit, fits, free, thesis, measured_fabric)


def products(fit: FitResult) -> tuple[float, float, np.ndarray]:
    """The identifiable products (φ(1 + η), φν) of a 2-D fit and their covariance (module docstring).

    The covariance is the fit's, propagated linearly; the fit's own covariance of (φ, η, ν)
    is singular along the line of equal cost, which the products do not see.
    """
    if fit.covariance is None:
        raise ValueError("products: the fit has no covariance")
    g = np.array([[1.0 + fit.eta, fit.phi, 0.0], [fit.nu, 0.0, fit.phi]])
    C = np.asarray(fit.covariance)
    if C.shape != (3, 3):
        raise ValueError("products: the fit has no free ν (fit_nu=False); its parameters are φ, η")
    return fit.phi * (1.0 + fit.eta), fit.phi * fit.nu, g @ C @ g.T


def canonical(fit: FitResult) -> tuple[float, float, float]:
    """The point η = 0 of a 2-D fit's line of equal cost: (φ(1 + η), 0, φν/φ(1 + η))."""
    p1, p2, _ = products(fit)
    return p1, 0.0, p2 / p1


def trulsson_comparison(
    law: StressLaw, path: str | Path = TRULSSON_2018, I: float | None = None
) -> dict[str, float]:
    """The law's stress in simple shear (Nadler's steady fabric) at Trulsson's DEM state.

    Trulsson 2018 (thesis Table 3.1): 2-D ellipses of aspect ratio 3 (r_g = 0.5), μ_p = 0.4,
    quasi-static, T11/|T22| = -1.14, T12/|T22| = -0.49 (the thesis shears with ∂v1/∂x2 < 0).

    Args:
        law: the 2-D law.
        path: the state's file.
        I: the inertial number at which the law's μ(I) is taken; None: the quasi-static
            μ(0) = μ_s, as the state (which gives no I).

    Returns:
        {"T11", "T12"} of the model (normalised by its |T22|) and of the data ("T11_dem", "T12_dem").
    """
    (state,) = [s for s in load_dem_csv(path) if s.dim == 2]
    T = np.asarray(model_stress(law, replace(state, I=I)))
    return {"T11": float(T[0, 0]), "T12": float(T[0, 1]), "T11_dem": state.T11, "T12_dem": state.T12}

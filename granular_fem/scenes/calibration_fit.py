"""The fit step of the calibration scene: φ(r_g), η(r_g) of the thesis's 3-D law from the DEM states.

For every shape ratio r_g of a 3-D DEM data set (steady simple shear, stresses
normalised by |T22|; schema in :mod:`granular_fem.calibration`), the core's
:func:`~granular_fem.calibration.fit_by_shape` fits φ, η of the thesis's 3-D
law (2.29, ν = 0) with the cost (2.34) (α = 3, β = κ = 1, steady Nadler fabric
of simple shear, μ evaluated at each state's I), by default inside the exact
dissipation bound η ≥ -3/4 (:func:`~granular_fem.stress.dissipation_region`,
docs/calibration.md), with the unconstrained fit kept beside it. μ(I) is given,
or μ_s + μ_1 I^α fitted to the spheres' T12: with φ(0) = 1 the spheres define
μ(I), as in the thesis, and φ, η describe what shape adds.

For spheres (r_g = 0) the steady fabric is isotropic (λ = 0), where
N A + A N - (2/3)(N:A) 1 = (2/3) N, so only φ(1 + 2η/3) is identifiable; it is
reported as φ with η = 0 (the same stress in every flow).

**The law the FE box runs** (``CalibrationBox.law``): by default (``"aic"``) the
law of least total AIC among the admissible laws well-posed at every calibration
state (:func:`~granular_fem.calibration.n1_laws.compare_n1_laws` and
:func:`~granular_fem.calibration.n1_laws.default_law`, docs/calibration.md
section 7): with the project's Yade data the potential law
(:mod:`granular_fem.n1_stress`) for μ_p = 0, the thesis law for μ_p = 0.5.
The thesis-law fit is kept beside it (:attr:`ShapeFit.law`, :attr:`ShapeFit.fit`).
Spheres always run the isotropic law (ν has no effect at their isotropic fabric).

No dolfinx here: the fit runs in milliseconds without a mesh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..calibration import (
    DATA_DIR,
    DemState,
    FitResult,
    fit_by_shape,
    load_dem_csv,
    model_stress,
    reference_friction,
)
from ..calibration.n1_laws import (
    LawName,
    N1Fit,
    Variant,
    build_law,
    compare_n1_laws,
    default_law,
    fit_n1_law,
    law_totals,
)
from ..friction import FrictionLaw, PowerLawFriction
from ..n1_stress import AnyStressLaw
from ..shape import GrainShape
from ..stress import StressLaw, is_dissipative

if TYPE_CHECKING:
    from .calibration_box import CalibrationBox

__all__ = [
    "REAL_DEM",
    "SYNTHETIC_DEM",
    "ShapeFit",
    "default_data_file",
    "data_source",
    "load_states",
    "fit_friction",
    "calibrate",
    "fit_summary",
    "inertial_number",
    "box_law_choice",
    "box_law_summary",
]

REAL_DEM = DATA_DIR / "dem_yade_clumps3d.csv"
"""The project's own 3-D DEM data (Yade, benchmarks/dem), used by default once it exists."""

SYNTHETIC_DEM = DATA_DIR / "synthetic_3d_calibration.csv"
"""The SYNTHETIC stand-in (benchmarks/make_synthetic_dem.py, parameters in its header)."""


def default_data_file() -> Path:
    """The real DEM file if it exists, else the synthetic one."""
    return REAL_DEM if REAL_DEM.exists() else SYNTHETIC_DEM


def data_source(path: str | Path) -> dict[str, str]:
    """What a data file is: ``{"file", "kind" ("SYNTHETIC" or "DEM"), "description"}`` from its header."""
    path = Path(path)
    comments = []
    with path.open() as fh:
        for line in fh:
            if line.lstrip().startswith("#"):
                comments.append(line.strip().lstrip("#").strip())
            elif line.strip():
                break
    kind = "SYNTHETIC" if any("SYNTHETIC" in c for c in comments) else "DEM"
    return {"file": str(path), "kind": kind, "description": comments[0] if comments else ""}


def _sphere_product(fit: FitResult) -> float:
    """φ(1 + 2η/3), the one combination of a sphere fit that the data determine."""
    return fit.phi * (1.0 + 2.0 * fit.eta / 3.0)


@dataclass
class ShapeFit:
    """The calibration of one shape ratio.

    Attributes:
        r_g: shape ratio.
        law: the calibrated law (for spheres: φ(1 + 2η/3) as φ, η = 0).
        fit: the core's :class:`~granular_fem.calibration.FitResult`.
        states: the DEM states of this r_g.
        model: (n, 3, 3) the law's 0-D stresses T/|T22| at those states.
        identifiable: False for spheres (only φ(1 + 2η/3) is).
        unconstrained: the fit without the dissipation constraint (the same as
            ``fit`` when ``constraint="none"``).
        variant: the (law, constraint) the FE box runs (:func:`box_law_choice`).
        n1_fit: that law's fit when it is an N1 law (:class:`~granular_fem.calibration.n1_laws.N1Fit`),
            else None (the box runs :attr:`law`).
        n1_law: the law built from ``n1_fit`` (with the scene's d_g), else None.
    """

    r_g: float
    law: StressLaw
    fit: FitResult
    states: list[DemState]
    model: np.ndarray
    identifiable: bool = True
    unconstrained: FitResult | None = None
    variant: Variant = ("thesis", "admissible")
    n1_fit: N1Fit | None = None
    n1_law: AnyStressLaw | None = None

    @property
    def box_law(self) -> AnyStressLaw:
        """The law the FE box runs: the N1 law chosen, else the thesis law :attr:`law`."""
        return self.law if self.n1_law is None else self.n1_law

    @property
    def box_admissible(self) -> bool:
        """T:D ≥ 0 for every fabric and flow for the box's law (an N1 fit is admissible by construction)."""
        return self.dissipative if self.n1_fit is None else self.n1_fit.admissible

    @property
    def dissipative(self) -> bool:
        """φ ≥ 0 and (η, ν) in the exact dissipation region of the 3-D law (η ≥ -3/4 for ν = 0)."""
        return bool(self.law.phi >= 0.0 and is_dissipative(self.law.eta, self.law.nu, 3, self.law.nu_weight))

    @property
    def stderr(self) -> tuple[float, float]:
        """Standard errors of the reported (φ, η), from the fit's covariance (see FitResult).

        For spheres, of φ(1 + 2η/3) (reported as φ) and 0 for η: the gradient of the
        product lies in the identifiable direction, so the pseudo-inverse covariance
        gives its variance correctly.
        """
        C = self.fit.covariance
        if C is None:
            return float("nan"), float("nan")
        if self.identifiable:
            se = self.fit.stderr
            return float(se[0]), float(se[1])
        g = np.array([1.0 + 2.0 * self.fit.eta / 3.0, 2.0 * self.fit.phi / 3.0])
        return float(np.sqrt(max(g @ C[:2, :2] @ g, 0.0))), 0.0


def fit_summary(fit: FitResult | None, identifiable: bool) -> dict | None:
    """JSON-ready (φ, η, their standard errors, cost, χ², dissipative) of a fit, spheres as φ(1 + 2η/3)."""
    if fit is None:
        return None
    phi, eta = fit.phi, fit.eta
    if not identifiable:
        phi, eta = _sphere_product(fit), 0.0
    se = fit.stderr
    return {
        "phi": phi,
        "eta": eta,
        "phi_se": float(se[0]) if identifiable else float("nan"),
        "eta_se": float(se[1]) if identifiable else 0.0,
        "cost": fit.cost,
        "objective": fit.objective,
        "reduced_chi2": fit.reduced_chi2,
        "dissipative": bool(phi >= 0.0 and is_dissipative(eta, fit.nu, 3, fit.nu_weight)),
    }


def box_law_summary(s: ShapeFit) -> dict[str, Any]:
    """The law the FE box ran for this shape: its name, parameters and, for an N1 law, its fit's criteria."""
    f = s.n1_fit
    if f is None:
        return {"name": "thesis", "constraint": s.variant[1], "phi": s.law.phi, "eta": s.law.eta, "nu": 0.0}
    return {
        "name": f.name,
        "constraint": s.variant[1],
        "phi": f.phi,
        "eta": f.eta,
        "nu": f.nu,
        "cost": f.cost,
        "objective": f.objective,
        "aic": f.aic,
        "bic": f.bic,
        "n1_within_2se": f.n1_within,
        "admissible": f.admissible,
        "well_posed_states": f.well_posed_states,
        "model": [
            {"I": st.I, "T11": T[0, 0], "T12": T[0, 1], "T33": T[2, 2]}
            for st, T in zip(s.states, f.model, strict=True)
        ],
    }


def load_states(config: CalibrationBox) -> list[DemState]:
    """The 3-D states the scene fits: the mu_p filter applied, the fabric dropped unless measured is used."""
    states = [s for s in load_dem_csv(config.data_file) if s.dim == 3]
    if config.mu_p is not None:
        states = [s for s in states if s.mu_p is None or math.isclose(s.mu_p, config.mu_p)]
    if not states:
        raise ValueError(f"load_states: no 3-D states with mu_p = {config.mu_p} in {config.data_file}")
    if not config.use_measured_fabric:
        states = [replace(s, A=None) for s in states]
    return states


def fit_friction(states: list[DemState], alpha: float = 0.4) -> PowerLawFriction:
    """μ_s, μ_1 of μ(I) = μ_s + μ_1 I^α at fixed α, fitted to the spheres' T12 (= μ at T22 = -1).

    Linear least squares (:func:`~granular_fem.calibration.fit_mu_of_I`), weighted by
    the standard errors of T12 where every sphere state gives one; negative
    coefficients are clipped to 0 (the law needs μ_s, μ_1 >= 0).

    Raises:
        ValueError: fewer than two sphere states with distinct I.
    """
    spheres = [s for s in states if s.r_g == 0.0 and s.I is not None]
    I = np.array([s.I for s in spheres])
    if len(set(I.tolist())) < 2:
        raise ValueError(
            "fit_friction: μ(I) needs sphere (r_g = 0) states at two or more inertial numbers; "
            "give CalibrationBox(friction=...) instead"
        )
    return reference_friction(states, alpha)[0]


def calibrate(
    config: CalibrationBox, states: list[DemState] | None = None
) -> tuple[FrictionLaw, bool, dict[float, ShapeFit]]:
    """Fit φ(r_g), η(r_g): (friction, whether it was fitted, {r_g: ShapeFit})."""
    states = load_states(config) if states is None else states
    friction, fitted = config.friction, False
    if friction is None:
        friction, fitted = fit_friction(states, config.alpha), True
    template = StressLaw.thesis_3d(friction, 1.0, 0.0, d_g=config.d_g)
    free = fit_by_shape(states, template, weights=config.weights)
    fits = (
        fit_by_shape(states, template, weights=config.weights, admissible=True)
        if config.constraint == "admissible"
        else free
    )
    variant, n1_fits = box_law_choice(config, states, friction)
    shapes = {}
    for r_g, fit in fits.items():
        rows = [s for s in states if float(s.r_g) == r_g]
        law, identifiable = fit.law, not GrainShape(r_g).is_sphere
        if not identifiable:
            law = replace(law, phi=_sphere_product(fit), eta=0.0, allow_non_dissipative=False)
        model = np.array([model_stress(law, s) for s in rows])
        shapes[r_g] = ShapeFit(r_g, law, fit, rows, model, identifiable, unconstrained=free[r_g])
        f = n1_fits.get(r_g)
        if identifiable and f is not None:
            shapes[r_g].variant, shapes[r_g].n1_fit = variant, f
            shapes[r_g].n1_law = build_law(
                variant[0],
                friction,
                f.phi,
                f.eta,
                f.nu,
                d_g=config.d_g,
                allow_non_dissipative=not f.admissible,
            )
    return friction, fitted, shapes


def box_law_choice(
    config: CalibrationBox, states: list[DemState], friction: FrictionLaw
) -> tuple[Variant, dict[float, N1Fit]]:
    """The law the FE box runs (``config.law``) and, for an N1 law, its fit per elongated shape.

    ``"aic"``: the :func:`~granular_fem.calibration.n1_laws.default_law` of
    :func:`~granular_fem.calibration.n1_laws.compare_n1_laws` (the reachable-fabric
    checks, which the choice does not use, are skipped); a law's name: its
    admissible fit; ``"thesis"``: the thesis law (no N1 fit).
    """
    if config.law == "thesis":
        return ("thesis", "admissible"), {}
    elongated = [s for s in states if s.r_g > 0.0]
    if not elongated:
        return ("thesis", "admissible"), {}
    if config.law == "aic":
        results = compare_n1_laws(elongated, friction, weights=config.weights, check_reachable=False)
        variant = default_law(law_totals(results))
        if variant[0] == "thesis":
            return variant, {}
        return variant, {r: f for r, f in results[variant].items() if f is not None}
    name: LawName = config.law
    groups: dict[float, list[DemState]] = {}
    for s in elongated:
        groups.setdefault(float(s.r_g), []).append(s)
    fits = {
        r: fit_n1_law(rows, friction, name, weights=config.weights, check_reachable=False)
        for r, rows in sorted(groups.items())
    }
    return (name, "admissible"), fits


def inertial_number(state: DemState) -> float:
    """The state's I; the FE box and the charts need one."""
    if state.I is None:
        raise ValueError(
            f"CalibrationBox: the state at r_g = {state.r_g} has no inertial number; the box needs I > 0"
        )
    return state.I

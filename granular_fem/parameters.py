"""The thesis's material constants and the stated stand-ins used where the thesis gives none.

Mesh-free. Every scene, reference and benchmark that uses the thesis's values
takes them from here, so that a refit changes one line.

* Thesis Table 3.2, its only 2-D fit (r_g = 0.5): φ_thesis = 4.01 and
  η = ν = -0.26 (thesis eq. 3.11 sets ν = η); the library's φ is
  φ_thesis/sqrt(2) (:func:`granular_fem.stress.phi_from_thesis`, ``MODEL.md`` 3).
* Chapter 3's constant friction μ_s = 0.4 (thesis eq. 3.16).
* The stand-in between spheres and r_g = 0.5 (:func:`channel_parameters`):
  the thesis runs r_g = 0.2 but prints no parameters for it.
* λ, ψ and the rate factor k of the fabric equation fitted to the project's
  3-D DEM (:data:`DEM_FABRIC_FITS`, :func:`dem_fabric_fit`).
* The 2-D calibration to the project's own 2-D DEM data (:data:`CALIBRATED_2D`,
  :data:`CALIBRATED_2D_FRICTIONLESS`, :data:`CALIBRATED_2D_FRICTION`): φ, η, ν of the
  2-D law for r_g = 0.2 and 0.5, and μ(I) of the disks, per interparticle friction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .stress import phi_from_thesis

__all__ = [
    "THESIS_PHI",
    "THESIS_ETA",
    "THESIS_MU_S",
    "THESIS_R_G",
    "THESIS_PHI_LIBRARY",
    "channel_parameters",
    "FittedFabric",
    "DEM_FABRIC_FITS",
    "dem_fabric_fit",
    "CALIBRATED_2D",
    "CALIBRATED_2D_FRICTIONLESS",
    "CALIBRATED_2D_FRICTION",
]

THESIS_PHI = 4.01
"""φ of the thesis's 2-D fit (Table 3.2), thesis units; the library's φ is THESIS_PHI/sqrt(2)."""
THESIS_ETA = -0.26
"""η (= ν, thesis eq. 3.11) of the thesis's 2-D fit (Table 3.2)."""
THESIS_MU_S = 0.4
"""μ_s of chapter 3 (thesis eq. 3.16)."""
THESIS_R_G = 0.5
"""The shape ratio of the Table 3.2 fit."""
THESIS_PHI_LIBRARY = phi_from_thesis(THESIS_PHI)
"""φ of Table 3.2 in the library's normalisation, 4.01/sqrt(2) = 2.836."""


def channel_parameters(r_g: float) -> tuple[float, float]:
    """(φ, η) of the channel's 2-D law for shape ratio 0 <= r_g <= 0.5, library normalisation.

    r_g = 0: spheres (φ = 1, η = 0); r_g = 0.5: the thesis's Table 3.2
    (φ = 4.01/sqrt(2), η = -0.26), its only 2-D fit. In between (the thesis
    runs r_g = 0.2 but prints no parameters, and no 2-D DEM data exist for it)
    a stated stand-in: φ and η linear in r_g between those two,
    φ(0.2) = 1.734, η(0.2) = -0.104. Not a calibration.
    """
    if not 0.0 <= r_g <= THESIS_R_G:
        raise ValueError(
            f"channel_parameters: r_g = {r_g!r}; the stand-in covers 0 <= r_g <= 0.5, "
            "pass phi and eta otherwise"
        )
    s = r_g / THESIS_R_G
    return 1.0 + s * (THESIS_PHI_LIBRARY - 1.0), s * THESIS_ETA


@dataclass(frozen=True)
class FittedFabric:
    """λ, ψ, k of ``dA/dt = k RHS_Nadler(A, L; λ, ψ)`` fitted to DEM fabrics of one shape and friction.

    Attributes:
        r_g: shape ratio of the grains.
        lam, psi, k: the fitted parameters (k = 1 where the rate factor did not pay by AIC).
        lam_se, psi_se, k_se: standard errors from the DEM errors, times sqrt(χ²/dof) where
            that exceeds 1 (the misfit counted as noise); λ's is not meaningful at |λ| = 1.
        chi2_dof: χ²/dof of the fit.
    """

    r_g: float
    lam: float
    psi: float
    k: float
    lam_se: float
    psi_se: float
    k_se: float
    chi2_dof: float


DEM_FABRIC_FITS: dict[tuple[float, float], FittedFabric] = {
    # (mu_p, Q): r_g, lam, psi, k, lam_se, psi_se, k_se, chi2/dof
    (0.0, 1.5): FittedFabric(0.2, 1.0000, 1.5605, 1.2920, 0.0367, 0.0718, 0.2208, 5.4),
    (0.0, 2.0): FittedFabric(1 / 3, 0.9799, 0.5457, 1.0601, 0.0117, 0.0123, 0.0447, 12.2),
    (0.0, 3.0): FittedFabric(0.5, 0.9414, 0.1330, 0.8455, 0.0071, 0.0060, 0.0202, 33.8),
    (0.0, 4.0): FittedFabric(0.6, 0.9591, 0.0421, 0.8372, 0.0053, 0.0034, 0.0194, 14.1),
    (0.0, 5.0): FittedFabric(2 / 3, 0.9612, 0.0242, 0.6949, 0.0020, 0.0014, 0.0145, 18.9),
    (0.5, 1.5): FittedFabric(0.2, 0.5744, 0.9704, 1.3772, 0.0094, 0.0263, 0.0974, 0.9),
    (0.5, 2.0): FittedFabric(1 / 3, 0.6917, 0.5288, 0.7884, 0.0086, 0.0150, 0.0239, 17.4),
    (0.5, 3.0): FittedFabric(0.5, 0.7664, 0.2037, 0.6818, 0.0076, 0.0096, 0.0214, 24.3),
    (0.5, 4.0): FittedFabric(0.6, 0.8495, 0.2295, 0.8787, 0.0062, 0.0087, 0.0281, 17.4),
    (0.5, 5.0): FittedFabric(2 / 3, 0.8853, 0.0698, 0.7106, 0.0027, 0.0056, 0.0206, 12.4),
}
"""λ, ψ, k of the fabric equation fitted to the project's Yade DEM, by (μ_p, aspect ratio Q).

Provenance: ``granular_fem/data/dem_yade_clumps3d.csv`` (the steady fabrics of
every inertial number of a shape, with their block standard errors) and
``dem_yade_clumps3d_transients.csv`` (A11, A12, A22 along the I* = 0.1 stay from
the isotropic start, the bins before its steady window; σ per bin from the
window's scatter), fitted together by
:func:`granular_fem.calibration.transient_fit.fit_transient_parameters`
(:func:`~granular_fem.calibration.transient_fit.load_dem_transients`); k is kept
where it lowers AIC, which it does for every entry. ``docs/calibration.md``
section 8 (``benchmarks/dem/calibration_report.py``) gives the fit's statistics;
``tests/test_transient_fit.py`` refits these entries from the data.
"""


def dem_fabric_fit(r_g: float, friction: float = 0.0) -> FittedFabric:
    """The :data:`DEM_FABRIC_FITS` entry of shape ratio r_g (to 1e-6) and interparticle friction μ_p.

    Raises:
        ValueError: no fit for that shape and friction (the fitted ones are listed).
    """
    for (mu_p, _), fit in DEM_FABRIC_FITS.items():
        if math.isclose(mu_p, friction, abs_tol=1e-9) and math.isclose(fit.r_g, r_g, abs_tol=1e-6):
            return fit
    have = sorted({(mu_p, round(f.r_g, 3)) for (mu_p, _), f in DEM_FABRIC_FITS.items()})
    raise ValueError(f"dem_fabric_fit: no DEM fit for r_g = {r_g!r}, friction = {friction!r}; have {have}")


# The 2-D calibration: cal = granular_fem.calibration_2d.calibrate_2d(load_dem_2d(), mu_p), then
# cal.friction, cal.thesis_parameters() (mu_p = 0.5) and cal.parameters() (mu_p = 0), on
# data/dem_yade_clumps2d.csv (Yade 2023.02a, benchmarks/dem/shear_cell_2d.py, docs/dem.md "2-D data";
# the fit in docs/calibration.md "2-D calibration"); tests/test_dem_2d.py checks that the fit
# reproduces these numbers.
CALIBRATED_2D_FRICTION: dict[float, tuple[float, float, float]] = {
    0.0: (0.08084452910652988, 0.3942619476690024, 0.4),
    0.5: (0.202120287227593, 0.4717324043420453, 0.4),
}
"""(μ_s, μ_1, α) of μ(I) = μ_s + μ_1 I^α of the 2-D DEM disks (polydisperse ±20 %), per μ_p.

Weighted least squares on T12/|T22| at I* = 0.1, 0.03, 0.01, α = 0.4 fixed
(:func:`granular_fem.calibration_2d.fit_friction_2d`). The φ, ν below are relative to it.
"""
CALIBRATED_2D: dict[float, tuple[float, float, float]] = {
    0.2: (1.2055964383135562, 0.002659512482823322, 0.002659512482823322),
    0.5: (1.0588619307121605, 0.43730098687872926, 0.43730098687872926),
}
"""(φ, η, ν = η) of the thesis's 2-D law per r_g, library units, fitted to the 2-D DEM rods with μ_p = 0.5.

The cost (2.34) without T33, weighted by the DEM standard errors, at Nadler's steady fabric,
inside the exact 2-D dissipation region 1 + η ≥ |ν|/√2. In 2-D the law depends on φ(1 + η)
and φν only; for both shapes that line holds the thesis's form ν = η (eq. 3.11), which is
stored here (:meth:`granular_fem.calibration_2d.Calibration2D.thesis_parameters`), so
``StressLaw.thesis_2d(friction, φ, η)`` (and ``ShearChannel(phi=φ, eta=η)``) is the
calibrated law; its μ(I) is :data:`CALIBRATED_2D_FRICTION` [0.5] (the thesis's channel
uses a constant μ_s instead).
"""
CALIBRATED_2D_FRICTIONLESS: dict[float, tuple[float, float, float]] = {
    0.2: (1.026759836141842, 0.0, 1.1953694466534082),
    0.5: (0.6128260413312648, 0.0, 1.4142135623730951),
}
"""(φ, η, ν) of the 2-D law per r_g fitted as :data:`CALIBRATED_2D` to the frictionless rods (μ_p = 0).

Their normal-stress difference is larger than the shear term (φν > φ(1 + η)), so the line
of equal cost has no point ν = η: stored is its point η = 0
(:func:`granular_fem.calibration_2d.canonical`); build the law as
``StressLaw(friction, phi=φ, eta=η, nu=ν, dim=2)`` with :data:`CALIBRATED_2D_FRICTION` [0].
For r_g = 0.5 ν sits on the dissipation bound |ν| = √2 (1 + η).
"""

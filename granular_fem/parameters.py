"""The thesis's material constants and the stated stand-ins used where the thesis gives none.

Mesh-free. Every scene, reference and benchmark that uses the thesis's values
takes them from here, so that a refit changes one line.

* Thesis Table 3.2, its only 2-D fit (r_g = 0.5): φ_thesis = 4.01 and
  η = ν = -0.26 (thesis eq. 3.11 sets ν = η); the library's φ is
  φ_thesis/sqrt(2) (:func:`granular_fem.stress.phi_from_thesis`, ``MODEL.md`` 3).
* Chapter 3's constant friction μ_s = 0.4 (thesis eq. 3.16).
* The stand-in between spheres and r_g = 0.5 (:func:`channel_parameters`):
  the thesis runs r_g = 0.2 but prints no parameters for it.
* The 2-D calibration to the project's own 2-D DEM data (:data:`CALIBRATED_2D`,
  :data:`CALIBRATED_2D_FRICTIONLESS`, :data:`CALIBRATED_2D_FRICTION`): φ, η, ν of the
  2-D law for r_g = 0.2 and 0.5, and μ(I) of the disks, per interparticle friction.
"""

from __future__ import annotations

from .stress import phi_from_thesis

__all__ = [
    "THESIS_PHI",
    "THESIS_ETA",
    "THESIS_MU_S",
    "THESIS_R_G",
    "THESIS_PHI_LIBRARY",
    "channel_parameters",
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

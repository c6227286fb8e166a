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

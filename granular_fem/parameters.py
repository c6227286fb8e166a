"""The thesis's material constants and the stated stand-ins used where the thesis gives none.

Mesh-free. Every scene, reference and benchmark that uses the thesis's values
takes them from here, so that a refit changes one line.

* Thesis Table 3.2, its only 2-D fit (r_g = 0.5): φ_thesis = 4.01 and
  η = ν = -0.26 (thesis eq. 3.11 sets ν = η); the library's φ is
  φ_thesis/sqrt(2) (:func:`granular_fem.stress.phi_from_thesis`, ``MODEL.md`` 3).
* Chapter 3's constant friction μ_s = 0.4 (thesis eq. 3.16).
* The stand-in between spheres and r_g = 0.5 (:func:`channel_parameters`):
  the thesis runs r_g = 0.2 but prints no parameters for it.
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

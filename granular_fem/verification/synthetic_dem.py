"""A SYNTHETIC 3-D DEM data set for the steady calibration scene, made from stated parameters.

Tests and benchmarks need 3-D steady simple-shear states whose parameters are
known, in the schema of the project's Yade data (granular_fem/calibration/dem.py,
read by the calibration scene granular_fem/scenes/calibration_box.py). This
module makes them from the library's own 3-D law (thesis 2.29, ν = 0), so a fit
must give back the parameters below within the noise:

* shapes r_g ∈ {0, 0.1, 0.2, 0.33, 0.5, 0.6}, inertial numbers I ∈ {0.001, 0.01, 0.05};
* μ(I) = μ_s + μ_1 I^α with μ_s = 0.1 (frictionless spheres, Peyneau & Roux 2008),
  μ_1 = 0.6, α = 0.4 (Nagy et al. 2017's exponent);
* φ(r_g) = 1 + 2 r_g² (increasing: interlocking) and η(r_g) = -0.45 tanh(3 r_g)
  (decreasing, ≥ -1/2: alignment), the trends the thesis expects (its section 2.2);
* the steady fabric of Nadler's equation with λ(r_g), ψ(r_g) (MODEL.md section 4);
* T11: the law gives N1 = T11 - T22 = 0 in 3-D (MODEL.md section 7); the data carry
  an illustrative N1/P = 0.1 (r_g/0.43) exp(1 - r_g/0.43) (peak 0.1 at r_g = 0.43,
  where Nagy et al. report the peak of the normal-stress difference in words), so that
  the scene shows the structural T11 deficit;
* Gaussian noise of standard deviation σ = 0.004 (in units of |T22|) added to T11,
  T12 and T33 independently, from numpy's default_rng with seed 20240611; T22 = -1.

Every number above is written into the CSV header, which starts with "SYNTHETIC".
Mesh-free; ``benchmarks/make_synthetic_dem.py`` writes the file (``--check``: fails if it is stale).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass

import numpy as np

from ..calibration import DATA_DIR, DemState, model_stress
from ..friction import PowerLawFriction
from ..stress import StressLaw

__all__ = [
    "OUT",
    "COLUMNS",
    "SyntheticParameters",
    "noiseless_states",
    "synthetic_states",
    "header",
    "csv_text",
]

OUT = DATA_DIR / "synthetic_3d_calibration.csv"
"""Where the package ships the file."""
COLUMNS = ("dim", "r_g", "aspect_ratio", "mu_p", "I", "T11", "T12", "T22", "T33")


@dataclass(frozen=True)
class SyntheticParameters:
    """The generating parameters (all stated in the CSV header)."""

    r_g: tuple[float, ...] = (0.0, 0.1, 0.2, 0.33, 0.5, 0.6)
    inertial_numbers: tuple[float, ...] = (0.001, 0.01, 0.05)
    mu_s: float = 0.1
    mu_1: float = 0.6
    alpha: float = 0.4
    phi_a: float = 2.0  # φ = 1 + phi_a r_g²
    eta_a: float = 0.45  # η = -eta_a tanh(eta_k r_g)
    eta_k: float = 3.0
    n1_peak: float = 0.1  # N1/P = n1_peak (r_g/n1_rg) exp(1 - r_g/n1_rg)
    n1_rg: float = 0.43
    sigma: float = 0.004
    seed: int = 20240611

    def phi(self, r_g: float) -> float:
        """φ(r_g) = 1 + phi_a r_g² (library convention, φ_thesis = sqrt(2) φ)."""
        return 1.0 + self.phi_a * r_g**2

    def eta(self, r_g: float) -> float:
        """η(r_g) = -eta_a tanh(eta_k r_g)."""
        return -self.eta_a * math.tanh(self.eta_k * r_g)

    def n1(self, r_g: float) -> float:
        """The illustrative N1/P = (T11 - T22)/|T22| the law cannot give."""
        x = r_g / self.n1_rg
        return self.n1_peak * x * math.exp(1.0 - x)

    @property
    def friction(self) -> PowerLawFriction:
        """μ(I) = μ_s + μ_1 I^α."""
        return PowerLawFriction(self.mu_s, self.mu_1, self.alpha)

    def law(self, r_g: float) -> StressLaw:
        """The generating 3-D law (thesis 2.29) of shape r_g."""
        return StressLaw.thesis_3d(self.friction, self.phi(r_g), self.eta(r_g))


def noiseless_states(params: SyntheticParameters = SyntheticParameters()) -> list[DemState]:
    """The law's own states (T11 with the illustrative N1, no noise), one per (r_g, I)."""
    states = []
    for r_g in params.r_g:
        for I in params.inertial_numbers:
            probe = DemState(dim=3, r_g=r_g, T11=-1.0, T12=1.0, T22=-1.0, T33=-1.0, I=I, mu_p=0.0)
            T = model_stress(params.law(r_g), probe)  # normalised: T22 = -1
            states.append(
                DemState(
                    dim=3,
                    r_g=r_g,
                    T11=T[1, 1] + params.n1(r_g),
                    T12=T[0, 1],
                    T22=-1.0,
                    T33=T[2, 2],
                    aspect_ratio=(1 + r_g) / (1 - r_g),
                    mu_p=0.0,
                    I=I,
                )
            )
    return states


def synthetic_states(params: SyntheticParameters = SyntheticParameters()) -> list[DemState]:
    """:func:`noiseless_states` with the stated Gaussian noise on T11, T12, T33."""
    rng = np.random.default_rng(params.seed)
    out = []
    for s in noiseless_states(params):
        e11, e12, e33 = params.sigma * rng.standard_normal(3)
        out.append(
            DemState(
                dim=3,
                r_g=s.r_g,
                T11=s.T11 + e11,
                T12=s.T12 + e12,
                T22=-1.0,
                T33=s.T33 + e33,
                aspect_ratio=s.aspect_ratio,
                mu_p=0.0,
                I=s.I,
            )
        )
    return out


def header(params: SyntheticParameters) -> list[str]:
    """The comment lines: what the file is and every generating parameter."""
    p = asdict(params)
    return [
        "# SYNTHETIC 3-D DEM data: NOT a DEM simulation. Made by benchmarks/make_synthetic_dem.py from the "
        "library's 3-D law (thesis 2.29, nu = 0) for the calibration scene until real DEM data land.",
        f"# mu(I) = mu_s + mu_1 I^alpha, mu_s = {p['mu_s']}, mu_1 = {p['mu_1']}, alpha = {p['alpha']}",
        f"# phi(r_g) = 1 + {p['phi_a']} r_g^2 (library convention, phi_thesis = sqrt(2) phi); "
        f"eta(r_g) = -{p['eta_a']} tanh({p['eta_k']} r_g); nu = 0",
        "# fabric: steady solution of Nadler's equation, lambda = (2/pi) atan(5.5 r_g), "
        "psi = 0.85 exp(-4 r_g^2), simple shear v = gdot x2 e1, gdot > 0",
        f"# T11 = T22 + N1/P with an illustrative N1/P = {p['n1_peak']} (r_g/{p['n1_rg']}) "
        f"exp(1 - r_g/{p['n1_rg']}) (the 3-D law itself gives N1 = 0)",
        f"# Gaussian noise sigma = {p['sigma']} (units of |T22|) on T11, T12, T33, numpy default_rng("
        f"seed={p['seed']}); T22 = -1 exactly",
        f"# r_g = {list(p['r_g'])}; I = {list(p['inertial_numbers'])}; mu_p = 0 (metadata: frictionless)",
    ]


def csv_text(params: SyntheticParameters = SyntheticParameters()) -> str:
    """The whole CSV file as text (header, column names, one row per state)."""
    buf = io.StringIO()
    buf.write("\n".join(header(params)) + "\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for s in synthetic_states(params):
        w.writerow(
            [3, f"{s.r_g:g}", f"{s.aspect_ratio:.6g}", "0", f"{s.I:g}"]
            + [f"{v:.6f}" for v in (s.T11, s.T12, s.T22, s.T33)]
        )
    return buf.getvalue()

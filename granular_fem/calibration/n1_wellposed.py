"""Well-posedness at fixed fabric of the laws with N1 (granular_fem.calibration.n1_laws), mesh-free, 3-D.

Two checks of a homogeneous state (L, A, p), the law with its real μ(I):

* **monotone**: the symmetric part of the fixed-fabric, fixed-p tangent ∂τ/∂D on
  traceless symmetric tensors is positive definite (:func:`tangent_modulus`);
  a law whose rate-independent part derives from a convex potential passes it
  where μ(I) rises with I;
* **Hadamard** stability at fixed fabric over all wave directions
  (:func:`granular_fem.wellposed.short_wave_stability`, which takes 3-D states).

:func:`reachable_fabrics` lists the fabrics Nadler's equation reaches: the
steady fabrics of simple shear, planar and uniaxial extension, uniaxial
compression and shear with stretching, and the simple-shear transients from the
isotropic fabric and after a reversal; :func:`count_well_posed` checks a law at
each of them under each of those flows.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..fabric import FabricError
from ..kinematics import regularised_norm, strain_rate
from ..n1_stress import N1StressLaw
from ..shape import GrainShape
from ..stress import StressLaw, deviatoric_stress
from ..wellposed import short_wave_stability

__all__ = [
    "WellPosedness",
    "tangent_modulus",
    "check_well_posed",
    "unit_rate_flows",
    "reachable_fabrics",
    "count_well_posed",
]

_FD = 1e-6
_TOL = 1e-7  # a modulus below -_TOL (relative to η_eff) counts as negative
_N_DIRECTIONS = 300


def _tau(law: StressLaw | N1StressLaw, L: np.ndarray, A: np.ndarray, p: float) -> np.ndarray:
    """τ of either kind of law."""
    return law.deviatoric_stress(L, A, p) if isinstance(law, N1StressLaw) else deviatoric_stress(law, L, A, p)


@dataclass(frozen=True)
class WellPosedness:
    """Monotonicity and Hadamard stability of one state (L, A, I) at fixed fabric.

    Attributes:
        tangent: min eigenvalue of the symmetric tangent / η_eff (:func:`tangent_modulus`).
        hadamard: min Re eig of the short-wave operator / η_eff (``short_wave_stability``).
        hadamard_ok: the short-wave test passed (it also needs the pressure denominator > 0).
    """

    tangent: float
    hadamard: float
    hadamard_ok: bool

    @property
    def monotone(self) -> bool:
        """The fixed-fabric tangent is positive definite."""
        return self.tangent > -_TOL

    @property
    def well_posed(self) -> bool:
        """Monotone and Hadamard-stable."""
        return self.monotone and self.hadamard_ok


def _traceless_basis() -> np.ndarray:
    E = np.zeros((5, 3, 3))
    E[0] = np.diag([1.0, -1.0, 0.0]) / math.sqrt(2.0)
    E[1] = np.diag([1.0, 1.0, -2.0]) / math.sqrt(6.0)
    for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        E[2 + k, i, j] = E[2 + k, j, i] = 1.0 / math.sqrt(2.0)
    return E


_BASIS = _traceless_basis()


def tangent_modulus(law: StressLaw | N1StressLaw, L: ArrayLike, A: np.ndarray, p: float = 1.0) -> float:
    """Least eigenvalue of sym(∂τ/∂D) on traceless symmetric tensors (fixed A, p) over η_eff = |τ|/(2|D|_δ).

    > 0: the law is strictly monotone at that state (fixed fabric); central differences.
    """
    L = np.asarray(L, dtype=float)
    h = _FD * max(float(np.linalg.norm(L)), law.delta)
    dT = (_tau(law, L + h * _BASIS, A, p) - _tau(law, L - h * _BASIS, A, p)) / (2.0 * h)
    M = np.einsum("aij,bij->ab", _BASIS, dT)
    eta_eff = float(np.linalg.norm(_tau(law, L, A, p))) / (
        2.0 * float(regularised_norm(strain_rate(L), law.delta))
    )
    return float(np.linalg.eigvalsh(0.5 * (M + M.T)).min()) / eta_eff


def check_well_posed(
    law: StressLaw | N1StressLaw, L: ArrayLike, A: np.ndarray, p: float = 1.0
) -> WellPosedness:
    """:class:`WellPosedness` of the homogeneous state (L, A, p) (``law`` with its real μ(I))."""
    sw = short_wave_stability(law, L, A, p, n_directions=_N_DIRECTIONS)
    return WellPosedness(tangent_modulus(law, L, A, p), sw.min_modulus, sw.well_posed)


def _unit_rate(L: np.ndarray) -> np.ndarray:
    """L scaled to γ̇ = √2 |D| = 1."""
    return L / (math.sqrt(2.0) * float(np.linalg.norm(0.5 * (L + L.T))))


def unit_rate_flows() -> dict[str, np.ndarray]:
    """The isochoric flows of the checks, each with γ̇ = √2|D| = 1: {name: L}."""
    shear = np.zeros((3, 3))
    shear[0, 1] = 1.0
    stretch = np.diag([1.0, -1.0, 0.0])
    return {
        "simple shear": shear,
        "planar extension": _unit_rate(stretch),
        "uniaxial extension": _unit_rate(np.diag([2.0, -1.0, -1.0])),
        "uniaxial compression": _unit_rate(np.diag([-2.0, 1.0, 1.0])),
        "shear + stretching": _unit_rate(shear + 0.5 * stretch),
    }


def reachable_fabrics(shape: GrainShape) -> list[tuple[str, np.ndarray]]:
    """Fabrics Nadler's equation reaches (module docstring): [(how, A)], each (3, 3).

    The steady fabrics of the flows of the checks, the simple-shear transient from
    the isotropic fabric at strains 0.5, 1, 2 and the reversed shear from the
    steady shear fabric at strains 0.5, 1, 2.
    """
    model = shape.fabric_model()
    out = []
    for how, L in unit_rate_flows().items():
        try:
            A = model.steady(L)
        except FabricError:
            A = model.advance(np.eye(3) / 3.0, L, 40.0, substeps=400)  # no steady solve: a long run
        out.append((f"steady, {how}", np.asarray(A)))
    shear = unit_rate_flows()["simple shear"]
    for start, L, label in (
        (np.eye(3) / 3.0, shear, "from isotropic"),
        (out[0][1], -shear, "after reversal"),
    ):
        A = start
        for strain_from, strain_to in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0)):
            A = model.advance(A, L, strain_to - strain_from, substeps=50)
            out.append((f"shear {label}, strain {strain_to:g}", np.asarray(A)))
    return out


def count_well_posed(
    law: StressLaw | N1StressLaw, fabrics: Iterable[np.ndarray], flows: Iterable[np.ndarray]
) -> tuple[int, int]:
    """(well-posed, total) over every fabric × flow (p = 1)."""
    flows = list(flows)
    checks = [check_well_posed(law, L, A).well_posed for A in fabrics for L in flows]
    return sum(checks), len(checks)

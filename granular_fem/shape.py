"""Grain shape: the shape ratio r_g, the aspect ratio Q, and Nadler's λ(r_g), ψ(r_g).

Conventions (``MODEL.md`` section 4, thesis eqs. 2.10–2.12):

* ``r_g = (l - d)/(l + d)`` in (-1, 1): 0 for spheres, > 0 prolate, < 0 oblate;
* aspect ratio ``Q = l/d = (1 + r_g)/(1 - r_g)``;
* ``λ(r_g) = (2/π) atan(5.5 r_g)`` (the thesis prints "2/φ", an OCR slip for 2/π;
  λ(0.5) = 0.77 as in the thesis's Table 3.2);
* ``ψ(r_g) = 0.85 exp(-4 r_g²)`` (ψ(0.5) = 0.31).

Both correlations are from Nadler, Guillard & Einav (2018), fitted to grains
with interparticle friction 0.5 and the quadratic closure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .validate import finite, positive

if TYPE_CHECKING:
    from .fabric.model import NadlerFabric

from .validate import is_real

__all__ = ["GrainShape", "tumbling_parameter", "diffusion_parameter"]


def tumbling_parameter(r_g: float) -> float:
    """λ(r_g) = (2/π) atan(5.5 r_g) (Nadler et al. 2018; thesis eq. 2.11)."""
    return 2.0 / math.pi * math.atan(5.5 * r_g)


def diffusion_parameter(r_g: float) -> float:
    """ψ(r_g) = 0.85 exp(-4 r_g²) (Nadler et al. 2018; thesis eq. 2.12)."""
    return 0.85 * math.exp(-4.0 * r_g * r_g)


@dataclass(frozen=True)
class GrainShape:
    """Shape of a grain, with the fabric-evolution parameters it implies.

    Attributes:
        r_g: shape ratio (l - d)/(l + d), dimensionless, in (-1, 1).
        lam: tumbling parameter λ; ``None`` (default) takes Nadler's λ(r_g).
        psi: rotary-diffusion parameter ψ; ``None`` takes Nadler's ψ(r_g).
    """

    r_g: float
    lam: float | None = None
    psi: float | None = None

    def __post_init__(self) -> None:
        r = self.r_g
        if not is_real(r) or not math.isfinite(r) or not -1.0 < r < 1.0:
            raise ValueError(
                f"GrainShape: r_g = {r!r} is outside (-1, 1); r_g = (l - d)/(l + d) "
                "is 0 for spheres, tends to 1 for needles and -1 for flat discs "
                "(use GrainShape.from_aspect_ratio(Q) to give l/d instead)"
            )
        if self.lam is None:
            object.__setattr__(self, "lam", tumbling_parameter(r))
        if self.psi is None:
            object.__setattr__(self, "psi", diffusion_parameter(r))
        for name in ("lam", "psi"):
            finite("GrainShape", name, getattr(self, name))
        assert self.lam is not None and self.psi is not None  # set just above
        if not -1.0 <= self.lam <= 1.0:
            raise ValueError(f"GrainShape: lam = {self.lam!r} is outside [-1, 1]")
        if self.psi < 0.0:
            raise ValueError(f"GrainShape: psi = {self.psi!r} is negative; rotary diffusion needs psi >= 0")

    @classmethod
    def from_aspect_ratio(cls, Q: float, **kwargs: float | None) -> GrainShape:
        """Shape from the aspect ratio Q = l/d > 0 (Q > 1 prolate, Q < 1 oblate)."""
        positive("GrainShape.from_aspect_ratio", "Q", Q)
        return cls(r_g=(Q - 1.0) / (Q + 1.0), **kwargs)

    @property
    def aspect_ratio(self) -> float:
        """Q = l/d = (1 + r_g)/(1 - r_g)."""
        return (1.0 + self.r_g) / (1.0 - self.r_g)

    @property
    def is_sphere(self) -> bool:
        """True when no fabric needs to be carried (r_g = 0)."""
        return self.r_g == 0.0

    def fabric_model(self) -> NadlerFabric:
        """Nadler's fabric model with this shape's λ, ψ (:meth:`granular_fem.fabric.NadlerFabric.from_shape`).

        For spheres (λ = 0) its ``needs_fabric`` is False.
        """
        from .fabric.model import NadlerFabric

        return NadlerFabric.from_shape(self)

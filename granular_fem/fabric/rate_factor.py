"""Nadler's fabric equation with a relaxation-rate factor k: ``dA/dt = k RHS_Nadler(A, L)``.

Why this form: from the isotropic start the DEM grains align more slowly in
strain than Nadler's equation with λ, ψ refitted to the steady DEM fabric
(``docs/calibration.md`` section 5), while that refit already matches the
steady fabric (section 2). A factor multiplying the whole right-hand side is
the one change that slows the transient and leaves every steady state where
it is: the zeros of k RHS are those of RHS. Because Nadler's RHS is
homogeneous of degree one in L, k RHS(A, L) = RHS(A, kL) for k > 0, so the
solution is Nadler's with the strain rescaled: ``A_k(γ) = A_Nadler(kγ)``.
Scaling λ or ψ alone would move the steady state instead.

This module is the whole model: a subclass of
:class:`~granular_fem.fabric.model.NadlerFabric` that states its factor k
(:attr:`~granular_fem.fabric.model.NadlerFabric.rate_factor`) and inherits the
right-hand side, the integrators and the steady solve. Importing it registers
``"rate_factor"`` in :data:`~granular_fem.fabric.model.FABRIC_MODELS`, and
every caller that takes a :class:`~granular_fem.fabric.model.FabricModel` can
use it unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from ..parameters import dem_fabric_fit
from ..shape import GrainShape
from ..validate import positive
from .model import NadlerFabric

__all__ = ["RateFactorFabric"]


@dataclass(frozen=True)
class RateFactorFabric(NadlerFabric):
    """Nadler's equation with its rate multiplied by k: ``dA/dt = k RHS_Nadler(A, L; λ, ψ)``.

    The steady fabric is Nadler's; the transient is Nadler's at the strain kγ
    (module docstring). The stability eigenvalues of the steady state are
    Nadler's times k.

    Attributes:
        lam: tumbling parameter λ, in [-1, 1].
        psi: rotary-diffusion parameter ψ, ≥ 0.
        k: rate factor, dimensionless, > 0 (k < 1: slower than Nadler's equation).
    """

    name: ClassVar[str] = "rate_factor"
    k: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "k", positive(type(self).__name__, "k", self.k))

    @classmethod
    def from_shape(cls, shape: GrainShape, k: float = 1.0) -> RateFactorFabric:
        """The model of a grain shape (its λ, ψ) with rate factor k."""
        nadler = NadlerFabric.from_shape(shape)
        return cls(nadler.lam, nadler.psi, k)

    @classmethod
    def fitted(cls, r_g: float, friction: float = 0.0) -> RateFactorFabric:
        """The model fitted to the project's DEM for shape ratio r_g and friction μ_p (3-D, simple shear).

        λ, ψ, k from :data:`granular_fem.parameters.DEM_FABRIC_FITS` (steady
        fabrics and the start-up transient together; ``docs/calibration.md``
        section 8). Shapes r_g = 0.2, 1/3, 0.5, 0.6, 2/3; μ_p = 0 or 0.5.

        Raises:
            ValueError: no fit for that shape and friction.
        """
        fit = dem_fabric_fit(r_g, friction)
        return cls(fit.lam, fit.psi, fit.k)

    @property
    def rate_factor(self) -> float:
        """The rate factor, the field ``k``."""
        return self.k

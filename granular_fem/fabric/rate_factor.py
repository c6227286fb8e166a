"""Nadler's fabric equation with a relaxation-rate factor k: ``dA/dt = k RHS_Nadler(A, L)``.

Why this form: from the isotropic start the DEM grains align 1.0-3.2 times more
slowly in strain than Nadler's equation with λ, ψ refitted to the steady DEM
fabric (``docs/calibration.md`` section 5), while that refit already matches
the steady fabric (section 2). A factor multiplying the whole right-hand side
is the one change that slows the transient and leaves every steady state
where it is: the zeros of k RHS are those of RHS. Because Nadler's RHS is
homogeneous of degree one in L, k RHS(A, L) = RHS(A, kL) for k > 0, so the
solution is Nadler's with the strain rescaled: ``A_k(γ) = A_Nadler(kγ)``.
Scaling λ or ψ alone would move the steady state instead.

This module is the whole model: importing it registers ``"rate_factor"`` in
:data:`~granular_fem.fabric.model.FABRIC_MODELS`, and every caller that takes
a :class:`~granular_fem.fabric.model.FabricModel` can use it unchanged.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..backend import NUMPY, ArrayNamespace, Tensor
from ..shape import GrainShape
from ..validate import positive
from .advance import FabricMethod, advance_fabric
from .equation import fabric_rhs
from .model import FabricModel, NadlerFabric
from .steady import SteadyFabric, steady_fabric

__all__ = ["RateFactorFabric"]


@dataclass(frozen=True)
class RateFactorFabric(FabricModel):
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
    lam: float
    psi: float
    k: float = 1.0

    def __post_init__(self) -> None:
        nadler = NadlerFabric(self.lam, self.psi)  # validates λ and ψ
        object.__setattr__(self, "lam", nadler.lam)
        object.__setattr__(self, "psi", nadler.psi)
        object.__setattr__(self, "k", positive(type(self).__name__, "k", self.k))

    @classmethod
    def from_shape(cls, shape: GrainShape, k: float) -> RateFactorFabric:
        """The model of a grain shape (its λ, ψ) with rate factor k."""
        nadler = NadlerFabric.from_shape(shape)
        return cls(lam=nadler.lam, psi=nadler.psi, k=k)

    @property
    def needs_fabric(self) -> bool:
        """λ ≠ 0, as for Nadler's equation (k does not move the steady states)."""
        return self.lam != 0.0

    def rhs(self, A: Tensor, L: Tensor, xp: ArrayNamespace = NUMPY, delta: float = 0.0) -> Tensor:
        """``k RHS_Nadler(A, L)``."""
        return self.k * fabric_rhs(A, L, self.lam, self.psi, xp=xp, delta=delta)

    def advance(
        self, A: ArrayLike, L: ArrayLike, dt: float, method: FabricMethod = "exp", substeps: int = 1
    ) -> np.ndarray:
        """Nadler's step of length k dt (the time rescaling; exact for "exp")."""
        return advance_fabric(A, L, self.k * float(dt), self.lam, self.psi, method=method, substeps=substeps)

    def steady(
        self,
        L: ArrayLike,
        A0: ArrayLike | None = None,
        *,
        tol: float = 1e-13,
        max_iter: int = 30,
        check_stability: bool = True,
        full_output: bool = False,
    ) -> np.ndarray | SteadyFabric:
        """Nadler's steady fabric; with ``full_output`` the Jacobian eigenvalues and residual times k."""
        out = steady_fabric(
            L,
            self.lam,
            self.psi,
            A0,
            tol=tol,
            max_iter=max_iter,
            check_stability=check_stability,
            full_output=full_output,
        )
        if not full_output:
            return out
        assert isinstance(out, SteadyFabric)  # full_output
        return dataclasses.replace(
            out, jacobian_eigenvalues=self.k * out.jacobian_eigenvalues, residual=self.k * out.residual
        )

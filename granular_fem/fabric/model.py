"""The fabric-model interface: how the fabric tensor A of a material point evolves in a flow.

A fabric model is a frozen dataclass that subclasses :class:`FabricModel` and
gives, for a velocity gradient L (``MODEL.md`` section 4):

* ``rhs(A, L, xp=NUMPY, delta=0.0)``: dA/dt without advection, on NumPy
  batches or as UFL (one definition for the 0-D model and the forms);
* ``advance(A, L, dt, method="exp", substeps=1)``: A after a step of dt with L
  frozen over the step, keeping tr A = 1 and A ⪰ 0;
* ``steady(L, A0=None, ...)``: the steady fabric of a steady flow;
* ``needs_fabric``: False when the isotropic fabric 1/d is a steady state of
  every flow, so that a run started isotropic need not carry A at all;
* ``name``: the key under which the class is registered in :data:`FABRIC_MODELS`.

A subclass that sets ``name`` is registered when its class is created, so a
new model is one class in one file: importing the file makes it available to
:func:`fabric_model` and to every caller that takes a model (the 0-D model,
the 1-D channel, and the finite-element problems), with no edit elsewhere
(the anchor is :class:`granular_fem.friction.FrictionLaw` and its registry).

:class:`NadlerFabric` is the first member: Nadler's equation with the
quadratic closure, whose fast kernels (:mod:`granular_fem.fabric.advance`,
:mod:`granular_fem.fabric.steady`) are its private optimisation. A variant of
Nadler's equation subclasses it and states only what differs: the rate factor
of :class:`~granular_fem.fabric.rate_factor.RateFactorFabric` is one property
(:attr:`NadlerFabric.rate_factor`).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..backend import NUMPY, ArrayNamespace, Tensor
from ..registry import build
from ..shape import GrainShape
from ..validate import finite
from .advance import FabricMethod, advance_fabric, advance_fabric_components
from .equation import fabric_rhs
from .steady import SteadyFabric, steady_fabric

__all__ = ["FabricModel", "NadlerFabric", "FABRIC_MODELS", "fabric_model"]

FABRIC_MODELS: dict[str, type[FabricModel]] = {}
"""Registered fabric models by name; filled when a subclass with a ``name`` is defined."""


class FabricModel(ABC):
    """Interface of a fabric-evolution model; subclasses are frozen dataclasses with a class-level ``name``.

    The methods take and return (n, d, d) batches (or one (d, d) tensor), d = 2
    or 3; L is the velocity gradient ``grad v`` (1/s), one per point or one for all.
    """

    name: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        name = cls.__dict__.get("name", "")
        if not name:
            return
        old = FABRIC_MODELS.get(name)
        if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(
                f"fabric model name {name!r} is taken by {old.__module__}.{old.__qualname__}; "
                f"give {cls.__qualname__} another name"
            )
        FABRIC_MODELS[name] = cls

    @property
    @abstractmethod
    def needs_fabric(self) -> bool:
        """False when 1/d is a steady state of every flow: an isotropic start then stays 1/d."""

    @abstractmethod
    def rhs(self, A: Tensor, L: Tensor, xp: ArrayNamespace = NUMPY, delta: float = 0.0) -> Tensor:
        """dA/dt (1/s) without advection, same shape and kind (NumPy or UFL) as A.

        ``delta`` > 0 (a rate, 1/s) asks for a form smooth at D = 0, where the
        model has one (see :func:`granular_fem.fabric.fabric_rhs`).
        """

    @abstractmethod
    def advance(
        self, A: ArrayLike, L: ArrayLike, dt: float, method: FabricMethod = "exp", substeps: int = 1
    ) -> np.ndarray:
        """A after a step of dt (s) with L frozen over it: (n, d, d), or (d, d) if A and L are.

        Raises:
            FabricStepError: the step would leave the PSD cone (take a smaller step).
            FabricError: invalid arguments.
        """

    @abstractmethod
    def steady(self, L: ArrayLike, A0: ArrayLike | None = None, **options: Any) -> np.ndarray | SteadyFabric:
        """Steady fabric of the steady flow L, with the shape of L (or a :class:`SteadyFabric`).

        ``A0`` is an optional initial guess; ``options`` are the options of the
        model's steady solve (for :class:`NadlerFabric` those of
        :func:`~granular_fem.fabric.steady_fabric`: ``tol``, ``max_iter``,
        ``check_stability``, ``full_output``).

        Raises:
            FabricSteadyStateError: no stable steady fabric, or the solve did not converge.
        """


@dataclass(frozen=True)
class NadlerFabric(FabricModel):
    """Nadler's fabric equation with the quadratic closure (Nadler, Guillard & Einav 2018; thesis eq. 2.9).

    ``dA/dt = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/d)``,
    ``D = sym L``, ``W = skew L``, ``|D| = sqrt(D:D)``. The methods are
    :func:`~granular_fem.fabric.fabric_rhs`, :func:`~granular_fem.fabric.advance_fabric`
    and :func:`~granular_fem.fabric.steady_fabric` with this model's λ, ψ, scaled
    by :attr:`rate_factor` (1 here).

    Attributes:
        lam: tumbling parameter λ, dimensionless, in [-1, 1].
        psi: rotary-diffusion parameter ψ, dimensionless, ≥ 0.
    """

    name: ClassVar[str] = "nadler"
    lam: float
    psi: float

    def __post_init__(self) -> None:
        owner = type(self).__name__
        lam, psi = finite(owner, "lam", self.lam), finite(owner, "psi", self.psi)
        if not -1.0 <= lam <= 1.0:
            raise ValueError(f"{owner}: lam = {lam!r} is outside [-1, 1]")
        if psi < 0.0:
            raise ValueError(f"{owner}: psi = {psi!r} is negative; rotary diffusion needs psi >= 0")
        object.__setattr__(self, "lam", lam)
        object.__setattr__(self, "psi", psi)

    @classmethod
    def from_shape(cls, shape: GrainShape) -> NadlerFabric:
        """The model of a grain shape: its λ and ψ (Nadler's λ(r_g), ψ(r_g) unless overridden).

        For spheres (λ(0) = 0) the model has ``needs_fabric`` False.
        """
        if not isinstance(shape, GrainShape):
            raise ValueError(f"{cls.__name__}.from_shape: shape = {shape!r} must be a GrainShape")
        assert shape.lam is not None and shape.psi is not None  # GrainShape fills them
        return cls(lam=shape.lam, psi=shape.psi)

    @property
    def needs_fabric(self) -> bool:
        """λ ≠ 0: with λ = 0 (spheres) RHS(1/d) = 0 for every L, so an isotropic fabric stays 1/d."""
        return self.lam != 0.0

    @property
    def rate_factor(self) -> float:
        """The factor k of ``dA/dt = k RHS_Nadler(A, L)``: 1 for Nadler's equation.

        The one hook of a subclass that scales the rate
        (:class:`~granular_fem.fabric.rate_factor.RateFactorFabric`): the methods
        follow from it. The right-hand side is k RHS; with L frozen the equation
        is autonomous, so a step of dt is Nadler's step of k dt; the steady states
        are Nadler's, with the Jacobian eigenvalues and the residual times k.
        """
        return 1.0

    def rhs(self, A: Tensor, L: Tensor, xp: ArrayNamespace = NUMPY, delta: float = 0.0) -> Tensor:
        """Nadler's right-hand side times k, :func:`~granular_fem.fabric.fabric_rhs`."""
        return self.rate_factor * fabric_rhs(A, L, self.lam, self.psi, xp=xp, delta=delta)

    def advance(
        self, A: ArrayLike, L: ArrayLike, dt: float, method: FabricMethod = "exp", substeps: int = 1
    ) -> np.ndarray:
        """One step with L frozen, :func:`~granular_fem.fabric.advance_fabric` over k dt."""
        dt = self.rate_factor * float(dt)
        return advance_fabric(A, L, dt, self.lam, self.psi, method=method, substeps=substeps)

    def advance_components(
        self, a: np.ndarray, L: ArrayLike, dt: float, method: FabricMethod = "exp", substeps: int = 1
    ) -> np.ndarray:
        """In-place step on the component layout, :func:`~granular_fem.fabric.advance_fabric_components`."""
        dt = self.rate_factor * float(dt)
        return advance_fabric_components(a, L, dt, self.lam, self.psi, method=method, substeps=substeps)

    def steady(self, L: ArrayLike, A0: ArrayLike | None = None, **options: Any) -> np.ndarray | SteadyFabric:
        """The steady fabric, :func:`~granular_fem.fabric.steady_fabric` (``options`` are its keywords)."""
        out = steady_fabric(L, self.lam, self.psi, A0, **options)
        if not isinstance(out, SteadyFabric):
            return out
        k = self.rate_factor
        return dataclasses.replace(
            out, jacobian_eigenvalues=k * out.jacobian_eigenvalues, residual=k * out.residual
        )


def fabric_model(name: str, **params: float) -> FabricModel:
    """Build a registered fabric model by name: ``fabric_model("nadler", lam=0.77, psi=0.31)``.

    Args:
        name: a key of :data:`FABRIC_MODELS` (case and "-"/"_" are ignored).
        **params: the model's parameters, by field name.

    Returns:
        The validated model.

    Raises:
        ValueError: unknown name, unknown or missing parameter, or invalid value.
    """
    return build("fabric model", FABRIC_MODELS, name, params)

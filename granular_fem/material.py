"""A granular material: the stress law and the fabric model, which travel together.

The stress law τ(D, A, p) (:class:`~granular_fem.stress.StressLaw`) needs the
fabric A when it is anisotropic (η or ν ≠ 0), and the fabric model says how A
evolves in the flow (:class:`~granular_fem.fabric.FabricModel`, Nadler's
equation by default). Problems and scenes take one :class:`Material` instead
of a law and a shape, so a new fabric model (a fitted λ(I), a rate factor)
reaches every solver without an edit to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic

from .fabric import FabricModel, NadlerFabric
from .n1_stress import LawT, N1StressLaw
from .shape import GrainShape
from .stress import StressLaw

__all__ = ["Material"]


@dataclass(frozen=True)
class Material(Generic[LawT]):
    """The constitutive description of a granular material.

    Attributes:
        law: the stress law (a :class:`StressLaw` or an N1 form, :class:`N1StressLaw`;
            ``Material[StressLaw]`` says which).
        fabric: how the fabric evolves; required when the law is anisotropic,
            None for an isotropic law (no fabric is carried).
    """

    law: LawT
    fabric: FabricModel | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.law, StressLaw | N1StressLaw):
            raise ValueError(f"Material: law = {self.law!r} must be a StressLaw or an N1StressLaw")
        if self.fabric is not None and not isinstance(self.fabric, FabricModel):
            raise ValueError(f"Material: fabric = {self.fabric!r} must be a FabricModel (e.g. NadlerFabric)")
        if self.law.needs_fabric and self.fabric is None:
            raise ValueError(
                "Material: the law is anisotropic (eta or nu != 0) but no fabric model was given; pass "
                "fabric=NadlerFabric.from_shape(GrainShape(r_g)) or use StressLaw.isotropic for spheres"
            )

    @classmethod
    def of_shape(cls, law: LawT, shape: GrainShape | None) -> Material[LawT]:
        """The material of grains of ``shape`` with Nadler's fabric equation (none for an isotropic law)."""
        if not law.needs_fabric:
            return cls(law, None)
        if shape is None or shape.is_sphere:
            raise ValueError(
                "Material: the law is anisotropic (eta or nu != 0) but no elongated grain shape was "
                "given; pass shape=GrainShape(r_g) or use StressLaw.isotropic for spheres"
            )
        return cls(law, NadlerFabric.from_shape(shape))

    @property
    def needs_fabric(self) -> bool:
        """Whether a flow of this material carries the fabric field (the law depends on A)."""
        return self.law.needs_fabric

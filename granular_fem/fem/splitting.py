"""Operator splitting of the fabric equation into transport and pointwise source.

The fabric equation (``MODEL.md`` section 4, thesis eq. 2.9) is::

    ∂A/∂t + (v·∇)A = RHS(A, L)

(for Nadler's model ``RHS = W A - A W + λ(D A + A D - 2(A:D)A) - ψ|D|(A - 1/d)``).
A split step composes the two parts over Δt:

* T(τ): the upwind-DG transport ``∂A/∂t + v·∇A = 0`` over τ
  (:meth:`~granular_fem.fem.advection.FabricAdvection.apply`), which keeps
  tr A = 1 and projects onto the PSD cone before the source sees the field
  (the "exp" integrator refuses non-PSD input);
* S(τ): the source ``dA/dt = RHS(A, L)`` over τ at every node, with L frozen
  (``model.advance`` of the :class:`~granular_fem.fabric.FabricModel`).

:data:`strang_step` is ``T(Δt/2) S(Δt) T(Δt/2)``, second order in Δt if both
parts are (transport "cn" or "sdirk2", source "exp" with a midpoint L);
:data:`lie_step` is ``T(Δt) S(Δt)``, first order, with half the transport
solves. The inflow data of every transport substep is the physical inflow
fabric, so the splitting error at the inflow is confined to its boundary layer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from ..fabric import FabricMethod, FabricModel
    from .advection import FabricAdvection
    from .fabric_field import FabricField

__all__ = ["SplitStep", "strang_step", "lie_step"]

Part = Literal["transport", "source"]
"""One part of a split step: T (transport) or S (pointwise source)."""


def _merge(parts: list[dict]) -> dict:
    """The transport substeps' diagnostics as one: counts and times summed, worst defect and eigenvalue."""
    out = {"solves": 0, "ksp_iterations": 0, "psd_points": 0, "trace_defect": 0.0}
    out.update(min_eigenvalue=np.inf, time_factorise=0.0, time_solve=0.0, time_project=0.0)
    for p in parts:
        for key in ("solves", "ksp_iterations", "psd_points", "time_factorise", "time_solve", "time_project"):
            out[key] += p[key]
        out["trace_defect"] = max(out["trace_defect"], p["trace_defect"])
        if np.isfinite(p["min_eigenvalue"]):
            out["min_eigenvalue"] = min(out["min_eigenvalue"], p["min_eigenvalue"])
    return out


@dataclass(frozen=True)
class SplitStep:
    """A splitting scheme: the sequence of parts and the fraction of Δt each covers, applied in order.

    Attributes:
        name: the step's name, for messages.
        sequence: (part, fraction of Δt) pairs, e.g. Strang's
            ``(("transport", 0.5), ("source", 1.0), ("transport", 0.5))``.
    """

    name: str
    sequence: tuple[tuple[Part, float], ...]

    def __call__(
        self,
        advection: FabricAdvection,
        fabric: FabricField,
        L: np.ndarray,
        dt: float,
        model: FabricModel,
        method: FabricMethod = "exp",
        substeps: int = 1,
    ) -> dict:
        """One split step of the full fabric equation over Δt, in place.

        Args:
            advection: the transport of ``fabric``.
            fabric: the fabric field (``advection.fabric``).
            L: velocity gradient at the fabric's nodes, (n, d, d) or one (d, d) (1/s),
                e.g. ``fabric.velocity_gradient()`` of the midpoint velocity.
            dt: step Δt (s).
            model: the fabric model whose source is integrated (e.g. NadlerFabric).
            method: the pointwise integrator, one of :data:`granular_fem.fabric.FABRIC_METHODS`.
            substeps: its substeps per source part.

        Returns:
            The transport substeps' diagnostics merged (counts summed, the
            worst trace defect and smallest eigenvalue).
        """
        if fabric is not advection.fabric:
            raise ValueError(f"{self.name}: advection transports a different FabricField")
        transported = []
        for part, fraction in self.sequence:
            if part == "transport":
                transported.append(advection.apply(fraction * dt))
            else:
                A = model.advance(fabric.values(), L, fraction * dt, method=method, substeps=substeps)
                fabric.set(A)
        return _merge(transported)


strang_step = SplitStep("strang_step", (("transport", 0.5), ("source", 1.0), ("transport", 0.5)))
"""Strang splitting, ``A^{n+1} = T(Δt/2) S(Δt) T(Δt/2) A^n`` (second order; module docstring)."""

lie_step = SplitStep("lie_step", (("source", 1.0), ("transport", 1.0)))
"""Lie splitting, ``A^{n+1} = T(Δt) S(Δt) A^n`` (first order, half the transport solves of Strang's)."""

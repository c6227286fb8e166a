"""Probes of the towed cylinder: the drag, window means of the fabric, the cavity fraction.

Probe objects (:class:`granular_fem.fem.probes.Probe`) with a time series,
their integrals compiled once on the first evaluation and re-assembled with
the current fields.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..fem import fields
from ..fem.fields import WallMethod
from ..fem.probes import Probe
from ..fem.problem import FlowProblem

__all__ = ["Drag", "WindowMean", "CavityFraction", "order_parameter", "fabric_of"]


def _assemble(comm: MPI.Comm, form: Any) -> float:
    return comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)


@dataclass
class _Compiled(Probe):
    """A probe whose forms are compiled once per flow (``_compile``) and then re-assembled."""

    _forms: tuple = field(default=(), init=False, repr=False)
    _flow: Any = field(default=None, init=False, repr=False)

    def _compile(self, flow: FlowProblem) -> tuple:
        raise NotImplementedError

    def _values(self, flow: FlowProblem) -> list[float]:
        if self._flow is not flow:
            self._forms, self._flow = self._compile(flow), flow
        return [_assemble(flow.domain.comm, f) for f in self._forms]


@dataclass
class Drag(_Compiled):
    """The force of the grains on a body (N/m), F = -∫_Γ T n ds (n the grains' outward normal).

    ``method="reaction"``: the reaction of the discrete momentum balance,
    F_i = -R(w; φ_i) with φ_i the velocity basis functions of the body's
    nodes in direction i, the variationally consistent value
    (:func:`granular_fem.fem.fields.boundary_force`); ``"stress"``: the
    discrete stress integrated on Γ, less accurate where a pressure peak is
    resolved by a few cells.

    Attributes:
        boundary: the body's boundary name.
        method: "reaction" or "stress".
    """

    boundary: str = "obstacle"
    method: WallMethod = "reaction"

    def evaluate(self, flow: FlowProblem) -> np.ndarray:
        """(F_x, F_y)."""
        if self.method == "reaction":
            return -fields.boundary_force(flow, self.boundary, method="reaction")
        return np.array(self._values(flow))

    def _compile(self, flow: FlowProblem) -> tuple:
        traction = ufl.dot(flow.stress, ufl.FacetNormal(flow.domain.mesh))
        ds = flow.domain.ds(self.boundary)
        return tuple(C.form(-traction[i] * ds) for i in range(flow.domain.dim))


@dataclass
class WindowMean(_Compiled):
    """Mean of a scalar or tensor UFL expression over the window a <= x <= b (the full height).

    ē = ∫_w e dx / |w|, each component integrated at quadrature degree 4.

    Attributes:
        interval: (a, b), the window's x-interval (m).
        expression: a callable flow -> UFL expression of the flow's state.
    """

    interval: tuple[float, float] = (0.0, 0.0)
    expression: Callable | None = None

    def _compile(self, flow: FlowProblem) -> tuple:
        assert self.expression is not None, f"WindowMean {self.name!r} needs an expression"
        msh = flow.domain.mesh
        x, e = ufl.SpatialCoordinate(msh), self.expression(flow)
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": 4})
        a, b = self.interval
        chi = ufl.conditional(ufl.And(ufl.ge(x[0], a), ufl.le(x[0], b)), 1.0, 0.0)
        components = [e[i] for i in np.ndindex(e.ufl_shape)] if e.ufl_shape else [e]
        return tuple([C.form(chi * dx)] + [C.form(chi * c * dx) for c in components])

    def evaluate(self, flow: FlowProblem) -> float | np.ndarray:
        """The window mean: a float, or an array of the expression's shape."""
        vol, *values = self._values(flow)
        shape = self.expression(flow).ufl_shape if self.expression is not None else ()
        return np.array(values).reshape(shape) / vol if shape else values[0] / vol


def order_parameter(flow: FlowProblem) -> Any:
    """The fabric's order parameter λ₁ - λ₂ = 2 sqrt(((A11 - A22)/2)² + A12²) (2-D), a UFL expression."""
    assert flow.fabric is not None, "order_parameter needs a flow with a fabric"
    A = flow.fabric.A
    return 2.0 * ufl.sqrt(0.25 * (A[0, 0] - A[1, 1]) ** 2 + A[0, 1] ** 2 + 1e-300)


def fabric_of(flow: FlowProblem) -> Any:
    """The flow's fabric A, a UFL expression."""
    assert flow.fabric is not None, "fabric_of needs a flow with a fabric"
    return flow.fabric.A


@dataclass
class CavityFraction(_Compiled):
    """The fraction of the area where p < p_min, where the law sees the pressure floor p_min instead."""

    def _compile(self, flow: FlowProblem) -> tuple:
        dx = ufl.dx(domain=flow.domain.mesh, metadata={"quadrature_degree": 4})
        below = ufl.conditional(ufl.lt(ufl.split(flow.w)[1], flow.p_min), 1.0, 0.0)
        return (C.form(below * dx), C.form(1.0 * dx))

    def evaluate(self, flow: FlowProblem) -> float:
        """|{p < p_min}| / |Ω|."""
        below, total = self._values(flow)
        return below / total

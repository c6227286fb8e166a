"""Derived quantities as objects with a time series, shared by every scene.

A probe evaluates one quantity of a flow problem (a wall force, a window
mean, the mean fabric, a field sample) and records it with the time:
``probe.record(flow)`` after every step, ``probe.t`` and ``probe.data`` the
series, ``probe.series()`` the arrays. Scenes hand a list of probes to
:func:`recorder`, which makes the callback of the one time loop
(:meth:`granular_fem.fem.transient.TransientFlow.run`), so no scene writes
its own closure for a wall force or a mean. The integrals are compiled once
per problem (the problem's integral cache, or the caches of
:mod:`granular_fem.fem.fields`) and re-assembled with the current fields.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import ufl

from . import fields

if TYPE_CHECKING:
    from .output import XDMFSeries
    from .problem import FlowProblem
    from .stepping import StepInfo
    from .transient import TransientFlow

__all__ = [
    "Probe",
    "BoundaryProbe",
    "WallTraction",
    "WallForce",
    "BoundaryMean",
    "VolumeMean",
    "MeanFabric",
    "recorder",
]


@dataclass
class Probe(ABC):
    """A quantity of the flow recorded against time.

    Attributes:
        name: label of the quantity (with its unit), used as the key in summaries.
        t: the times recorded (s).
        data: the values recorded (a float or an array per time).
    """

    name: str
    t: list[float] = field(default_factory=list, init=False)
    data: list = field(default_factory=list, init=False)

    @abstractmethod
    def evaluate(self, flow: FlowProblem) -> float | np.ndarray:
        """The quantity for the current state of ``flow`` (collective: call on every rank)."""

    def record(self, flow: FlowProblem, t: float | None = None) -> float | np.ndarray:
        """Evaluate and append to the series at time ``t`` (default ``flow.t``, 0 for steady)."""
        value = self.evaluate(flow)
        self.t.append(float(getattr(flow, "t", 0.0) if t is None else t))
        self.data.append(value)
        return value

    def series(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, data) as arrays."""
        return np.asarray(self.t), np.asarray(self.data)

    @property
    def last(self) -> float | np.ndarray:
        """The latest value recorded."""
        return self.data[-1]


@dataclass
class BoundaryProbe(Probe):
    """A probe of a quantity on one boundary.

    Attributes:
        boundary: the boundary's name.
    """

    boundary: str = ""


@dataclass
class WallTraction(BoundaryProbe):
    """Mean traction T n over a boundary (Pa), from the stress field."""

    def evaluate(self, flow: FlowProblem) -> np.ndarray:
        """Mean T n over the boundary (d,)."""
        return flow.boundary_traction(self.boundary)


@dataclass
class WallForce(BoundaryProbe):
    """Force of a wall on the grains, ∫_Γ T n ds (N/m in 2-D), by :func:`fields.boundary_force`."""

    def evaluate(self, flow: FlowProblem) -> np.ndarray:
        """The force (d,)."""
        return fields.boundary_force(flow, self.boundary)


@dataclass
class BoundaryMean(BoundaryProbe):
    """Mean of a scalar UFL expression over a boundary.

    Attributes:
        expression: a callable flow -> scalar UFL expression of the flow's state.
    """

    expression: Callable | None = None

    def evaluate(self, flow: FlowProblem) -> float:
        """∫_Γ expr ds / ∫_Γ ds."""
        assert self.expression is not None, f"BoundaryMean {self.name!r} needs an expression"
        return fields.boundary_average(flow, self.boundary, self.expression(flow), key=("probe", self.name))


@dataclass
class VolumeMean(Probe):
    """Volume mean of a scalar UFL expression of the state.

    Attributes:
        expression: a callable flow -> scalar UFL expression.
    """

    expression: Callable | None = None

    def evaluate(self, flow: FlowProblem) -> float:
        """∫ expr dx / ∫ dx."""
        assert self.expression is not None, f"VolumeMean {self.name!r} needs an expression"
        return fields.average(flow, self.expression(flow), key=("probe", self.name))


@dataclass
class MeanFabric(Probe):
    """Volume average of the fabric A, (d, d); 1/d for a problem without fabric."""

    def evaluate(self, flow: FlowProblem) -> np.ndarray:
        """The mean fabric."""
        return flow.mean_fabric()


def velocity_of(flow: FlowProblem) -> Any:
    """The velocity of the flow's current state, as a UFL expression (for probe expressions)."""
    return ufl.split(flow.w)[0]


def recorder(
    probes: Sequence[Probe], writer: XDMFSeries | None = None, write_every: int = 1
) -> Callable[[TransientFlow, StepInfo], None]:
    """The callback of ``TransientFlow.run`` that records every probe (and writes output every n steps).

    Args:
        probes: the probes to record after every accepted step.
        writer: an :class:`~granular_fem.fem.output.XDMFSeries` (or None).
        write_every: write the fields every this many steps.
    """

    def after_step(flow: TransientFlow, info: StepInfo) -> None:
        for probe in probes:
            probe.record(flow)
        if writer is not None and flow.step_count % write_every == 0:
            writer.write(flow.t)

    return after_step

"""Boundary conditions by boundary name.

* :class:`Velocity`: prescribed velocity (a moving or fixed wall), on all
  components or on a chosen few (e.g. the tangential one of a wall whose
  normal velocity is left free for a confining normal stress);
* :class:`Traction`: prescribed traction t = T n;
* :class:`NormalStress`: t = -P n (a confining pressure P on a wall);
* :class:`FreeSlip`: v · n = 0 with zero tangential traction, on a boundary
  aligned with a coordinate plane (imposed on that velocity component).

Values are floats, tuples, or callables of the coordinates; each is held in
a ``fem.Constant`` or ``fem.Function`` that a time loop updates in place
(:meth:`BoundaryData.set_velocity`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..validate import is_real

if TYPE_CHECKING:
    from .domain import Domain

__all__ = ["Velocity", "Traction", "NormalStress", "FreeSlip", "BoundaryData", "build_boundary_data"]


@dataclass(frozen=True)
class Velocity:
    """v = value on ``boundary`` (m/s), for the components listed (default all).

    Attributes:
        boundary: boundary name.
        value: a vector (tuple, or one number per constrained component), or a
            callable x -> array of shape (d, npoints) (the full vector; only the
            constrained components are used).
        components: velocity components constrained; None means all.
    """

    boundary: str
    value: Sequence[float] | Callable
    components: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Traction:
    """T n = value on ``boundary`` (Pa): a vector, or a callable of the UFL coordinates."""

    boundary: str
    value: Sequence[float] | Callable


@dataclass(frozen=True)
class NormalStress:
    """T n = -P n on ``boundary``: a confining normal stress P > 0 (Pa)."""

    boundary: str
    P: float

    def __post_init__(self) -> None:
        if not is_real(self.P) or not np.isfinite(self.P) or self.P <= 0:
            raise ValueError(
                f"NormalStress on {self.boundary!r}: P = {self.P!r} must be a positive confining "
                "stress (the wall pushes on the grains with T n = -P n)"
            )


@dataclass(frozen=True)
class FreeSlip:
    """v · n = 0 on a boundary normal to coordinate axis ``axis`` (0, 1 or 2)."""

    boundary: str
    axis: int


Condition: TypeAlias = "Velocity | Traction | NormalStress | FreeSlip"
"""One boundary condition of a flow problem."""


@dataclass
class BoundaryData:
    """The dolfinx objects built from the boundary conditions of a problem.

    Attributes:
        dirichlet: the dolfinx DirichletBCs on the mixed space.
        traction: ∫ t · w ds, as a UFL form (or 0).
        velocity_values: boundary name -> Function holding the wall velocity.
        velocity_components: boundary name -> constrained components (None: all).
        loads: boundary name -> Constant of a traction or normal stress (set ``.value``).
    """

    dirichlet: list[Any]
    traction: Any
    velocity_values: dict[str, Any]
    velocity_components: dict[str, tuple[int, ...] | None]
    loads: dict[str, Any]
    _dim: int

    def set_velocity(self, boundary: str, value: Sequence[float]) -> None:
        """Change a wall velocity in place to a uniform value (no form is recompiled).

        ``value`` has one entry per constrained component (or the full vector).
        """
        holder = self.velocity_values.get(boundary)
        if holder is None:
            raise KeyError(f"no velocity condition on {boundary!r}; there are {sorted(self.velocity_values)}")
        arr = np.atleast_1d(np.asarray(value, dtype=float))
        bs = holder.function_space.dofmap.index_map_bs
        if arr.size not in (bs, self._dim):
            raise ValueError(f"set_velocity({boundary!r}): {arr.size} values for {bs} constrained components")
        comps = self.velocity_components.get(boundary)
        if arr.size != bs:
            arr = arr[list(comps)] if comps is not None else arr
        holder.x.array.reshape(-1, bs)[:] = arr[:bs]
        holder.x.scatter_forward()


def _component_space(W: Any, comps: tuple[int, ...] | None) -> tuple[Any, Any] | None:
    """(sub-space, collapsed space) for velocity components ``comps`` of the mixed space."""
    Vu = W.sub(0)
    if comps is None:
        sub = Vu
    elif len(comps) == 1:
        sub = Vu.sub(comps[0])
    else:
        return None
    return sub, C.collapse(sub)[0]


def build_boundary_data(domain: Domain, W: Any, conditions: Sequence[Condition], w_test: Any) -> BoundaryData:
    """Dirichlet conditions and the traction form for ``conditions`` on mixed space W.

    Args:
        domain: the :class:`~granular_fem.fem.domain.Domain`.
        W: the mixed (velocity, pressure) space.
        conditions: Velocity / Traction / NormalStress / FreeSlip objects.
        w_test: the velocity test function.
    """
    msh = domain.mesh
    d = domain.dim
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, msh.topology.dim)
    domain.require(sorted({c.boundary for c in conditions}))
    dirichlet: list[Any] = []
    values: dict[str, Any] = {}
    components: dict[str, tuple[int, ...] | None] = {}
    loads: dict[str, Any] = {}
    traction = 0
    n = ufl.FacetNormal(msh)
    for bc in conditions:
        facets = domain.facets(bc.boundary)
        if isinstance(bc, Velocity):
            comps = bc.components
            if comps is not None and len(comps) > 1:
                # several components: one condition per component
                for k in comps:
                    comp = Velocity(bc.boundary, _component_value(bc.value, k, comps, d), (k,))
                    sub = build_boundary_data(domain, W, [comp], w_test)
                    dirichlet += sub.dirichlet
                    values[f"{bc.boundary}[{k}]"] = sub.velocity_values[bc.boundary]
                    components[f"{bc.boundary}[{k}]"] = (k,)
                continue
            space = _component_space(W, comps)
            assert space is not None  # one component or all: several were split above
            sub, Vc = space
            dofs = fem.locate_dofs_topological((sub, Vc), fdim, facets)
            holder = fem.Function(Vc)
            if callable(bc.value) and comps is None:
                holder.interpolate(bc.value)
            elif callable(bc.value):
                assert comps is not None  # the branch above took comps None
                holder.interpolate(lambda x, f=bc.value, k=comps[0]: np.atleast_2d(f(x))[k])
            else:
                val = np.atleast_1d(np.asarray(bc.value, dtype=float))
                if comps is None and val.size != d:
                    raise ValueError(
                        f"Velocity on {bc.boundary!r}: value {tuple(val)} has {val.size} components, "
                        f"the mesh is {d}-D"
                    )
                if comps is not None:
                    val = val[[comps[0]]] if val.size == d else val[:1]
                holder.interpolate(lambda x, v=val: np.tile(v[:, None], (1, x.shape[1]))[: len(v)])
            if not msh.comm.allreduce(bool(np.all(np.isfinite(holder.x.array[dofs[1]]))), MPI.LAND):
                raise ValueError(
                    f"Velocity on {bc.boundary!r}: the value {bc.value!r} is NaN or Inf at some of the "
                    "boundary's nodes"
                )
            dirichlet.append(fem.dirichletbc(holder, dofs, sub))
            values[bc.boundary] = holder
            components[bc.boundary] = comps
        elif isinstance(bc, FreeSlip):
            if not 0 <= bc.axis < d:
                raise ValueError(f"FreeSlip on {bc.boundary!r}: axis {bc.axis} is not < dimension {d}")
            sub = W.sub(0).sub(bc.axis)
            Vc = C.collapse(sub)[0]
            dofs = fem.locate_dofs_topological((sub, Vc), fdim, facets)
            dirichlet.append(fem.dirichletbc(fem.Function(Vc), dofs, sub))
        elif isinstance(bc, Traction):
            if callable(bc.value):
                t = bc.value(ufl.SpatialCoordinate(msh))
            else:
                val = np.asarray(bc.value, dtype=float)
                if val.size != d:
                    raise ValueError(
                        f"Traction on {bc.boundary!r}: value has {val.size} components, need {d}"
                    )
                t = fem.Constant(msh, val.astype(C.ScalarType))
                loads[bc.boundary] = t
            traction = traction + ufl.dot(t, w_test) * domain.ds(bc.boundary)
        elif isinstance(bc, NormalStress):
            P = fem.Constant(msh, C.ScalarType(bc.P))
            loads[bc.boundary] = P
            traction = traction + ufl.dot(-P * n, w_test) * domain.ds(bc.boundary)
        else:
            raise TypeError(
                f"unknown boundary condition {bc!r}: use Velocity, Traction, NormalStress or FreeSlip"
            )
    return BoundaryData(dirichlet, traction, values, components, loads, d)


def _component_value(
    value: Sequence[float] | Callable, k: int, comps: tuple[int, ...], d: int
) -> Sequence[float] | Callable:
    """Component k of a Velocity value: the full vector (d entries) or one entry per listed component."""
    if callable(value):
        return value  # the full vector; the single-component branch picks component k
    val = np.atleast_1d(np.asarray(value, dtype=float))
    return (float(val[k] if val.size == d else val[list(comps).index(k)]),)

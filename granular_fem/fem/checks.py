"""Checks of a flow problem before any work: its conditions, body force, periodic sides and pressure datum.

:func:`check_problem` is called first by the problem constructors, so that a
bad input is refused with its cause and fix before a form is compiled or a
solve started (where it would fail late, or worse, "converge"):

* each condition is well formed: component indices in range, values finite
  and of the right length (NumPy scalars accepted like floats);
* no two conditions on one boundary prescribe the same velocity component
  with different values (dolfinx would keep the last one without a word);
* the body force is a finite vector of the mesh's dimension;
* the pressure has a datum. The μ(I) stress is proportional to the pressure
  (τ = μ(I) p D/|D|), so the pressure level is part of the solution, and an
  incompressible flow fixes p only up to a constant unless somewhere the
  normal stress is given: on a boundary whose normal velocity is free (a
  NormalStress, a Traction, or no condition at all, T n = 0). Where every
  boundary prescribes its normal velocity (Velocity on all components,
  FreeSlip, periodic sides), Newton returns whatever pressure level its
  start and round-off select (6e-4 to 1e6 Pa observed in a periodic channel
  between two walls), and every stress with it: that is refused.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from dolfinx import mesh as dmesh
from mpi4py import MPI

from ..validate import finite_vector, index
from .boundary import FreeSlip, NormalStress, Traction, Velocity

if TYPE_CHECKING:
    from ..n1_stress import AnyStressLaw
    from .domain import Domain

__all__ = ["check_problem", "has_pressure_datum"]

#: A boundary's normal counts as free where Σ_free n_k² exceeds this on one of its facets.
_NORMAL_TOL = 1e-10


def check_problem(
    domain: Domain,
    law: AnyStressLaw,
    conditions: Sequence,
    periodic: tuple[str, str, Sequence[float]] | None = None,
    body_force: Sequence[float] | None = None,
) -> None:
    """Refuse an ill-posed or malformed flow problem before any work; see the module docstring.

    Collective: every rank must call it (the pressure-datum test reduces over
    the ranks), and every rank raises the same error.

    Args:
        domain: the :class:`~granular_fem.fem.domain.Domain`.
        law: the stress law (its pressure dependence is why a datum is needed).
        conditions: the boundary conditions.
        periodic: (slave, master, translation) or None.
        body_force: g (m/s²) or None.

    Raises:
        TypeError: an object that is not a boundary condition.
        KeyError: a boundary the mesh lacks.
        ValueError: anything else, naming the condition and the fix.
    """
    d = domain.dim
    conditions = list(conditions)
    for bc in conditions:
        _check_condition(bc, d)
    domain.require(sorted({bc.boundary for bc in conditions}))
    if periodic is not None:
        _check_periodic(domain, periodic)
    if body_force is not None:
        finite_vector("body_force", "g", body_force, (d,))
    _check_conflicts(conditions, d)
    if not has_pressure_datum(domain, conditions, periodic):
        raise ValueError(
            "no pressure datum: every boundary prescribes the normal velocity (Velocity on all "
            "components, FreeSlip or a periodic side), so the pressure is fixed only up to a constant, and "
            f"the μ(I) stress of the {type(law).__name__}, proportional to p, with it: the solve would "
            "return an arbitrary pressure level. Leave one wall's normal velocity free under a confining "
            "stress, e.g. Velocity('top', (U,), components=(0,)) with NormalStress('top', P) (README: "
            "Boundary conditions by name)"
        )


def _owner(bc: object) -> str:
    return f"{type(bc).__name__} on {getattr(bc, 'boundary', '?')!r}"


def _check_condition(bc: object, d: int) -> None:
    """One condition well formed: its component indices in range, its values finite, of the right length."""
    if not isinstance(bc, (Velocity, Traction, NormalStress, FreeSlip)):
        raise TypeError(
            f"unknown boundary condition {bc!r}: use Velocity, Traction, NormalStress or FreeSlip"
        )
    owner = _owner(bc)
    if isinstance(bc, Velocity):
        comps = _components(bc, d)
        if not callable(bc.value):
            sizes = (d,) if comps is None else tuple(sorted({d, len(comps)}))
            finite_vector(owner, "value", bc.value, sizes)
    elif isinstance(bc, Traction):
        if not callable(bc.value):
            finite_vector(owner, "value", bc.value, (d,))
    elif isinstance(bc, FreeSlip):
        index(owner, "axis", bc.axis, d)


def _components(bc: Velocity, d: int) -> tuple[int, ...] | None:
    """The velocity components a Velocity condition constrains (None: all), each checked."""
    if bc.components is None:
        return None
    owner = _owner(bc)
    if not isinstance(bc.components, (tuple, list)) or not bc.components:
        raise ValueError(
            f"{owner}: components = {bc.components!r} must be a tuple of component indices, e.g. (0,)"
        )
    comps = tuple(index(owner, "components", k, d) for k in bc.components)
    if len(set(comps)) != len(comps):
        raise ValueError(f"{owner}: components = {bc.components!r} lists a component twice")
    return comps


def _prescribed(bc: Velocity | FreeSlip, d: int) -> dict[int, object]:
    """Velocity component -> the value a Velocity or FreeSlip condition gives it (a float or the callable)."""
    if isinstance(bc, FreeSlip):
        return {int(bc.axis): 0.0}
    comps = _components(bc, d)
    comps = tuple(range(d)) if comps is None else comps
    if callable(bc.value):
        return dict.fromkeys(comps, bc.value)
    val = np.atleast_1d(np.asarray(bc.value, dtype=float))
    if val.size == d:
        return {k: float(val[k]) for k in comps}
    return {k: float(v) for k, v in zip(comps, val, strict=True)}


def _check_conflicts(conditions: Iterable[object], d: int) -> None:
    """No velocity component prescribed twice, with different values, on one boundary."""
    seen: dict[tuple[str, int], tuple[object, object]] = {}
    for bc in conditions:
        if not isinstance(bc, (Velocity, FreeSlip)):
            continue
        for k, value in _prescribed(bc, d).items():
            key = (bc.boundary, k)
            if key in seen:
                first, other = seen[key]
                same = value is first if callable(value) or callable(first) else value == first
                if not same:
                    raise ValueError(
                        f"boundary {bc.boundary!r}: velocity component {k} is prescribed twice, by "
                        f"{other!r} and by {bc!r}; only the last would apply. Keep one (conditions on one "
                        "boundary add up for Traction and NormalStress only)"
                    )
            else:
                seen[key] = (value, bc)


def _check_periodic(domain: Domain, periodic: tuple[str, str, Sequence[float]]) -> None:
    try:
        slave, master, shift = periodic
    except (TypeError, ValueError):
        raise ValueError(
            f"periodic = {periodic!r} must be (slave, master, translation), e.g. ('right', 'left', (-L, 0))"
        ) from None
    domain.require([slave, master])
    if slave == master:
        raise ValueError(f"periodic: the slave and master sides are both {slave!r}; name two opposite sides")
    finite_vector("periodic", "translation", shift, (domain.dim,))


def has_pressure_datum(
    domain: Domain, conditions: Sequence, periodic: tuple[str, str, Sequence[float]] | None = None
) -> bool:
    """Whether some boundary leaves the normal velocity free, so that the normal stress fixes p there.

    A boundary prescribes its normal velocity when Velocity/FreeSlip conditions
    constrain every component, or the components they leave free are normal
    to the facet normal n everywhere on it (Σ_free n_k² = 0 on each facet);
    periodic sides, whose normal velocity is that of the opposite side, give
    no datum; exterior facets of no named boundary carry T n = 0 and do.
    Collective (an MPI reduction over the ranks).
    """
    d = domain.dim
    msh = domain.mesh
    comm = domain.comm
    fdim = msh.topology.dim - 1
    sides = set() if periodic is None else {periodic[0], periodic[1]}
    constrained: dict[str, set[int]] = {}
    for bc in conditions:
        if isinstance(bc, (Velocity, FreeSlip)):
            constrained.setdefault(bc.boundary, set()).update(_prescribed(bc, d))
    free_normal = False
    for name in domain.boundaries:
        if name in sides:
            continue
        free = sorted(set(range(d)) - constrained.get(name, set()))
        if not free:
            continue
        if name not in constrained or _normal_has(msh, domain.facets(name), free):
            free_normal = True
            break
    free_normal = comm.allreduce(free_normal, op=MPI.LOR)
    if free_normal:
        return True
    msh.topology.create_connectivity(fdim, msh.topology.dim)
    exterior = dmesh.exterior_facet_indices(msh.topology)
    untagged = np.setdiff1d(exterior, domain.facet_tags.indices).size
    return comm.allreduce(untagged, op=MPI.SUM) > 0


def _normal_has(msh: Any, facets: np.ndarray, components: list[int]) -> bool:
    """Whether the facet normal has a part along ``components`` on one of ``facets`` (this rank's)."""
    if len(facets) == 0:
        return False
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, 0)
    msh.topology.create_connectivity(0, msh.topology.dim)  # vertex midpoints need it on dolfinx >= 0.10
    f2v = msh.topology.connectivity(fdim, 0)
    verts = np.array([f2v.links(f)[: fdim + 1] for f in facets])
    X = dmesh.compute_midpoints(msh, 0, verts.reshape(-1).astype(np.int32)).reshape(len(facets), fdim + 1, 3)
    if fdim == 1:
        t = X[:, 1] - X[:, 0]
        n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    else:
        n = np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0])[:, : fdim + 1]
    n /= np.linalg.norm(n, axis=1)[:, None]
    return bool(np.any(np.sum(n[:, components] ** 2, axis=1) > _NORMAL_TOL))

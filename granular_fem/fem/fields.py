"""Fields and diagnostics of a solution, as dolfinx Functions and NumPy arrays.

What a research script takes from a :class:`~granular_fem.fem.steady.SteadyFlow`
or a :class:`~granular_fem.fem.transient.TransientFlow` without touching the
solver's internals:

* :func:`sample`: any UFL expression of the state (the stress ``flow.stress``,
  the inertial number, the dissipation density) as a Function of a DG space;
* :func:`nodal_values`: a Function's owned nodes as NumPy arrays, coordinates
  (n, gdim) and values (n, *value_shape), optionally gathered on rank 0;
* :func:`boundary_force` and :func:`boundary_torque`: the force and moment of
  a named wall on the grains, ``∫ T n ds`` and ``∫ (x - c) × T n ds``, by
  default as the variational reaction (below);
* :func:`boundary_average`: the mean of any UFL expression over a named
  boundary (e.g. a wall's angular velocity);
* :func:`diagnostics`: a JSON-ready dict of the state's scalars (extremes of
  speed, pressure and I, the total dissipation, the mean fabric, forces and
  torques per boundary), the same on every rank;
* :func:`history_arrays`: a transient run's per-step :class:`StepInfo` list as
  arrays, for charts.

Compiled forms are cached per problem, so calling these after every step
compiles once.

Wall loads: the variational reaction, and why it is the default
----------------------------------------------------------------
``method="stress"`` integrates the discrete stress over the wall, ∫_Γ T_h n ds.
T_h holds the P1 pressure and the gradient of the P2 velocity, one order less
accurate than the velocity, and the wall is where both vary most: in the
README's 3-D cell it gives 74 % of the torque imposed on the inner cylinder
(91 % at h = 0.1). ``method="reaction"`` (the default) evaluates the residual
R(w; φ) of the momentum equation, the problem's own form ``flow.F``, with a
test function φ equal to the rigid motion of the wall (e_i for a force
component, e_k × (x - c) for a moment) at the velocity nodes of Γ and zero at
every other node, and with Γ's own load terms (its Traction, NormalStress)
left out. Integrating by parts, R(w; φ) = ∫_Γ (T n)·φ ds for the exact
solution; for the discrete one it is the load that closes the discrete
momentum balance: with Dirichlet walls, the reactions of all walls plus the
loads and the body force sum to zero to solver tolerance (the rigid motions
are test functions, and T:grad φ = 0 for T symmetric and φ a rotation), so a
torque imposed on one wall is recovered on the other, and the wall shear
force of an inclined layer is its weight component, to solver tolerance
(``tests/test_wall_reaction.py``). On a wall with a Traction it gives the
imposed load plus the residual. Caveats: the nodes a wall shares with a
neighbouring velocity-prescribed boundary (a corner) count for both, so the
reactions of two walls meeting at a corner share the corner node's; for a
transient problem the inertia term is the backward difference of the last
step, ρ (v^{n+1} - v^n)/Δt, which is the step's own BDF1 formula and first
order in Δt after a BDF2 step (the BDF2 history before the step is not kept).
Periodic sides are no walls: :func:`diagnostics` skips them, and asking for
the load on one is an error.
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, get_args

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from .. import _compat as C
from ..options import check_choice
from .output import dissipation_field, inertial_number_field

if TYPE_CHECKING:
    from .problem import FlowProblem
    from .stepping import StepInfo

__all__ = [
    "NodalValues",
    "sample",
    "nodal_values",
    "velocity_pressure",
    "WallMethod",
    "WALL_METHODS",
    "boundary_force",
    "boundary_torque",
    "boundary_average",
    "average",
    "diagnostics",
    "history_arrays",
    "periodic_sides",
]

_FORMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: How a wall load is evaluated: the variational reaction of the residual, or the stress integral.
WallMethod = Literal["reaction", "stress"]
WALL_METHODS: tuple[str, ...] = get_args(WallMethod)


class NodalValues(NamedTuple):
    """A Function's values at its nodes: ``x`` (n, gdim) coordinates, ``values`` (n, *value_shape)."""

    x: np.ndarray
    values: np.ndarray


def sample(expr: Any, mesh: Any, degree: int = 0, name: str | None = None) -> fem.Function:
    """A UFL expression interpolated into a DG space of ``degree`` (0: cell values).

    Args:
        expr: a scalar, vector or tensor UFL expression (or Function).
        mesh: the dolfinx mesh.
        degree: DG degree (0 cell values, 1 linear in each cell).
        name: the Function's name.
    """
    V = C.functionspace(mesh, C.element("DG", mesh, degree, tuple(expr.ufl_shape)))
    f = fem.Function(V)
    f.interpolate(C.expression(expr, C.interpolation_points(V), mesh))
    if name is not None:
        f.name = name
    return f


def nodal_values(f: fem.Function, gather: bool = False) -> NodalValues:
    """The owned nodes of ``f``: coordinates and values as NumPy arrays.

    Every node is owned by one rank, so the ranks' arrays together hold each
    node once. With ``gather=True`` they are concatenated on rank 0 (the other
    ranks get empty arrays), in rank order.

    Args:
        f: a Function of a (collapsed) Lagrange or DG space; for a sub-function
            of a mixed space collapse it first (``flow.velocity()``,
            :func:`velocity_pressure`), for a UFL expression use :func:`sample`.
        gather: collect every rank's nodes on rank 0.
    """
    if not isinstance(f, fem.Function):
        raise TypeError(
            f"nodal_values: {type(f).__name__} is not a dolfinx Function; interpolate a UFL expression "
            "first with granular_fem.fem.fields.sample(expr, mesh)"
        )
    V = f.function_space
    shape = tuple(f.ufl_shape)
    bs = V.dofmap.index_map_bs
    if bs != int(np.prod(shape, dtype=int)):
        raise ValueError(
            f"nodal_values: {f.name!r} lives in a mixed or sub-space (block size {bs}, value shape {shape}); "
            "collapse it first (flow.velocity(), flow.pressure(), fields.velocity_pressure(flow))"
        )
    msh = V.mesh
    n_own = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:n_own, : msh.geometry.dim].copy()
    values = f.x.array.reshape(-1, bs)[:n_own].reshape((n_own, *shape)).copy()
    if not gather:
        return NodalValues(x, values)
    comm = msh.comm
    xs, vs = comm.gather(x, root=0), comm.gather(values, root=0)
    if comm.rank == 0:
        return NodalValues(np.concatenate(xs), np.concatenate(vs))
    return NodalValues(x[:0], values[:0])


def velocity_pressure(flow: FlowProblem) -> tuple[fem.Function, fem.Function]:
    """The current velocity and pressure of a steady or transient problem, as collapsed Functions."""
    out = []
    for i, name in ((0, "velocity"), (1, "pressure")):
        V, dofs = C.collapse(flow.W.sub(i))
        f = fem.Function(V)
        f.x.array[:] = flow.w.x.array[dofs]
        f.name = name
        out.append(f)
    return out[0], out[1]


def _cached(flow: FlowProblem, key: Hashable, make: Callable[[], Any]) -> Any:
    cache = _FORMS.setdefault(flow, {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


def _integral(flow: FlowProblem, key: Hashable, make: Callable[..., ufl.Form]) -> float:
    comm = flow.domain.comm
    form = _cached(flow, key, lambda: C.form(make()))
    return comm.allreduce(float(fem.assemble_scalar(form)), op=MPI.SUM)


def periodic_sides(flow: FlowProblem) -> tuple[str, ...]:
    """The names of a problem's periodic sides (slave, master), or () without periodicity."""
    constraint = getattr(flow, "constraint", None)
    return tuple(getattr(constraint, "sides", ())) if constraint is not None else ()


def _wall(flow: FlowProblem, name: str, method: WallMethod) -> None:
    """Refuse an unknown method, a boundary the mesh lacks, or a periodic side."""
    check_choice("wall load", "method", method, WallMethod)
    flow.domain.tag(name)  # a clear error if the boundary does not exist
    if name in periodic_sides(flow):
        raise ValueError(
            f"wall load: {name!r} is a periodic side of this problem, not a wall; the force across it is "
            "internal to the grains"
        )


def _centre(flow: FlowProblem, centre: Sequence[float] | None) -> np.ndarray:
    d = flow.domain.dim
    c = np.zeros(d) if centre is None else np.asarray(centre, dtype=float)
    if c.shape != (d,) or not np.all(np.isfinite(c)):
        raise ValueError(f"boundary_torque: centre = {centre!r} needs {d} finite coordinates")
    return c


class _Reaction:
    """The residual vector of ``flow.F`` and the walls' rigid-motion test vectors (see the module doc)."""

    def __init__(self, flow: FlowProblem) -> None:
        # a weak reference: this object is a value of _FORMS, whose key is the flow
        self._flow = weakref.ref(flow)
        self.form = C.form(flow.F)
        self.b = C.petsc_vec(flow.w).duplicate()
        self.b_own = self.b.duplicate()
        W = flow.W
        self.n_owned = W.dofmap.index_map.size_local * W.dofmap.index_map_bs
        self._own_loads: dict[str, object] = {}
        self._wall_dofs: dict[str | tuple[str, str], list] = {}

    @property
    def flow(self) -> FlowProblem:
        """The problem (alive: the caller holds it)."""
        flow = self._flow()
        assert flow is not None  # the caller holds the problem
        return flow

    def own_loads(self, name: str) -> Any:
        """The compiled load terms of ``flow.F`` on boundary ``name`` (Traction, NormalStress), or None."""
        if name not in self._own_loads:
            tag = self.flow.domain.tag(name)
            picked = [
                itg
                for itg in self.flow.F.integrals()
                if itg.integral_type() == "exterior_facet"
                and (itg.subdomain_id() == tag or itg.subdomain_id() == (tag,))
            ]
            self._own_loads[name] = C.form(ufl.Form(picked)) if picked else None
        return self._own_loads[name]

    def wall_dofs(self, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per velocity component j: (owned dofs of W on Γ, their coordinates)."""
        if name not in self._wall_dofs:
            flow = self.flow
            msh = flow.domain.mesh
            fdim = msh.topology.dim - 1
            msh.topology.create_connectivity(fdim, msh.topology.dim)
            facets = flow.domain.facets(name)
            out = []
            for j in range(flow.domain.dim):
                sub = flow.W.sub(0).sub(j)
                Vj = C.collapse(sub)[0]
                w_dofs, v_dofs = (np.asarray(a) for a in fem.locate_dofs_topological((sub, Vj), fdim, facets))
                own = w_dofs < self.n_owned
                X = Vj.tabulate_dof_coordinates()[v_dofs[own], : flow.domain.dim]
                out.append((w_dofs[own], X))
            self._wall_dofs[name] = out
        return self._wall_dofs[name]

    def residual(self, name: str) -> np.ndarray:
        """The owned entries of R(w; ·) without Γ's own loads, for the current state."""
        with _LastStepInertia(self.flow):
            C.assemble_vector(self.b, self.form)
        self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        loads = self.own_loads(name)
        if loads is not None:  # accumulated on the owners first: axpy acts on owned entries only
            C.assemble_vector(self.b_own, loads)
            self.b_own.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            self.b.axpy(-1.0, self.b_own)
        return self.b.getArray(readonly=True)

    def side_dofs(self, name: str) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """Per component j: the wall's owned dofs on the (slave, master) side; None without periodicity."""
        sides = periodic_sides(self.flow)
        if not sides:
            return None
        key = ("sides", name)
        if key not in self._wall_dofs:
            flow = self.flow
            fdim = flow.domain.mesh.topology.dim - 1
            out = []
            for j, (wall, _) in enumerate(self.wall_dofs(name)):
                sub = flow.W.sub(0).sub(j)
                Vj = C.collapse(sub)[0]
                on = [
                    np.intersect1d(
                        wall, fem.locate_dofs_topological((sub, Vj), fdim, flow.domain.facets(side))[0]
                    )
                    for side in sides
                ]
                out.append((on[0], on[1]))
            self._wall_dofs[key] = out
        return self._wall_dofs[key]

    def loads(self, name: str, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(force (d,), moment about ``centre``: (1,) in 2-D, (3,) in 3-D) of wall ``name`` on the grains.

        The moment is Σ_j R_j · φ(x_j) over the wall's velocity dofs, φ = e_k × (x - c).
        With periodic sides a wall node on the slave side and its image on the
        master side are one node of the periodic wall, whose reaction (the sum
        of the two) acts at their midpoint: the moment adds
        (e_k × τ)/2 · (Σ_slave R - Σ_master R), τ the translation from the slave
        to the master side (for a constant traction this is exactly ∫ (x - c) × t ds).
        """
        d = self.flow.domain.dim
        R = self.residual(name)
        dofs = self.wall_dofs(name)
        force = np.array([R[idx].sum() for idx, _ in dofs])
        r = [X - centre for _, X in dofs]  # r[j]: positions of the component-j dofs
        ks = (2,) if d == 2 else (0, 1, 2)
        moment = np.zeros(len(ks))
        for row, k in enumerate(ks):  # φ_k = e_k × r: (e_k × r)_j = ε_jkm r_m
            for j in range(d):
                for m in range(d):
                    eps = _levi_civita(j, k, m)
                    if eps:
                        moment[row] += eps * (R[dofs[j][0]] * r[j][:, m]).sum()
        sides = self.side_dofs(name)
        if sides is not None:
            constraint = self.flow.constraint
            assert constraint is not None  # side dofs exist only with a periodic constraint
            tau = np.zeros(3)
            tau[:d] = constraint.translation
            for row, k in enumerate(ks):
                e_k_cross_tau = np.cross(np.eye(3)[k], tau)
                for j, (slave, master) in enumerate(sides):
                    moment[row] += 0.5 * e_k_cross_tau[j] * (R[slave].sum() - R[master].sum())
        comm = self.flow.domain.comm
        return comm.allreduce(force, op=MPI.SUM), comm.allreduce(moment, op=MPI.SUM)


def _levi_civita(i: int, j: int, k: int) -> int:
    return (i - j) * (j - k) * (k - i) // 2


class _LastStepInertia:
    """Within the block, a transient problem's inertia is the backward difference of its last step.

    After a step is accepted, ``w_n`` holds the new state, so ``flow.F`` as it
    stands would see no acceleration; the block sets the BDF data to
    ρ (v - v_prev)/Δt_prev (``w_nm1`` holds the state before the step) and
    restores them after. A steady problem is left alone.
    """

    def __init__(self, flow: FlowProblem) -> None:
        self.flow = flow
        self.saved: tuple[np.ndarray, list[float], float] | None = None

    def __enter__(self) -> _LastStepInertia:
        f: Any = self.flow  # duck-typed: a transient problem's BDF data (w_n, w_nm1, a, dt)
        if not (hasattr(f, "w_n") and hasattr(f, "a")):
            return self
        self.saved = (f.w_n.x.array.copy(), [float(c.value) for c in f.a], float(f.dt.value))
        f.w_n.x.array[:] = f.w_nm1.x.array
        for c, value in zip(f.a, (1.0, -1.0, 0.0), strict=True):
            c.value = value
        dt_prev = getattr(f, "_dt_prev", None)
        if dt_prev is not None:
            f.dt.value = dt_prev
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        if self.saved is not None:
            f: Any = self.flow  # a transient problem (__enter__ saved its BDF data)
            w_n, a, dt = self.saved
            f.w_n.x.array[:] = w_n
            for c, value in zip(f.a, a, strict=True):
                c.value = value
            f.dt.value = dt
        return False


def _reaction(flow: FlowProblem) -> _Reaction:
    return _cached(flow, "reaction", lambda: _Reaction(flow))


def boundary_force(flow: FlowProblem, name: str, method: WallMethod = "reaction") -> np.ndarray:
    """F = ∫_Γ T n ds over boundary ``name``: the force of the wall on the grains (N/m in 2-D, N in 3-D).

    n is the outward normal of the grains' domain, so F is what the wall
    exerts on the grains; the grains push on the wall with -F.

    Args:
        flow: a SteadyFlow or TransientFlow.
        name: the wall (not a periodic side).
        method: "reaction" (default), the variational reaction R(w; e_i on Γ),
            which closes the discrete momentum balance; or "stress", the
            integral of the discrete stress (less accurate; module docstring).
    """
    _wall(flow, name, method)
    if method == "reaction":
        return _reaction(flow).loads(name, np.zeros(flow.domain.dim))[0]
    n = ufl.FacetNormal(flow.domain.mesh)
    t = ufl.dot(flow.stress, n)
    ds = flow.domain.ds(name)
    return np.array(
        [_integral(flow, ("force", name, i), lambda i=i: t[i] * ds) for i in range(flow.domain.dim)]
    )


def boundary_torque(
    flow: FlowProblem, name: str, centre: Sequence[float] | None = None, method: WallMethod = "reaction"
) -> float | np.ndarray:
    """M = ∫_Γ (x - c) × (T n) ds over boundary ``name``, about the point ``centre`` (default origin).

    In 2-D the z component (a float, N m/m); in 3-D the vector (N m). As for
    :func:`boundary_force`, the moment of the wall on the grains; ``method``
    "reaction" (default) is R(w; e_k × (x - c) on Γ), "stress" the stress integral.
    """
    _wall(flow, name, method)
    msh, d = flow.domain.mesh, flow.domain.dim
    c = _centre(flow, centre)
    if method == "reaction":
        moment = _reaction(flow).loads(name, c)[1]
        return float(moment[0]) if d == 2 else moment
    r = ufl.SpatialCoordinate(msh) - ufl.as_vector([float(ci) for ci in c])
    t = ufl.dot(flow.stress, ufl.FacetNormal(msh))
    ds = flow.domain.ds(name)
    key = ("torque", name, tuple(c))
    if d == 2:
        return _integral(flow, key, lambda: (r[0] * t[1] - r[1] * t[0]) * ds)
    moment = ufl.cross(r, t)
    return np.array([_integral(flow, (*key, i), lambda i=i: moment[i] * ds) for i in range(3)])


def boundary_average(flow: FlowProblem, name: str, expr: Any, key: Hashable | None = None) -> float:
    """The mean of the scalar UFL expression ``expr`` over boundary ``name``: ∫_Γ expr ds / ∫_Γ ds.

    The compiled form is cached under ``key`` (default: the expression's
    string), so call it with the same expression after every step at no
    recompilation cost.
    """
    flow.domain.tag(name)
    ds = flow.domain.ds(name)
    one = fem.Constant(flow.domain.mesh, C.ScalarType(1.0))
    area = _integral(flow, ("area", name), lambda: one * ds)
    return _integral(flow, ("average", name, key or str(expr)), lambda: expr * ds) / area


def average(flow: FlowProblem, expr: Any, key: Hashable | None = None) -> float:
    """The volume mean of the scalar UFL expression ``expr``: ∫ expr dx / ∫ dx (cached by ``key``)."""
    dx = ufl.dx(domain=flow.domain.mesh)
    one = fem.Constant(flow.domain.mesh, C.ScalarType(1.0))
    volume = _integral(flow, "volume", lambda: one * dx)
    return _integral(flow, ("mean", key or str(expr)), lambda: expr * dx) / volume


def _owned_extremes(
    flow: FlowProblem, key: Hashable, make_expr: Callable[[], Any], degree: int = 0
) -> tuple[float, float]:
    """(min, max) over the owned DG nodes of a sampled expression."""
    msh = flow.domain.mesh
    f, expr = _cached(
        flow,
        key,
        lambda: _sampler(make_expr(), msh, degree),
    )
    f.interpolate(expr)
    vals = f.x.array[: f.function_space.dofmap.index_map.size_local]
    comm = flow.domain.comm
    lo = comm.allreduce(float(vals.min(initial=np.inf)), op=MPI.MIN)
    hi = comm.allreduce(float(vals.max(initial=-np.inf)), op=MPI.MAX)
    return lo, hi


def _sampler(expr: Any, msh: Any, degree: int) -> tuple[fem.Function, Any]:
    V = C.functionspace(msh, C.element("DG", msh, degree, tuple(expr.ufl_shape)))
    return fem.Function(V), C.expression(expr, C.interpolation_points(V), msh)


def diagnostics(
    flow: FlowProblem,
    boundaries: Sequence[str] | None = None,
    centre: Sequence[float] | None = None,
    method: WallMethod = "reaction",
) -> dict:
    """Scalars of the current state, as a JSON-ready dict (the same on every rank).

    Keys: ``max_speed`` (m/s, at the velocity nodes), ``pressure_min``,
    ``pressure_max``, ``pressure_mean`` (Pa), ``inertial_number_max`` and
    ``inertial_number_mean`` (cell values, I = 0 where p <= p_min),
    ``dissipation_min`` (W/m³, cell values) and ``dissipation_total``
    (∫ T:D dx, W/m in 2-D), ``fabric_mean`` (the volume average of A, or None
    for spheres), ``volume``, ``t`` (transient only) and ``boundaries``:
    name -> {"force": ∫ T n ds, "torque": ∫ (x - c) × T n ds, "method": how
    they were evaluated} (see :func:`boundary_force`, :func:`boundary_torque`).

    Args:
        flow: a SteadyFlow or TransientFlow.
        boundaries: the boundary names to report (default all but the periodic sides).
        centre: the point torques are taken about (default the origin).
        method: "reaction" (default) or "stress", for the wall loads.
    """
    domain = flow.domain
    comm, d = domain.comm, domain.dim
    v, p = ufl.split(flow.w)
    dx = flow.dx  # the problem's quadrature degree: UFL's own estimate for I and T:D is far higher, and slow
    A = flow.fabric.A if flow.fabric is not None else None
    volume = _integral(flow, "volume", lambda: fem.Constant(domain.mesh, C.ScalarType(1.0)) * dx)
    V, vdofs = C.collapse(flow.W.sub(0))
    speed = np.linalg.norm(flow.w.x.array[vdofs].reshape(-1, d), axis=1)
    n_own = V.dofmap.index_map.size_local
    _, pdofs = C.collapse(flow.W.sub(1))
    Q = C.collapse(flow.W.sub(1))[0]
    p_own = flow.w.x.array[pdofs][: Q.dofmap.index_map.size_local]
    I_expr = inertial_number_field(flow.law, v, p, flow.delta, flow.p_min)
    D_expr = dissipation_field(flow.law, v, p, A, flow.delta, flow.p_min)
    out = {
        "max_speed": comm.allreduce(float(speed[:n_own].max(initial=0.0)), op=MPI.MAX),
        "pressure_min": comm.allreduce(float(p_own.min(initial=np.inf)), op=MPI.MIN),
        "pressure_max": comm.allreduce(float(p_own.max(initial=-np.inf)), op=MPI.MAX),
        "pressure_mean": _integral(flow, "p_mean", lambda: p * dx) / volume,
        "inertial_number_max": _owned_extremes(flow, "I_cells", lambda: I_expr)[1],
        "inertial_number_mean": _integral(flow, "I_mean", lambda: I_expr * dx) / volume,
        "dissipation_min": _owned_extremes(flow, "D_cells", lambda: D_expr)[0],
        "dissipation_total": _integral(flow, "D_total", lambda: D_expr * dx),
        "volume": volume,
        "fabric_mean": None,
    }
    if A is not None:
        out["fabric_mean"] = [
            [_integral(flow, ("A", i, j), lambda i=i, j=j: A[i, j] * dx) / volume for j in range(d)]
            for i in range(d)
        ]
    if hasattr(flow, "step_count"):  # a transient problem: its time t
        out["t"] = float(getattr(flow, "t", 0.0))
    sides = periodic_sides(flow)
    names = (
        [n for n in sorted(domain.boundaries) if n not in sides] if boundaries is None else list(boundaries)
    )
    out["boundaries"] = {}
    for name in names:
        _wall(flow, name, method)
        if method == "reaction":
            force, moment = _reaction(flow).loads(name, _centre(flow, centre))
            torque = moment[0] if d == 2 else moment
        else:
            force, torque = (
                boundary_force(flow, name, "stress"),
                boundary_torque(flow, name, centre, "stress"),
            )
        out["boundaries"][name] = {
            "force": np.asarray(force).tolist(),
            "torque": float(torque) if d == 2 else np.asarray(torque).tolist(),
            "method": method,
        }
    return out


def history_arrays(history: Sequence[StepInfo]) -> dict[str, np.ndarray]:
    """A transient run's history (``flow.history``, a list of StepInfo) as arrays, one per field.

    ``min_dissipation_at`` becomes an (n, d) array; the other fields 1-D arrays.
    """
    history = list(history)
    if not history:
        return {}
    out = {}
    for f in dataclasses.fields(history[0]):
        out[f.name] = np.array([getattr(s, f.name) for s in history], dtype=float)
    return out

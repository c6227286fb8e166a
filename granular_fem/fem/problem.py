"""The flow-problem core shared by steady and transient problems.

:class:`FlowProblem` owns what every incompressible granular flow problem
has: the Taylor-Hood space W = P_k^d × P_{k-1}, the state w = (v, p), the
constants (δ, p_min, ρ), the fabric field, the boundary data, the Cauchy
stress T, the residual as an explicit sum of the named terms of
:mod:`granular_fem.fem.forms`, the preconditioner of the iterative solver, the
SNES solver (the one place that honours ``SolverOptions.linear_solver``), the
initial state, velocity and pressure access, and one cache of compiled
diagnostic integrals.

Subclasses say only what differs: :class:`~granular_fem.fem.steady.SteadyFlow`
(the fabric fixed point, continuation in δ) and
:class:`~granular_fem.fem.transient.TransientFlow` (the BDF history, the
coupled step, ``run()``), through four hooks: :meth:`FlowProblem._history`
(extra states), :meth:`FlowProblem._history_states` (those that
:meth:`FlowProblem.set_initial` sets with w), :meth:`FlowProblem._fabric_rate_velocity`
(the velocity whose gradient drives the fabric) and :meth:`FlowProblem._extra_terms`
(inertia, convection).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..fabric import FabricModel
from ..material import Material
from ..n1_stress import AnyStressLaw
from ..shape import GrainShape
from ..validate import fabric as valid_fabric
from . import forms
from .boundary import build_boundary_data
from .checks import check_problem
from .domain import Domain
from .fabric_field import FabricField
from .periodic import PeriodicConstraint
from .solver import NonlinearSolver, iterative_setup

__all__ = ["FlowProblem", "LinearSolver", "SolverOptions", "collapsed"]

LinearSolver = Literal["direct", "iterative"]
FabricSolver = Literal["local", "pseudo_time"]


@dataclass(frozen=True)
class SolverOptions:
    """How a flow problem is discretised and solved (steady and transient alike).

    Attributes:
        degree: velocity degree k (pressure k - 1); 2 is Taylor-Hood P2/P1.
        linear_solver: "direct" (MUMPS LU) or "iterative" (FGMRES with a
            Schur-complement fieldsplit: AMG on velocity, viscosity-scaled
            pressure mass matrix).
        petsc_options: extra PETSc options (without prefix), merged last.
        prefix: PETSc options prefix; default a unique one per problem.
        p_min: floor of the pressure the law sees (Pa), see forms.positive_pressure.
        continuation_factor: ratio between successive δ in continuation.
        continuation_start: first δ of the continuation (1/s); default 10⁴ δ.
        fabric_degree: 0 or 1, the DG degree of the fabric field.
        fabric_tol: fixed-point tolerance on max |ΔA|.
        fabric_max_it: fixed-point iteration limit.
        fabric_solver: the steady fabric: "local" (A = A_ss(L) at every node,
            a fixed point; exact in plane shear) or "pseudo_time" (the coupled
            transient problem marched to steady state, defined where |D| → 0;
            granular_fem.fem.pseudo_time).
        quadrature_degree: quadrature degree of the nonlinear forms; default
            2k (UFL's own estimate for the μ(I) law is far higher and costly).
    """

    degree: int = 2
    linear_solver: LinearSolver = "direct"
    petsc_options: Mapping[str, object] | None = None
    prefix: str | None = None
    p_min: float = 1e-12
    continuation_factor: float = 10.0
    continuation_start: float | None = None
    fabric_degree: int = 1
    fabric_tol: float = 1e-9
    fabric_max_it: int = 40
    fabric_solver: FabricSolver = "local"
    quadrature_degree: int | None = None

    def __post_init__(self) -> None:
        if self.degree < 2:
            raise ValueError(
                f"SolverOptions: degree = {self.degree!r}; Taylor-Hood needs a velocity degree >= 2"
            )
        if self.linear_solver not in get_args(LinearSolver):
            raise ValueError(
                f"SolverOptions: linear_solver = {self.linear_solver!r}; use 'direct' or 'iterative'"
            )
        if not self.continuation_factor > 1:
            raise ValueError("SolverOptions: continuation_factor must be > 1")
        if self.fabric_solver not in get_args(FabricSolver):
            raise ValueError(
                f"SolverOptions: fabric_solver = {self.fabric_solver!r}; use 'local' or 'pseudo_time'"
            )
        if self.fabric_degree not in (0, 1):
            raise ValueError(f"SolverOptions: fabric_degree = {self.fabric_degree!r}; use 0 or 1")


def collapsed(w: fem.Function, i: int, name: str) -> fem.Function:
    """Sub-function ``i`` of a mixed Function, as a collapsed copy named ``name``."""
    V, vmap = C.collapse(w.function_space.sub(i))
    f = fem.Function(V)
    f.x.array[:] = w.x.array[vmap]
    f.name = name
    return f


class FlowProblem:
    """Incompressible flow with the anisotropic μ(I) stress: what steady and transient share.

    Args:
        domain: mesh with named boundaries.
        law: the material (:class:`~granular_fem.material.Material`: stress law and
            fabric model), or a stress law alone with ``shape`` or ``fabric``.
        conditions: boundary conditions (Velocity, Traction, NormalStress, FreeSlip).
        shape: grain shape, for a stress law given alone: Nadler's fabric equation
            with the shape's λ, ψ; None or a sphere (with an isotropic law)
            carries no fabric.
        fabric: the fabric model, for a stress law given alone (instead of shape).
        body_force: g, body force per unit mass (vector, m/s²); None for none.
        density: bulk density ρ (kg/m³) in the inertia and body-force terms;
            default ``law.rho_s``.
        options: discretisation and solver options.
        periodic: optional (slave, master, translation): the slave boundary's
            fields equal the master's at x + translation (e.g.
            ("right", "left", (-length, 0))).
    """

    #: the class name used in messages
    kind = "FlowProblem"

    def __init__(
        self,
        domain: Domain,
        law: AnyStressLaw | Material,
        conditions: Sequence,
        *,
        shape: GrainShape | None = None,
        fabric: FabricModel | None = None,
        body_force: Sequence[float] | None = None,
        density: float | None = None,
        options: SolverOptions | None = None,
        periodic: tuple[str, str, Sequence[float]] | None = None,
    ) -> None:
        options = options or SolverOptions()
        material = _material(self.kind, law, shape, fabric)
        law = material.law
        check_problem(domain, law, conditions, periodic, body_force)
        law.check_dimension(domain.dim)
        self.material = material
        self.fabric_model = material.fabric
        rho_value = law.rho_s if density is None else density
        if not np.isfinite(rho_value) or rho_value <= 0:
            raise ValueError(f"{self.kind}: density = {rho_value!r} must be positive")
        self.domain, self.law, self.shape, self.options = domain, law, shape, options
        self.conditions = tuple(conditions)
        #: the arguments a twin of this problem is built with (the pseudo-time march's)
        self.body_force, self.density, self.periodic = body_force, density, periodic
        msh, d, k = domain.mesh, domain.dim, options.degree
        self.W = C.functionspace(
            msh, C.mixed_element([C.element("Lagrange", msh, k, (d,)), C.element("Lagrange", msh, k - 1)])
        )
        self.w = fem.Function(self.W)
        self._history()
        v, p = ufl.split(self.w)
        w_test, q = ufl.TestFunctions(self.W)
        self.delta = fem.Constant(msh, C.ScalarType(law.delta))
        self.p_min = fem.Constant(msh, C.ScalarType(options.p_min))
        self.rho = fem.Constant(msh, C.ScalarType(rho_value))
        self.dx = ufl.dx(domain=msh, metadata={"quadrature_degree": options.quadrature_degree or 2 * k})

        self.has_fabric = law.needs_fabric
        self.fabric: FabricField | None = None
        A = None
        if self.has_fabric:
            self.fabric = FabricField(msh, options.fabric_degree)
            self.fabric.bind_velocity(self._fabric_rate_velocity(v))
            A = self.fabric.A

        self.boundary = build_boundary_data(domain, self.W, conditions, w_test)
        self.stress = forms.cauchy_stress(law, v, p, A, self.delta, self.p_min)
        self.terms = self._residual_terms(v, p, w_test, q, body_force)
        self.F = _sum(self.terms)

        self.constraint = None
        if periodic is not None:
            slave, master, shift = periodic
            self.constraint = PeriodicConstraint(
                domain, self.W, slave, master, shift, self.boundary.dirichlet
            )
        self.solver = self._create_solver()
        self._integral_cache: dict[tuple, tuple] = {}

    # -- hooks for the subclasses ----------------------------------------------
    def _history(self) -> None:
        """Create the states besides w that the residual needs (none in a steady problem)."""

    def _history_states(self) -> tuple[fem.Function, ...]:
        """The states that :meth:`set_initial` sets equal to w (none in a steady problem)."""
        return ()

    def _fabric_rate_velocity(self, v: Any) -> Any:
        """The velocity whose gradient drives the fabric (v itself in a steady problem)."""
        return v

    def _extra_terms(self, v: Any, w_test: Any) -> dict[str, ufl.Form]:
        """Residual terms besides stress, incompressibility, body force and traction."""
        return {}

    # -- the residual and the solver -------------------------------------------
    def _residual_terms(
        self, v: Any, p: Any, w_test: Any, q: Any, body_force: Sequence[float] | None
    ) -> dict[str, ufl.Form]:
        """F = inertia + stress_work + incompressibility + convection - body force - traction."""
        extra = dict(self._extra_terms(v, w_test))
        terms = {"inertia": extra.pop("inertia")} if "inertia" in extra else {}
        terms["stress_work"] = forms.stress_work(self.stress, w_test, self.dx)
        terms["incompressibility"] = forms.incompressibility(v, q, self.dx)
        terms.update(extra)
        if body_force is not None:
            g = fem.Constant(self.domain.mesh, np.asarray(body_force, dtype=C.ScalarType))
            terms["body_force"] = -forms.body_force_work(self.rho, g, w_test, self.dx)
        if self.boundary.traction != 0:
            terms["traction"] = -self.boundary.traction
        return terms

    def _create_solver(self) -> NonlinearSolver:
        """SNES on F with the options of ``options.linear_solver`` (the same for every problem kind).

        "iterative": :func:`~granular_fem.fem.solver.iterative_setup` (FGMRES, a
        Schur-complement fieldsplit, GAMG on the node-blocked velocity with the
        rigid-body modes as near null space), for steady and transient alike.
        """
        options = self.options
        setup = None
        if options.linear_solver == "iterative":
            setup = iterative_setup(self.W, self.F, self.w, self.delta, self.p_min, self.law, self.dx)
        solver_opts = dict(setup.petsc_options) if setup is not None else {}
        solver_opts.update(options.petsc_options or {})
        return NonlinearSolver(
            self.F,
            self.w,
            self.boundary.dirichlet,
            prefix=options.prefix,
            options=solver_opts,
            constraint=self.constraint,
            iterative=setup,
        )

    # -- initial state -----------------------------------------------------------
    def set_initial(
        self,
        velocity: Callable | None = None,
        pressure: float | Callable | None = None,
        fabric: np.ndarray | None = None,
    ) -> None:
        """Set the initial state: a steady problem's initial guess, a transient one's BDF history too.

        Args:
            velocity: callable x -> (d, n) array.
            pressure: a number or a callable x -> (n,) array.
            fabric: (n, d, d) at the DG nodes, or one (d, d) for all.
        """
        if velocity is not None:
            V, vmap = C.collapse(self.W.sub(0))
            f = fem.Function(V)
            f.interpolate(velocity)
            self.w.x.array[vmap] = f.x.array
        if pressure is not None:
            Q, pmap = C.collapse(self.W.sub(1))
            if callable(pressure):
                f = fem.Function(Q)
                f.interpolate(pressure)
                self.w.x.array[pmap] = f.x.array
            else:
                self.w.x.array[pmap] = pressure
        self.w.x.scatter_forward()
        if fabric is not None:
            if not self.has_fabric:
                raise ValueError("set_initial: this problem carries no fabric (isotropic law)")
            try:
                A, error = valid_fabric("set_initial", fabric, self.domain.dim), ""
            except ValueError as exc:  # raised on every rank, not only where the array is bad
                A, error = None, str(exc)
            errors = [e for e in self.domain.comm.allgather(error) if e]
            if errors:
                raise ValueError(errors[0])
            assert A is not None and self.fabric is not None  # valid on every rank; has_fabric
            if A.ndim == 2:
                A = np.broadcast_to(A, (self.fabric.num_nodes, *A.shape))
            self.fabric.set(A)
        if not np.all(np.isfinite(self.w.x.array)):
            raise ValueError("set_initial: the initial velocity/pressure has NaN or Inf entries")
        for state in self._history_states():
            state.x.array[:] = self.w.x.array

    # -- fields ------------------------------------------------------------------
    def velocity(self) -> fem.Function:
        """The current velocity (a collapsed copy, named "velocity")."""
        return collapsed(self.w, 0, "velocity")

    def pressure(self) -> fem.Function:
        """The current pressure (a collapsed copy, named "pressure")."""
        return collapsed(self.w, 1, "pressure")

    def stress_function(self, degree: int | None = None) -> fem.Function:
        """T (Cauchy stress) interpolated into a DG tensor space (default degree k - 1)."""
        msh, d = self.domain.mesh, self.domain.dim
        S = C.functionspace(
            msh, C.element("DG", msh, self.options.degree - 1 if degree is None else degree, (d, d))
        )
        Tf = fem.Function(S)
        Tf.interpolate(C.expression(self.stress, C.interpolation_points(S), msh))
        Tf.name = "stress"
        return Tf

    # -- diagnostic integrals (one cache) ---------------------------------------
    def integrals(self, key: tuple, make: Callable[[], tuple]) -> tuple[float, list]:
        """The compiled forms of a diagnostic integral, compiled on the first call only.

        ``make()`` returns (measure of the region, integrands...); the size of
        the region is assembled once (the mesh does not move), the integrands
        are kept compiled and re-assembled with the current fields on every call.
        Returns (size of the region, compiled forms).
        """
        cached = self._integral_cache.get(key)
        if cached is None:
            comm = self.domain.comm
            measure, *integrands = make()
            one = fem.Constant(self.domain.mesh, C.ScalarType(1.0))
            size = comm.allreduce(fem.assemble_scalar(C.form(one * measure)), op=MPI.SUM)
            cached = (size, [C.form(f * measure) for f in integrands])
            self._integral_cache[key] = cached
        return cached

    def integrate(self, key: tuple, make: Callable[[], tuple]) -> np.ndarray:
        """The integrals of :meth:`integrals` with the current fields (summed over ranks)."""
        _, compiled = self.integrals(key, make)
        local = np.array([fem.assemble_scalar(f) for f in compiled], dtype=float)
        return self.domain.comm.allreduce(local, op=MPI.SUM)

    def _mean(self, key: tuple, make: Callable[[], tuple]) -> np.ndarray:
        size, _ = self.integrals(key, make)
        return self.integrate(key, make) / size

    def boundary_traction(self, name: str) -> np.ndarray:
        """Mean traction T n over boundary ``name`` (Pa), from the stress field."""

        def make() -> tuple:
            t = ufl.dot(self.stress, ufl.FacetNormal(self.domain.mesh))
            return (self.domain.ds(name), *(t[i] for i in range(self.domain.dim)))

        return self._mean(("traction", name), make)

    def mean_stress(self) -> np.ndarray:
        """Volume average of the Cauchy stress (d, d)."""
        d = self.domain.dim
        return self._mean(
            ("stress",), lambda: (self.dx, *(self.stress[i, j] for i in range(d) for j in range(d)))
        ).reshape(d, d)

    def mean_fabric(self) -> np.ndarray:
        """Volume average of the fabric A (d, d); 1/d for a problem without fabric."""
        d = self.domain.dim
        if not self.has_fabric:
            return np.eye(d) / d
        assert self.fabric is not None  # has_fabric
        A = self.fabric.A
        dx = ufl.dx(domain=self.domain.mesh)
        return self._mean(("fabric",), lambda: (dx, *(A[i, j] for i in range(d) for j in range(d)))).reshape(
            d, d
        )


def _material(
    kind: str, law: AnyStressLaw | Material, shape: GrainShape | None, fabric: FabricModel | None
) -> Material[AnyStressLaw]:
    """The problem's material from a Material, or from a stress law with a shape or a fabric model."""
    if isinstance(law, Material):
        if shape is not None or fabric is not None:
            raise ValueError(
                f"{kind}: a Material carries its fabric model; pass no shape= or fabric= with it"
            )
        return law
    if shape is not None and fabric is not None:
        raise ValueError(f"{kind}: pass shape= or fabric=, not both")
    try:
        return Material(law, fabric) if fabric is not None else Material.of_shape(law, shape)
    except ValueError as exc:
        raise ValueError(f"{kind}: {exc}".replace("Material: ", "")) from None


def _sum(terms: Mapping[str, ufl.Form]) -> ufl.Form:
    """The residual as the sum of its named terms, in their order."""
    values = list(terms.values())
    total = values[0]
    for term in values[1:]:
        total = total + term
    return total

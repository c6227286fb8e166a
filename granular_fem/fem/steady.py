"""Steady incompressible flow with the anisotropic μ(I) stress, on any mesh.

Unknowns: velocity v (Lagrange degree k, vector) and pressure p (degree
k - 1): Taylor-Hood P2/P1 by default. The residual is the explicit sum of the
terms of :mod:`granular_fem.fem.forms`, the Jacobian ``ufl.derivative`` of it,
solved by PETSc SNES (Newton with backtracking line search).

Fabric in steady problems is the *local-equilibrium* fabric: at every node
of a DG tensor space, A = A_ss(L), the steady solution of Nadler's equation
for the local velocity gradient (the core's direct solve). It is coupled to
the momentum solve by a fixed point (Picard) iteration: solve momentum with
A frozen, recompute A_ss from the new L, repeat until A changes by less than
``fabric_tol``. Why a fixed point rather than Newton on the coupled system:
A_ss(L) is the root of a pointwise nonlinear system, not a UFL expression,
so a consistent Jacobian would need dA_ss/dL by the implicit-function
theorem at every node; the stress depends on A only through bounded,
rate-independent terms, so the fixed point contracts quickly (a few outer
iterations to 1e-8 in the verification cases).

Where the local-equilibrium fabric is the steady fabric, and where it is not:
A_ss(L) solves Nadler's equation with the material derivative replaced by
∂A/∂t = 0, i.e. it drops the transport (v·∇)A. That is exact in rectilinear
flows (plane shear, the sheared layer and box, Bagnold and Poiseuille-type
flows), where A is constant along streamlines. In curved steady flows it is
not: in annular Couette flow the Cartesian components of the fabric rotate
along the circular streamlines, (v·∇)A ≠ 0, and A_ss(L) attributes the flow's
rotation to spin that transport would cancel; the fixed point then does not
settle (observed in the annular cell: max |ΔA| oscillating between 0.2 and
0.8). Use :class:`~granular_fem.fem.transient.TransientFlow` with
``TimeStepping(advect_fabric=True)`` run to steady state there (the obstacle
channel scene does so).

Continuation in δ: if Newton fails at the target δ, it is solved for a
sequence δ_0 > δ_1 > ... > δ (factor ``continuation_factor``), each from the
previous solution, and the failure is raised only if that fails too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..fabric import steady_fabric
from ..shape import GrainShape
from ..stress import StressLaw
from . import forms
from .boundary import build_boundary_data
from .domain import Domain
from .fabric_field import FabricField
from .periodic import PeriodicConstraint
from .solver import NonlinearSolver, SolveError, iterative_setup

__all__ = ["SolverOptions", "SteadyFlow", "SteadyResult"]


@dataclass(frozen=True)
class SolverOptions:
    """How a flow problem is discretised and solved.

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
        quadrature_degree: quadrature degree of the nonlinear forms; default
            2k (UFL's own estimate for the μ(I) law is far higher and costly).
    """

    degree: int = 2
    linear_solver: str = "direct"
    petsc_options: Mapping[str, object] | None = None
    prefix: str | None = None
    p_min: float = 1e-12
    continuation_factor: float = 10.0
    continuation_start: float | None = None
    fabric_degree: int = 1
    fabric_tol: float = 1e-9
    fabric_max_it: int = 40
    quadrature_degree: int | None = None

    def __post_init__(self) -> None:
        if self.degree < 2:
            raise ValueError(
                f"SolverOptions: degree = {self.degree!r}; Taylor-Hood needs a velocity degree >= 2"
            )
        if self.linear_solver not in ("direct", "iterative"):
            raise ValueError(
                f"SolverOptions: linear_solver = {self.linear_solver!r}; use 'direct' or 'iterative'"
            )
        if not self.continuation_factor > 1:
            raise ValueError("SolverOptions: continuation_factor must be > 1")
        if self.fabric_degree not in (0, 1):
            raise ValueError(f"SolverOptions: fabric_degree = {self.fabric_degree!r}; use 0 or 1")


@dataclass
class SteadyResult:
    """What a steady solve returns.

    Attributes:
        velocity: v (collapsed Function, name "velocity").
        pressure: p (collapsed Function, name "pressure").
        fabric: A (DG tensor Function) or None for spheres.
        newton_iterations: Newton iterations of each momentum solve.
        fabric_iterations: fixed-point iterations (0 without fabric).
        fabric_change: max |ΔA| at the last fixed-point iteration.
        delta_path: the δ values solved for (one value without continuation).
    """

    velocity: fem.Function
    pressure: fem.Function
    fabric: fem.Function | None
    newton_iterations: list[int] = field(default_factory=list)
    fabric_iterations: int = 0
    fabric_change: float = 0.0
    delta_path: list[float] = field(default_factory=list)


def _owned_global_dofs(W, sub_index: int) -> np.ndarray:
    """Global indices of the owned dofs of sub-space ``sub_index`` of a mixed space."""
    _, local = C.collapse(W.sub(sub_index))
    local = np.asarray(local, dtype=np.int64)
    im, bs = W.dofmap.index_map, W.dofmap.index_map_bs
    owned = local[local < im.size_local * bs]
    return np.sort(owned + im.local_range[0] * bs).astype(np.int32)


class SteadyFlow:
    """A steady flow problem: domain, law, boundary conditions, body force.

    Args:
        domain: mesh with named boundaries.
        law: the stress law (core :class:`~granular_fem.stress.StressLaw`).
        conditions: boundary conditions (Velocity, Traction, NormalStress, FreeSlip).
        shape: grain shape; None or a sphere (with an isotropic law) carries no fabric.
        body_force: g, body force per unit mass (vector, m/s²); None for none.
        density: bulk density ρ (kg/m³) multiplying g; default law.rho_s.
        options: discretisation and solver options.
        periodic: optional (slave, master, translation): the slave boundary's
            fields equal the master's at x + translation (e.g.
            ("right", "left", (-length, 0))).
    """

    def __init__(
        self,
        domain: Domain,
        law: StressLaw,
        conditions: Sequence,
        shape: GrainShape | None = None,
        body_force: Sequence[float] | None = None,
        density: float | None = None,
        options: SolverOptions | None = None,
        periodic: tuple[str, str, Sequence[float]] | None = None,
    ):
        options = options or SolverOptions()
        law.check_dimension(domain.dim)
        self.domain, self.law, self.shape, self.options = domain, law, shape, options
        msh = domain.mesh
        d = domain.dim
        if law.needs_fabric and (shape is None or shape.is_sphere):
            raise ValueError(
                "SteadyFlow: the law is anisotropic (eta or nu != 0) but no elongated grain shape was "
                "given; pass shape=GrainShape(r_g) or use StressLaw.isotropic for spheres"
            )
        self.has_fabric = law.needs_fabric
        k = options.degree
        Pv = C.element("Lagrange", msh, k, (d,))
        Pp = C.element("Lagrange", msh, k - 1)
        self.W = C.functionspace(msh, C.mixed_element([Pv, Pp]))
        self.w = fem.Function(self.W)
        v, p = ufl.split(self.w)
        w_test, q = ufl.TestFunctions(self.W)
        self.delta = fem.Constant(msh, C.ScalarType(law.delta))
        self.p_min = fem.Constant(msh, C.ScalarType(options.p_min))

        self.fabric = None
        A = None
        if self.has_fabric:
            self.fabric = FabricField(msh, options.fabric_degree)
            self.fabric.bind_velocity(v)
            A = self.fabric.A

        self.boundary = build_boundary_data(domain, self.W, conditions, w_test)
        qdeg = options.quadrature_degree or 2 * k
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": qdeg})
        self.dx = dx
        T = forms.cauchy_stress(law, v, p, A, self.delta, self.p_min)
        self.stress = T
        F = forms.stress_work(T, w_test, dx) + forms.incompressibility(v, q, dx)
        if body_force is not None:
            g = fem.Constant(msh, np.asarray(body_force, dtype=C.ScalarType))
            rho = fem.Constant(msh, C.ScalarType(law.rho_s if density is None else density))
            F = F - forms.body_force_work(rho, g, w_test, dx)
        if self.boundary.traction != 0:
            F = F - self.boundary.traction
        self.F = F

        setup = None
        if options.linear_solver == "iterative":
            setup = iterative_setup(self.W, F, self.w, self.delta, self.p_min, law, dx)
        solver_opts = dict(setup.petsc_options) if setup is not None else {}
        solver_opts.update(options.petsc_options or {})
        self.constraint = None
        if periodic is not None:
            slave, master, shift = periodic
            self.constraint = PeriodicConstraint(
                domain, self.W, slave, master, shift, self.boundary.dirichlet
            )
        self.solver = NonlinearSolver(
            F,
            self.w,
            self.boundary.dirichlet,
            prefix=options.prefix,
            options=solver_opts,
            constraint=self.constraint,
            iterative=setup,
        )

        self._default_pressure(conditions)

    def _default_pressure(self, conditions) -> None:
        """Start from the largest confining stress of the conditions, if any.

        At p = 0 the law has no stiffness (τ ∝ p), so Newton's first Jacobian
        would be singular; a uniform p = max P_wall is the natural first guess.
        """
        from .boundary import NormalStress

        P = [c.P for c in conditions if isinstance(c, NormalStress)]
        if P:
            self.set_initial(pressure=max(P))

    # -- initial state -------------------------------------------------------
    def set_initial(self, velocity=None, pressure: float | None = None) -> None:
        """Initial guess: a callable x -> (d, n) velocity and/or a uniform pressure."""
        if velocity is not None:
            V, vmap = C.collapse(self.W.sub(0))
            f = fem.Function(V)
            f.interpolate(velocity)
            self.w.x.array[vmap] = f.x.array
        if pressure is not None:
            _, pmap = C.collapse(self.W.sub(1))
            self.w.x.array[pmap] = pressure
        self.w.x.scatter_forward()

    # -- solves --------------------------------------------------------------
    def _solve_momentum(self, result: SteadyResult) -> None:
        target = float(self.law.delta)
        backup = self.w.x.array.copy()
        try:
            result.newton_iterations.append(self.solver.solve())
            result.delta_path.append(target)
            return
        except SolveError as first:
            failure = first
        self.w.x.array[:] = backup
        self.w.x.scatter_forward()
        delta = self.options.continuation_start or 1e4 * target
        path = []
        while True:
            self.delta.value = delta
            try:
                result.newton_iterations.append(self.solver.solve())
            except SolveError as exc:
                self.delta.value = target
                raise SolveError(
                    f"steady solve failed at delta = {target:g} ({failure}), and continuation from "
                    f"delta = {path[0] if path else delta:g} failed at delta = {delta:g}: {exc}",
                    exc.reason,
                    exc.iterations,
                    exc.residual,
                ) from exc
            path.append(delta)
            if delta <= target:
                break
            delta = delta / self.options.continuation_factor
            if delta < target * (1 + 1e-9):
                delta = target
        result.delta_path.extend(path)

    def solve(self) -> SteadyResult:
        """Solve the steady problem (with the fabric fixed point if grains are elongated)."""
        V, vmap = C.collapse(self.W.sub(0))
        Q, pmap = C.collapse(self.W.sub(1))
        result = SteadyResult(fem.Function(V), fem.Function(Q), None)
        comm = self.domain.comm
        if not self.has_fabric:
            self._solve_momentum(result)
        else:
            lam, psi = self.shape.lam, self.shape.psi
            for it in range(1, self.options.fabric_max_it + 1):
                self._solve_momentum(result)
                A_old = self.fabric.values()
                A_new = steady_fabric(self.fabric.velocity_gradient(), lam, psi)
                n_own = self.fabric.num_owned
                change = float(np.max(np.abs(A_new - A_old)[:n_own], initial=0.0))
                change = comm.allreduce(change, op=MPI.MAX)
                self.fabric.set(A_new)
                result.fabric_iterations, result.fabric_change = it, change
                if change < self.options.fabric_tol:
                    # one last momentum solve with the converged fabric
                    self._solve_momentum(result)
                    break
            else:
                raise SolveError(
                    f"the fabric fixed point did not converge in {self.options.fabric_max_it} iterations "
                    f"(last max |dA| = {change:.3e} > fabric_tol = {self.options.fabric_tol:g}); if the "
                    "streamlines are curved, the local-equilibrium fabric A_ss(L) is not the steady fabric "
                    "(it drops the transport (v·grad)A): run TransientFlow with advect_fabric=True to "
                    "steady state instead (see this module's docstring)"
                )
            result.fabric = self.fabric.A
        result.velocity.x.array[:] = self.w.x.array[vmap]
        result.pressure.x.array[:] = self.w.x.array[pmap]
        result.velocity.name, result.pressure.name = "velocity", "pressure"
        self.check_pressure(result)
        return result

    def check_pressure(self, result: SteadyResult, rtol: float = 1e-3) -> float:
        """Minimum nodal pressure; raise where the grains would be in tension.

        μ(I) needs p > 0 (I = γ̇ d_g sqrt(ρ_s/p)). A free surface has p → 0, where
        the discrete p may dip slightly below zero (-7e-5 max|p| in the Bagnold
        case on 4 cells), so that is allowed; a pressure below -rtol max|p| means the
        converged state has the grains pulled apart, which the law cannot
        describe (the forms saw p₊ = max(p, p_min) there): that is an error.
        Called by :meth:`solve`.
        """
        comm = self.domain.comm
        arr = result.pressure.x.array
        pmin = comm.allreduce(arr.min(initial=np.inf), op=MPI.MIN)
        pmax = comm.allreduce(np.abs(arr).max(initial=0.0), op=MPI.MAX)
        if pmin < -rtol * max(pmax, 1e-300):
            X = result.pressure.function_space.tabulate_dof_coordinates()
            local = (arr.min(initial=np.inf), tuple(X[int(np.argmin(arr))]) if arr.size else ())
            _, where = min(comm.allgather(local), key=lambda x: x[0])
            raise SolveError(
                f"the steady solution has p = {pmin:.3e} < 0 (at x = {np.round(where, 4).tolist()}): "
                "the grains would be in tension, where μ(I) needs p > 0; check the confining "
                "stress, the traction signs or the body force direction"
            )
        return pmin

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

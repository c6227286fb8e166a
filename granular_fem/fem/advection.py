"""Upwind discontinuous-Galerkin advection of the fabric field.

The fabric equation (``MODEL.md`` section 4, thesis eq. 2.9) is::

    ∂A/∂t + (v·∇)A = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/d)

:mod:`granular_fem.fabric` integrates its right-hand side pointwise; this
module adds the transport ``∂A/∂t + v·∇A = 0`` (each component of A is carried
by the same scalar equation), and :mod:`granular_fem.fem.splitting` composes
the two (:func:`strang_step`, :func:`lie_step`, re-exported here).

Space discretisation
--------------------
A is in the DG0/DG1 tensor space of :class:`~granular_fem.fem.fabric_field.FabricField`;
the transport operator K and the inflow load f are the upwind DG forms of
:mod:`granular_fem.fem.upwind` (:func:`transport_form`, :func:`inflow_form`,
re-exported here), which keep a uniform fabric uniform and ``tr A = 1`` to the
accuracy of the linear solves.

Components are solved with one scalar DG matrix, not with the d x d tensor
space: every component obeys the same equation, so one matrix (d² times
fewer unknowns, d⁴ times fewer non-zeros than the blocked tensor matrix) is
assembled and factorised once per velocity and step size, and only the
d(d+1)/2 independent components of the symmetric A are solved (3 in 2-D, 6
in 3-D). With the default direct solver they go through one
multi-right-hand-side triangular solve (MatMatSolve) per stage.
:data:`ITERATIVE_OPTIONS` (GMRES with block Jacobi/ILU(0)) needs no
factorisation, for a velocity that changes every step and for large 3-D
meshes (costs measured: ``docs/validation.md``, "The fabric transport's
linear solves").

Time discretisation (one-step methods, so that the step can be split)
----------------------------------------------------------------------
With M the DG mass matrix and ``M a' = f - K a``:

``"bdf1"`` implicit Euler, order 1, L-stable:
    (M + Δt K) a¹ = M a⁰ + Δt f(t + Δt).
``"cn"`` Crank-Nicolson, order 2, A-stable (no damping of grid-scale modes at
    large Courant numbers), one solve per component:
    (M + Δt/2 K) a¹ = (M - Δt/2 K) a⁰ + Δt/2 (f(t) + f(t + Δt)).
``"sdirk2"`` Alexander's two-stage SDIRK (γ = 1 - 1/√2), order 2, L-stable,
    two solves per component with the one matrix M + γ Δt K (the default)::

        (M + γΔt K) Y = M a⁰ + γΔt f(t + γΔt)
        (M + γΔt K) a¹ = M (a⁰ + (1-γ)/γ (Y - a⁰)) + γΔt f(t + Δt)

BDF2 is not offered: a multistep history is invalidated by the pointwise
source step between two transport steps of a splitting.

Invariants after a transport step
---------------------------------
* tr A = 1: measured (``trace_defect`` = max |tr A - 1|, a check of the claim
  above), then removed by dividing A by its trace; a defect above
  ``trace_tol`` raises :class:`AdvectionError` (an inflow fabric without unit
  trace, or an inaccurate iterative solve).
* A ⪰ 0: DG transport of a PSD field is not positivity preserving; near
  sharp, nearly singular fabric it undershoots. With ``psd="project"`` (the
  default) every node whose smallest eigenvalue is below ``-PSD_TOL`` is
  projected onto the PSD cone minimally: its negative eigenvalues are set to
  0 and the trace renormalised to 1. Projected nodes are counted and the most
  negative eigenvalue reported in the diagnostics, never silently. On
  simplices (and quadrilaterals) the DG basis functions are non-negative and
  sum to one, so PSD at the nodes implies PSD everywhere in the cell.
  ``psd="report"`` only measures, ``psd="raise"`` refuses the step.

Parallel runs need interior facets ghosted (``GhostMode.shared_facet``, the
dolfinx default); this is checked. Periodic boundaries are not supported:
they are exterior facets to the DG form, so the periodic inlet would be fed
the inflow fabric. Keep the transport off in periodic scenes (the shear
channel, where v·∇A = 0 anyway), and give flows that need it an inflow and
an outflow boundary instead, with the fabric that enters as ``inflow`` (the
towed cylinder of :mod:`granular_fem.scenes.obstacle_channel`).
"""

from __future__ import annotations

import itertools
import math
import time as _time
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc
from ufl.algorithms import estimate_total_polynomial_degree

from .. import _compat as C
from ..fabric import PSD_TOL, FabricError, project_psd, smallest_eigenvalue
from ..options import check_choice
from .fabric_field import FabricField
from .splitting import lie_step, strang_step
from .stepping import AdvectionScheme
from .upwind import inflow_form, normal_parts, transport_form

__all__ = [
    "ADVECTION_SCHEMES",
    "DEFAULT_OPTIONS",
    "ITERATIVE_OPTIONS",
    "AdvectionError",
    "FabricAdvection",
    "transport_form",
    "inflow_form",
    "strang_step",
    "lie_step",
]

PsdPolicy = Literal["project", "report", "raise"]
"""What :meth:`FabricAdvection.apply` does with a node that leaves the PSD cone."""

#: Time schemes of :class:`FabricAdvection`: name -> (order, solves per component per step).
ADVECTION_SCHEMES: dict[str, tuple[int, int]] = {"bdf1": (1, 1), "cn": (2, 1), "sdirk2": (2, 2)}

_GAMMA = 1.0 - 1.0 / math.sqrt(2.0)

#: Direct LU (MUMPS): one factorisation per velocity (or step size), then only back-substitutions.
DEFAULT_OPTIONS: dict[str, object] = {
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
}

#: GMRES with block-Jacobi/ILU(0): for a velocity that changes every step, and for large (3-D)
#: meshes, where a factorisation is too dear; tr A = 1 then holds to about ksp_rtol.
ITERATIVE_OPTIONS: dict[str, object] = {
    "ksp_type": "gmres",
    "ksp_rtol": 1e-12,
    "ksp_atol": 1e-14,
    "ksp_max_it": 500,
    "pc_type": "bjacobi",
    "sub_pc_type": "ilu",
}

#: Largest accepted relative residual of a direct (multi-right-hand-side) solve.
_RESIDUAL_TOL = 1e-9

_counter = itertools.count()


class AdvectionError(FabricError):
    """A transport step that failed: a linear solve, the trace check, or (psd="raise") the PSD check.

    A :class:`~granular_fem.fabric.FabricError`, so that a time loop's recovery
    from a refused fabric step (restore, halve Δt) covers the transport too.
    """


# ----------------------------------------------------------------------------
# The transport solver
# ----------------------------------------------------------------------------


class FabricAdvection:
    """Upwind-DG transport ∂A/∂t + v·∇A = 0 of a fabric field, in place, one step at a time.

    Forms are compiled once in ``__init__``. The transport matrix K (and the
    inflow load of a time-independent inflow) is assembled by
    :meth:`update_velocity`, to be called whenever the velocity's values
    change; the system matrix ``M + c Δt K`` is rebuilt (two matrix additions,
    no assembly) and refactorised only when K or the step Δt changes.

    Args:
        fabric: the fabric field; ``fabric.A`` is advected in place.
        velocity: the transport velocity, a UFL vector expression (a Function,
            ``ufl.split(w)[0]``, a midpoint ``0.5 * (v + v_n)``, ...).
        dt: default step Δt (s) of :meth:`apply`: a number or a ``fem.Constant``
            (read at every call, so a shared step Constant is followed).
        scheme: "bdf1", "cn" or "sdirk2" (:data:`ADVECTION_SCHEMES`).
        inflow: fabric entering where v·n < 0: None (isotropic 1/d), a (d, d)
            array, or a d x d UFL expression (a Function, or an expression of
            ``ufl.SpatialCoordinate`` and of ``time``). Must be symmetric with
            unit trace (checked for arrays; for expressions the trace check
            after every step catches violations).
        time: the ``fem.Constant`` a time-dependent inflow depends on. If given,
            :meth:`apply` sets it to the stage times in [t, t + Δt] and leaves it
            at t + Δt; if None the inflow is taken as time-independent.
        psd: "project" (default), "report" or "raise": what to do at nodes left
            outside the PSD cone (module docstring).
        trace_tol: largest accepted max |tr A - 1| after a transport step.
        quadrature_degree: fixed quadrature degree (None: UFL's estimate; the inflow
            terms of K and f share one rule in any case).
        prefix: PETSc options prefix (default a unique "granular_fem_advection_<k>_").
        petsc_options: PETSc options merged over :data:`DEFAULT_OPTIONS`.
    """

    def __init__(
        self,
        fabric: FabricField,
        velocity: Any,
        dt: float | fem.Constant,
        scheme: AdvectionScheme = "sdirk2",
        inflow: Any = None,
        time: fem.Constant | None = None,
        psd: PsdPolicy = "project",
        trace_tol: float = 1e-8,
        quadrature_degree: int | None = None,
        prefix: str | None = None,
        petsc_options: Mapping[str, object] | None = None,
    ) -> None:
        check_choice("FabricAdvection", "scheme", scheme, AdvectionScheme)
        check_choice("FabricAdvection", "psd", psd, PsdPolicy)
        if not (np.isfinite(trace_tol) and trace_tol > 0):
            raise ValueError(f"FabricAdvection: trace_tol = {trace_tol!r} must be positive")
        self.fabric, self.scheme, self.psd, self.trace_tol = fabric, scheme, psd, float(trace_tol)
        self._dt = dt
        self.time = time
        msh, d = fabric.mesh, fabric.dim
        self.dim = d
        comm = msh.comm
        self.comm = comm
        _check_facet_ghosts(msh)

        # scalar DG space of one component, and where each component sits in the tensor space
        S, map0 = C.collapse(fabric.space.sub(0))
        self.S = S
        bs = d * d
        self._nodes = map0 // bs  # tensor node of each scalar dof (FabricField's blocked layout)
        self._n_own = S.dofmap.index_map.size_local
        if self._n_own and self._nodes[: self._n_own].max() >= fabric.num_owned:
            raise AdvectionError("FabricAdvection: owned scalar dofs map to ghost tensor nodes")
        self.components = [(i, j) for i in range(d) for j in range(i, d)]

        meta = {} if quadrature_degree is None else {"quadrature_degree": int(quadrature_degree)}
        dx = ufl.dx(domain=msh, metadata=meta)
        dS = ufl.dS(domain=msh, metadata=meta)
        n = ufl.FacetNormal(msh)
        a, w = ufl.TrialFunction(S), ufl.TestFunction(S)
        W = ufl.TestFunction(fabric.space)
        g = self._inflow_expression(inflow)
        # one quadrature rule for the inflow terms of K and f: |v·n| is not a polynomial
        # where v·n changes sign inside a facet, and K·1 = f(1) (constants kept) must hold
        # at the discrete level, not only in exact integration
        if quadrature_degree is None:
            _, um = normal_parts(ufl.dot(velocity, n))
            quadrature_degree = max(
                estimate_total_polynomial_degree(um * a * w),
                estimate_total_polynomial_degree(um * ufl.inner(g, W)),
            )
        ds = ufl.ds(domain=msh, metadata={"quadrature_degree": int(quadrature_degree)})
        self._K_form = C.form(transport_form(a, w, velocity, n, dx, dS, ds))
        self._M_form = C.form(a * w * dx)
        self._f_form = C.form(inflow_form(g, W, velocity, n, ds))

        # K's pattern holds M's (block diagonal per cell): the system matrix is K scaled
        # plus M in K's pattern, rebuilt by a copy and an axpy (no assembly)
        self.K = C.create_matrix(self._K_form)
        self.M = C.create_matrix(self._M_form)
        C.assemble_matrix(self.M, self._M_form, [])
        self.system: PETSc.Mat | None = None
        self._fT = C.petsc_vec(fabric.A).duplicate()
        u = fem.Function(S)
        self._x, self._b = (C.petsc_vec(u).duplicate() for _ in range(2))
        m = len(self.components)
        self._B, self._X = (
            PETSc.Mat().createDense(((self._n_own, PETSc.DECIDE), (PETSc.DECIDE, m)), comm=comm)
            for _ in range(2)
        )
        for D in (self._B, self._X):
            D.setUp()
        self._factor = None
        self._f_static: np.ndarray | None = None
        self._f_cache: tuple[float | None, np.ndarray] | None = None
        self._system_key: tuple | None = None
        self._velocity_version = 0

        self.prefix = prefix or f"granular_fem_advection_{next(_counter)}_"
        self.options = dict(DEFAULT_OPTIONS)
        self.options.update(petsc_options or {})
        self.ksp = PETSc.KSP().create(comm)
        self.ksp.setOptionsPrefix(self.prefix)
        opts = PETSc.Options()
        for key, value in self.options.items():
            opts[self.prefix + key] = value
        self.ksp.setFromOptions()
        self.stats = {"steps": 0, "solves": 0, "ksp_iterations": 0, "psd_points": 0, "time_assemble": 0.0}
        self.stats.update({"time_factorise": 0.0, "time_solve": 0.0, "time_project": 0.0})
        self.update_velocity()

    # -- set-up --------------------------------------------------------------
    def _inflow_expression(self, inflow: Any) -> Any:
        d, msh = self.dim, self.fabric.mesh
        if inflow is None:
            inflow = np.eye(d) / d
        if isinstance(inflow, (np.ndarray, list, tuple)):
            g = np.asarray(inflow, dtype=float)
            if g.shape != (d, d) or not np.all(np.isfinite(g)):
                raise ValueError(f"FabricAdvection: inflow must be a finite ({d}, {d}) array, got {g.shape}")
            if not np.allclose(g, g.T, atol=1e-14) or abs(np.trace(g) - 1.0) > 1e-12:
                raise ValueError("FabricAdvection: the inflow fabric must be symmetric with unit trace")
            if np.linalg.eigvalsh(g)[0] < -PSD_TOL:
                raise ValueError("FabricAdvection: the inflow fabric must be positive semi-definite")
            return fem.Constant(msh, g.astype(C.ScalarType))
        if ufl.shape(inflow) != (d, d):
            raise ValueError(f"FabricAdvection: inflow has shape {ufl.shape(inflow)}, ({d}, {d}) expected")
        return inflow

    @property
    def dt(self) -> float:
        """The default step Δt (s): the value of the ``dt`` argument (a Constant is read now)."""
        dt = self._dt
        return float(dt.value) if isinstance(dt, fem.Constant) else float(dt)

    def update_velocity(self) -> None:
        """Reassemble K (and a time-independent inflow load) after the velocity's values changed."""
        t0 = _time.perf_counter()
        C.assemble_matrix(self.K, self._K_form, [])
        self._velocity_version += 1
        self._f_cache = None
        self._f_static = None if self.time is not None else self._inflow_load()
        self.stats["time_assemble"] += _time.perf_counter() - t0

    def update_inflow(self) -> None:
        """Reassemble the inflow load after a time-independent inflow's values changed."""
        self._f_cache = None
        if self.time is None:
            self._f_static = self._inflow_load()

    def _inflow_load(self) -> np.ndarray:
        """The inflow load f of the independent components at the owned dofs, (m, n_own)."""
        C.assemble_vector(self._fT, self._f_form)
        self._fT.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fT = self._fT.array.reshape(-1, self.dim, self.dim)
        nodes = self._nodes[: self._n_own]
        # the symmetric part: f_ij and f_ji both load the one unknown A_ij = A_ji
        return np.stack([0.5 * (fT[nodes, i, j] + fT[nodes, j, i]) for i, j in self.components])

    def _load_at(self, t: float | None) -> np.ndarray:
        if self.time is None:
            assert self._f_static is not None  # assembled when the load is static
            return self._f_static
        if self._f_cache is not None and self._f_cache[0] == t:
            return self._f_cache[1]
        self.time.value = t
        t0 = _time.perf_counter()
        f = self._inflow_load()
        self.stats["time_assemble"] += _time.perf_counter() - t0
        self._f_cache = (t, f)
        return f

    def _prepare_system(self, dt: float) -> None:
        c = {"bdf1": 1.0, "cn": 0.5, "sdirk2": _GAMMA}[self.scheme] * dt
        key = (self._velocity_version, c)
        if key == self._system_key:
            return
        t0 = _time.perf_counter()
        if self.system is None:
            self.system = self.K.copy()
        else:
            self.K.copy(self.system, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self.system.scale(c)
        self.system.axpy(1.0, self.M, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        self.ksp.setOperators(self.system)
        self.ksp.setUp()
        pc = self.ksp.getPC()
        direct = self.ksp.getType() == "preonly" and pc.getType() in ("lu", "cholesky")
        self._factor = pc.getFactorMatrix() if direct else None
        self._system_key = key
        self.stats["time_factorise"] += _time.perf_counter() - t0

    # -- one step ------------------------------------------------------------
    def _mult(self, mat: PETSc.Mat, arr: np.ndarray) -> np.ndarray:
        """Mat times each row of ``arr`` (m, n_own): component vectors at the owned dofs."""
        out = np.empty_like(arr)
        x, y = self._x, self._b
        for k in range(arr.shape[0]):
            x.array[:] = arr[k]
            mat.mult(x, y)
            out[k] = y.array
        return out

    def _solve_batch(self, rhs: np.ndarray) -> tuple[np.ndarray, int]:
        """Solve the system for every row of ``rhs`` (m, n_own); return (solutions, KSP iterations).

        With a factorisation (preonly + LU/Cholesky) all components go through
        one multi-right-hand-side triangular solve (MatMatSolve; cost in
        ``docs/validation.md``); its relative residual is checked instead of
        a KSP converged reason. Otherwise one KSP solve per component.
        """
        m = rhs.shape[0]
        if self._factor is not None:
            self._B.getDenseArray()[:] = rhs.T
            self._B.assemble()
            self._factor.matSolve(self._B, self._X)
            sol = np.array(self._X.getDenseArray().T)
            res = self._mult(self.system, sol) - rhs
            num = self.comm.allreduce(float(np.sum(res * res)), op=MPI.SUM)
            den = self.comm.allreduce(float(np.sum(rhs * rhs)), op=MPI.SUM)
            if not (np.isfinite(num) and num <= _RESIDUAL_TOL**2 * max(den, 1e-300)):
                raise AdvectionError(
                    f"fabric transport: the direct solve failed (relative residual "
                    f"{np.sqrt(num / max(den, 1e-300)):.3g}, options prefix {self.prefix!r})"
                )
            return sol, m
        sol = np.empty_like(rhs)
        its = 0
        b, x = self._b, self._x
        for k in range(m):
            b.array[:] = rhs[k]
            self.ksp.solve(b, x)
            reason = self.ksp.getConvergedReason()
            if reason <= 0:
                raise AdvectionError(
                    f"fabric transport: the linear solve failed (KSP reason {reason}, "
                    f"{self.ksp.getIterationNumber()} iterations, options prefix {self.prefix!r})"
                )
            its += self.ksp.getIterationNumber()
            sol[k] = x.array
        return sol, its

    def _advance(
        self, A: np.ndarray, nodes: np.ndarray, dt: float, t: float | None
    ) -> tuple[np.ndarray, int]:
        """The time scheme on the independent components: (new components (m, n_own), KSP its)."""
        tt = (lambda s: None) if self.time is None else (lambda s: t + s * dt)
        if self.scheme == "bdf1":
            loads = [self._load_at(tt(1.0))]
        elif self.scheme == "cn":
            loads = [self._load_at(tt(0.0)), self._load_at(tt(1.0))]
        else:
            loads = [self._load_at(tt(_GAMMA)), self._load_at(tt(1.0))]
        a0 = np.stack([0.5 * (A[nodes, i, j] + A[nodes, j, i]) for i, j in self.components])
        if self.scheme == "bdf1":
            new, its = self._solve_batch(self._mult(self.M, a0) + dt * loads[0])
        elif self.scheme == "cn":
            rhs = (
                self._mult(self.M, a0) - 0.5 * dt * self._mult(self.K, a0) + 0.5 * dt * (loads[0] + loads[1])
            )
            new, its = self._solve_batch(rhs)
        else:
            Y, its = self._solve_batch(self._mult(self.M, a0) + _GAMMA * dt * loads[0])
            rhs = self._mult(self.M, a0 + (1.0 - _GAMMA) / _GAMMA * (Y - a0)) + _GAMMA * dt * loads[1]
            new, its2 = self._solve_batch(rhs)
            its += its2
        return new, its

    def apply(self, dt: float | None = None, t: float | None = None) -> dict:
        """Advect ``fabric.A`` over one step in place; return the step's diagnostics.

        Args:
            dt: step Δt (s), ≥ 0; default the ``dt`` given to the constructor.
            t: start time of the step, for a time-dependent inflow (default
                ``time.value``); ignored without ``time``.

        Returns:
            A dict: ``solves`` and ``ksp_iterations`` (summed over components
            and stages), ``trace_defect`` (max |tr A - 1| before renormalising,
            all ranks), ``min_eigenvalue`` (smallest nodal eigenvalue of A
            before any projection), ``psd_points`` (nodes projected onto the
            PSD cone, all ranks), ``time_factorise``, ``time_solve``,
            ``time_project`` (s, this rank).

        Raises:
            AdvectionError: a linear solve failed, the trace defect exceeds
                ``trace_tol``, or (``psd="raise"``) a node left the PSD cone;
                ``fabric.A`` and ``time`` are then left as they were.
        """
        dt = self.dt if dt is None else float(dt)
        if not (np.isfinite(dt) and dt >= 0):
            raise ValueError(f"FabricAdvection.apply: dt = {dt!r} must be finite and >= 0")
        if self.time is not None:
            t = float(self.time.value) if t is None else float(t)
        t_fact = self.stats["time_factorise"]
        diag: dict[str, float] = {"solves": 0, "ksp_iterations": 0}
        if dt == 0.0:
            diag.update(trace_defect=0.0, min_eigenvalue=np.nan, psd_points=0)
            diag.update(time_factorise=0.0, time_solve=0.0, time_project=0.0)
            return diag
        self._prepare_system(dt)
        t0 = _time.perf_counter()
        A = self.fabric.A.x.array.reshape(-1, self.dim, self.dim)
        nodes = self._nodes[: self._n_own]
        try:
            new, its = self._advance(A, nodes, dt, t)
        finally:
            if self.time is not None:
                self.time.value = t  # no stage time is left behind, on failure or success
        n_solves = len(self.components) * ADVECTION_SCHEMES[self.scheme][1]
        t_solve = _time.perf_counter() - t0
        diag.update(solves=n_solves, ksp_iterations=its)

        t0 = _time.perf_counter()
        An = np.empty((nodes.size, self.dim, self.dim))
        for k, (i, j) in enumerate(self.components):
            An[:, i, j] = new[k]
            An[:, j, i] = new[k]
        diag.update(self._enforce_invariants(An))
        A[nodes] = An
        self.fabric.A.x.scatter_forward()
        if self.time is not None:
            assert t is not None  # set from the time constant above
            self.time.value = t + dt
        t_project = _time.perf_counter() - t0
        diag.update(
            time_factorise=self.stats["time_factorise"] - t_fact, time_solve=t_solve, time_project=t_project
        )
        for key in ("solves", "ksp_iterations", "psd_points"):
            self.stats[key] += diag[key]
        self.stats["steps"] += 1
        self.stats["time_solve"] += t_solve
        self.stats["time_project"] += t_project
        return diag

    def _enforce_invariants(self, A: np.ndarray) -> dict:
        """Check tr A = 1 and A ⪰ 0 at the owned nodes, renormalise / project in place (see module doc)."""
        comm = self.comm
        tr = np.einsum("nii->n", A)
        defect = comm.allreduce(float(np.max(np.abs(tr - 1.0), initial=0.0)), op=MPI.MAX)
        if not np.isfinite(defect) or defect > self.trace_tol:
            raise AdvectionError(
                f"fabric transport: max |tr A - 1| = {defect:.3g} > trace_tol = {self.trace_tol:g}; "
                "the inflow fabric must have unit trace, and an iterative solve must be tight "
                "(ksp_rtol)"
            )
        A /= tr[:, None, None]
        lmin_nodes = smallest_eigenvalue(A)
        lmin = comm.allreduce(float(lmin_nodes.min(initial=np.inf)), op=MPI.MIN)
        bad = np.flatnonzero(lmin_nodes < -PSD_TOL)
        count = comm.allreduce(int(bad.size), op=MPI.SUM)
        if count and self.psd == "raise":
            raise AdvectionError(
                f"fabric transport: A left the PSD cone at {count} node(s) (smallest eigenvalue "
                f"{lmin:.3g}); refine the mesh, or use psd='project'"
            )
        if bad.size and self.psd == "project":
            A[bad] = project_psd(A[bad])
        return {
            "trace_defect": defect,
            "min_eigenvalue": lmin,
            "psd_points": count if self.psd == "project" else 0,
        }

    def destroy(self) -> None:
        """Free the PETSc objects and this solver's options."""
        opts = PETSc.Options()
        for key in self.options:
            opts.delValue(self.prefix + key)
        for obj in (self.ksp, self.K, self.M, self.system, self._fT, self._x, self._b, self._B, self._X):
            if obj is not None:
                obj.destroy()


def _check_facet_ghosts(msh: Any) -> None:
    """Refuse a parallel mesh without ghost cells: interior-facet integrals would miss facets."""
    comm = msh.comm
    if comm.size == 1:
        return
    im = msh.topology.index_map(msh.topology.dim)
    lacking = im.size_local > 0 and im.num_ghosts == 0
    if comm.allreduce(lacking, op=MPI.LOR):
        raise ValueError(
            "FabricAdvection: the mesh has no ghost cells on some rank; interior-facet (upwind) "
            "integrals need GhostMode.shared_facet (the dolfinx default)"
        )

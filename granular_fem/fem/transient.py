"""Transient incompressible granular flow with pointwise fabric, on any mesh.

Momentum with inertia, BDF1 or BDF2 in time (variable-step BDF2 after a step
change), Taylor-Hood in space; the fabric A in a DG tensor space, advanced at
its nodes by the core's integrators (:func:`granular_fem.fabric.advance_fabric`)
from the velocity gradient at the same nodes. Forms are compiled once; the
time step, the BDF coefficients and the wall data are ``fem.Constant``s
changed in place. The time loop is written once, in :meth:`TransientFlow.run`.

Coupling of momentum and fabric (per step, t_n -> t_{n+1} = t_n + Δt):

* ``"implicit"`` (default): a fixed point on the coupled update
  ``v^{n+1} = M(A^{n+1})`` (the BDF momentum step with the stress at n + 1)
  and ``A^{n+1} = Φ_Δt(A^n; L^{n+1/2})`` with ``L^{n+1/2} = grad (v^n + v^{n+1})/2``
  and Φ the exponential integrator (exact for frozen L, so second order with
  the midpoint gradient). Iterated until max |ΔA| < ``coupling_tol``; the
  scheme then has the order of the BDF formula (1 or 2) on smooth solutions,
  as measured by the tests (against the 0-D model, and by self-convergence on
  the channel's inhomogeneous transient started past its initial layer:
  velocity 2.02, fabric 1.86-1.94). Initial data that are not in balance
  (there: a velocity profile with p and A = 1/d, near whose walls the shear
  rate is smallest and the power-law μ(I)'s tangent viscosity largest) launch
  a stiff initial layer, time scales 1e-4 to 1e-3 s. A first step that
  steps over it has a velocity error that barely shrinks with Δt (1.5e-4 to
  6.4e-5 from Δt = 3.1e-3 to 3.9e-4); the L-stable BDF damps it, but the
  fabric integrates L and relaxes only at the rate ψ|D|, so it keeps that
  error (82 % of the fabric error at t = 0.1 is made in the first step of
  Δt = 0.0125): observed fabric order 1.2-1.3 until Δt resolves the layer
  (1.6, then 1.8, halving Δt from 3.9e-4 to 1e-4). Not a defect of the
  coupling: start from a balanced state (or resolve the layer) where the
  fabric's order matters (docs/benchmarks.md section 3).
* ``"lagged"``: one pass (the stress uses A^n, then A is advanced with the new
  L): a first-order splitting, one momentum solve per step.

Failure handling: a Newton failure, a NaN, or a fabric step that leaves the
PSD cone makes the step retry with Δt/2, at most ``max_halvings`` times, then
:class:`TransientError` says what failed, at which time. Where the law is
ill-posed for the state reached (∂τ/∂γ̇ < 0 while flowing: the "rate" weight
with ν < 0, MODEL.md section 7), the run stops with that diagnosis unless
``on_ill_posed="warn"``.
"""

from __future__ import annotations

import time as _time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..backend import NUMPY, UFL
from ..fabric import FABRIC_METHODS, FabricError, advance_fabric
from ..shape import GrainShape
from ..stress import StressLaw, deviatoric_stress, dissipation_density
from . import forms
from .boundary import build_boundary_data
from .domain import Domain
from .fabric_field import FabricField
from .periodic import PeriodicConstraint
from .solver import NonlinearSolver, SolveError, iterative_setup
from .steady import SolverOptions

#: Roughness above which, where the law is ill-posed, the growth is called grid-scale.
GRID_SCALE_ROUGHNESS = 1e-3

__all__ = ["TimeStepping", "TransientFlow", "TransientError", "StepInfo", "IllPosedError"]


class TransientError(RuntimeError):
    """A time step that failed even after the allowed step halvings."""


class IllPosedError(TransientError):
    """The law is ill-posed for the state reached (backward diffusion in shear)."""


@dataclass(frozen=True)
class TimeStepping:
    """How a transient problem is advanced in time.

    Attributes:
        dt: time step Δt (s), > 0.
        t_end: end time (s), > 0.
        scheme: "bdf1" or "bdf2" (BDF1 is used for the first step of BDF2).
        convection: include ρ (grad v) v (off where it vanishes, as in plane shear).
        fabric_method: the core's integrator, one of fabric.FABRIC_METHODS.
        fabric_substeps: integrator sub-steps per time step.
        coupling: "implicit" (fixed point to coupling_tol) or "lagged".
        coupling_tol: fixed-point tolerance on max |ΔA|.
        coupling_max_it: fixed-point iteration limit.
        max_halvings: step halvings allowed when a step fails.
        on_ill_posed: "stop" (raise IllPosedError) or "warn" when the law is
            ill-posed for the state reached.
        advect_fabric: transport A with the flow, (v·grad)A (upwind DG,
            Strang-split with the pointwise source: fem.advection); off where
            it vanishes (plane shear), and not with periodic sides.
        advection_scheme: "sdirk2" (default, 2nd order, L-stable), "cn" or "bdf1".
    """

    dt: float
    t_end: float
    scheme: str = "bdf2"
    convection: bool = False
    fabric_method: str = "exp"
    fabric_substeps: int = 1
    coupling: str = "implicit"
    coupling_tol: float = 1e-10
    coupling_max_it: int = 30
    max_halvings: int = 6
    on_ill_posed: str = "stop"
    advect_fabric: bool = False
    advection_scheme: str = "sdirk2"

    def __post_init__(self) -> None:
        for name in ("dt", "t_end", "coupling_tol"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"TimeStepping: {name} = {v!r} must be a positive number")
        if self.scheme not in ("bdf1", "bdf2"):
            raise ValueError(f"TimeStepping: scheme = {self.scheme!r}; use 'bdf1' or 'bdf2'")
        if self.fabric_method not in FABRIC_METHODS:
            raise ValueError(
                f"TimeStepping: fabric_method = {self.fabric_method!r}; use one of {FABRIC_METHODS}"
            )
        if self.coupling not in ("implicit", "lagged"):
            raise ValueError(f"TimeStepping: coupling = {self.coupling!r}; use 'implicit' or 'lagged'")
        if self.advection_scheme not in ("sdirk2", "cn", "bdf1"):
            raise ValueError(
                f"TimeStepping: advection_scheme = {self.advection_scheme!r}; use 'sdirk2', 'cn' or 'bdf1'"
            )
        if self.on_ill_posed not in ("stop", "warn"):
            raise ValueError(f"TimeStepping: on_ill_posed = {self.on_ill_posed!r}; use 'stop' or 'warn'")
        for name in ("fabric_substeps", "coupling_max_it"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"TimeStepping: {name} = {v!r} must be a positive integer")
        if int(self.max_halvings) != self.max_halvings or self.max_halvings < 0:
            raise ValueError("TimeStepping: max_halvings must be a non-negative integer")


@dataclass
class StepInfo:
    """Diagnostics of one accepted step.

    Attributes:
        t: time reached (s).
        dt: step taken (s).
        newton_iterations: Newton iterations summed over the coupling passes.
        coupling_iterations: fixed-point passes.
        halvings: step halvings needed.
        min_dissipation: minimum dissipation density over the DG nodes (W/m³).
        min_dissipation_at: coordinates of that node.
        ill_posed_fraction: fraction of flowing nodes where ∂τ/∂γ̇ < 0.
        roughness: the grid-scale roughness R of the velocity (see _NodalDiagnostics).
        elapsed: wall time of the step (s).
    """

    t: float
    dt: float
    newton_iterations: int
    coupling_iterations: int
    halvings: int
    min_dissipation: float
    min_dissipation_at: tuple
    ill_posed_fraction: float
    roughness: float
    elapsed: float


def bdf_coefficients(order: int, omega: float = 1.0) -> tuple[float, float, float]:
    """Variable-step BDF coefficients (a0, a1, a2) of dv/dt ≈ (a0 v + a1 v_n + a2 v_{n-1})/Δt.

    BDF1: (1, -1, 0). BDF2 with step ratio ω = Δt_{n+1}/Δt_n:
    a0 = (1 + 2ω)/(1 + ω), a1 = -(1 + ω), a2 = ω²/(1 + ω); ω = 1 gives (3/2, -2, 1/2).
    """
    if order == 1:
        return 1.0, -1.0, 0.0
    return (1 + 2 * omega) / (1 + omega), -(1 + omega), omega**2 / (1 + omega)


class TransientFlow:
    """A transient flow problem.

    Args:
        domain: mesh with named boundaries.
        law: the stress law.
        conditions: boundary conditions by name.
        stepping: time-stepping configuration.
        shape: grain shape (None, or a sphere with an isotropic law: no fabric).
        density: bulk density ρ (kg/m³) in the inertia and body-force terms.
        body_force: g (m/s²) or None.
        options: spatial discretisation and solver options.
        periodic: optional (slave, master, translation), as for SteadyFlow.
        inflow_fabric: the fabric entering through inflow boundaries when
            ``stepping.advect_fabric`` (a (d, d) array; default isotropic).
    """

    def __init__(
        self,
        domain: Domain,
        law: StressLaw,
        conditions: Sequence,
        stepping: TimeStepping,
        shape: GrainShape | None = None,
        density: float = 1.0,
        body_force: Sequence[float] | None = None,
        options: SolverOptions | None = None,
        periodic: tuple[str, str, Sequence[float]] | None = None,
        inflow_fabric=None,
    ):
        options = options or SolverOptions()
        law.check_dimension(domain.dim)
        if stepping.advect_fabric and periodic is not None:
            raise ValueError(
                "TransientFlow: fabric advection does not support periodic sides (the periodic inlet would "
                "be fed the inflow fabric); switch advect_fabric off where (v·grad)A = 0, as in plane shear"
            )
        if not np.isfinite(density) or density <= 0:
            raise ValueError(f"TransientFlow: density = {density!r} must be positive")
        if law.needs_fabric and (shape is None or shape.is_sphere):
            raise ValueError(
                "TransientFlow: the law is anisotropic (eta or nu != 0) but no elongated grain shape was "
                "given; pass shape=GrainShape(r_g) or use StressLaw.isotropic for spheres"
            )
        self.domain, self.law, self.shape = domain, law, shape
        self.stepping, self.options = stepping, options
        msh, d = domain.mesh, domain.dim
        k = options.degree
        W = C.functionspace(
            msh, C.mixed_element([C.element("Lagrange", msh, k, (d,)), C.element("Lagrange", msh, k - 1)])
        )
        self.W = W
        self.w = fem.Function(W)
        self.w_n = fem.Function(W)
        self.w_nm1 = fem.Function(W)
        v, p = ufl.split(self.w)
        v_n, _ = ufl.split(self.w_n)
        v_nm1, _ = ufl.split(self.w_nm1)
        w_test, q = ufl.TestFunctions(W)
        self.dt = fem.Constant(msh, C.ScalarType(stepping.dt))
        self.a = [fem.Constant(msh, C.ScalarType(c)) for c in bdf_coefficients(1)]
        self.delta = fem.Constant(msh, C.ScalarType(law.delta))
        self.p_min = fem.Constant(msh, C.ScalarType(options.p_min))
        rho = fem.Constant(msh, C.ScalarType(density))
        qdeg = options.quadrature_degree or 2 * k
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": qdeg})
        self.dx = dx

        self.has_fabric = law.needs_fabric
        self.fabric = None
        A = None
        if self.has_fabric:
            self.fabric = FabricField(msh, options.fabric_degree)
            self.fabric.bind_velocity(0.5 * (v + v_n))
            A = self.fabric.A
        self.advection = None
        if self.has_fabric and stepping.advect_fabric:
            from .advection import FabricAdvection

            self.advection = FabricAdvection(
                self.fabric, 0.5 * (v + v_n), self.dt, scheme=stepping.advection_scheme, inflow=inflow_fabric
            )
        self.boundary = build_boundary_data(domain, W, conditions, w_test)
        T = forms.cauchy_stress(law, v, p, A, self.delta, self.p_min)
        self.stress = T
        F = (
            forms.inertia_bdf(rho, v, (v_n, v_nm1), self.a, self.dt, w_test, dx)
            + forms.stress_work(T, w_test, dx)
            + forms.incompressibility(v, q, dx)
        )
        if stepping.convection:
            F = F + forms.convection(rho, v, w_test, dx)
        if body_force is not None:
            g = fem.Constant(msh, np.asarray(body_force, dtype=C.ScalarType))
            F = F - forms.body_force_work(rho, g, w_test, dx)
        if self.boundary.traction != 0:
            F = F - self.boundary.traction
        self.F = F
        self.constraint = None
        if periodic is not None:
            slave, master, shift = periodic
            self.constraint = PeriodicConstraint(domain, W, slave, master, shift, self.boundary.dirichlet)
        setup = None
        if options.linear_solver == "iterative":
            setup = iterative_setup(W, F, self.w, self.delta, self.p_min, law, dx)
        solver_opts = dict(setup.petsc_options) if setup is not None else {}
        solver_opts.update(options.petsc_options or {})
        self.solver = NonlinearSolver(
            F,
            self.w,
            self.boundary.dirichlet,
            prefix=options.prefix,
            options=solver_opts,
            constraint=self.constraint,
            iterative=setup,
        )

        # pointwise diagnostics at the nodes of a DG0/DG1 space
        self._diag = _NodalDiagnostics(self, v, p, A)
        self.t = 0.0
        self.step_count = 0
        self._dt_prev: float | None = None
        self.history: list[StepInfo] = []
        self._ill_posed_message = ""
        self._growth_warned = False
        if domain.dim >= 2 and _rate_independent(law):
            warnings.warn(
                f"TransientFlow: the friction law {type(law.friction).__name__} is rate-independent: in "
                f"{domain.dim}-D such a μ(I) law is ill-posed for oblique short waves (Barker et al. 2015: "
                "C = μ² > 0), so a flow that leaves homogeneous plane shear may not converge under mesh "
                "refinement (docs/stability.md 8, 9d). A rate-dependent μ(I) (Jop, power law, Barker-Gray) "
                "inside its well-posed window avoids it.",
                RuntimeWarning,
                stacklevel=2,
            )
        self._integral_cache: dict[tuple, tuple] = {}  # diagnostic integrals: key -> (measure, forms)

    # -- initial state -------------------------------------------------------
    def set_initial(
        self, velocity: Callable | None = None, pressure: float | Callable | None = None, fabric=None
    ):
        """Set the initial state.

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
        for dst in (self.w_n, self.w_nm1):
            dst.x.array[:] = self.w.x.array
        if fabric is not None:
            if not self.has_fabric:
                raise ValueError("set_initial: this problem carries no fabric (isotropic law)")
            A = np.asarray(fabric, dtype=float)
            if A.ndim == 2:
                A = np.broadcast_to(A, (self.fabric.num_nodes, *A.shape))
            if not np.all(np.isfinite(A)):
                raise ValueError("set_initial: the initial fabric has NaN or Inf entries")
            self.fabric.set(A)
        for name, arr in (("velocity/pressure", self.w.x.array),):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"set_initial: the initial {name} has NaN or Inf entries")

    def scale_velocity(self, factor: float) -> None:
        """Multiply the velocity and its BDF history by ``factor`` (e.g. -1: a kinematic reversal)."""
        _, vmap = C.collapse(self.W.sub(0))
        for f in (self.w, self.w_n, self.w_nm1):
            f.x.array[vmap] *= factor
            f.x.scatter_forward()

    # -- one step ------------------------------------------------------------
    def _set_bdf(self, dt: float) -> None:
        order = 1 if (self.stepping.scheme == "bdf1" or self._dt_prev is None) else 2
        omega = 1.0 if self._dt_prev is None else dt / self._dt_prev
        for c, value in zip(self.a, bdf_coefficients(order, omega), strict=True):
            c.value = value
        self.dt.value = dt

    def _predict(self, dt: float) -> None:
        """Newton's first guess: linear extrapolation w_n + (dt/dt_n)(w_n - w_{n-1}).

        Second-order accurate, so Newton starts O(dt²) from the answer (after
        the first step, w_n itself).
        """
        if self._dt_prev is None:
            self.w.x.array[:] = self.w_n.x.array
        else:
            omega = dt / self._dt_prev
            self.w.x.array[:] = (1 + omega) * self.w_n.x.array - omega * self.w_nm1.x.array
        self.w.x.scatter_forward()

    def _attempt(self, dt: float, A_n: np.ndarray | None) -> tuple[int, int]:
        """One step of size dt from the saved state; returns (Newton its, coupling passes)."""
        self._set_bdf(dt)
        self._predict(dt)
        st = self.stepping
        newton = 0
        if not self.has_fabric:
            return self.solver.solve(), 1
        lam, psi = self.shape.lam, self.shape.psi
        passes = 1 if st.coupling == "lagged" else st.coupling_max_it
        comm = self.domain.comm
        n_own = self.fabric.num_owned
        for it in range(1, passes + 1):
            newton += self.solver.solve()
            A_prev = self.fabric.values()
            L_mid = self.fabric.velocity_gradient()
            if self.advection is None:
                A_new = advance_fabric(
                    A_n, L_mid, dt, lam, psi, method=st.fabric_method, substeps=st.fabric_substeps
                )
            else:
                from .advection import strang_step

                self.fabric.set(A_n)
                self.advection.update_velocity()
                strang_step(
                    self.advection,
                    self.fabric,
                    L_mid,
                    dt,
                    lam,
                    psi,
                    method=st.fabric_method,
                    substeps=st.fabric_substeps,
                )
                A_new = self.fabric.values()
            change = float(np.max(np.abs(A_new - A_prev)[:n_own], initial=0.0))
            change = comm.allreduce(change, op=MPI.MAX)
            self.fabric.set(A_new)
            if st.coupling == "lagged" or change < st.coupling_tol:
                return newton, it
        raise SolveError(
            f"the momentum-fabric coupling did not converge in {passes} passes "
            f"(max |dA| = {change:.2e} > coupling_tol = {st.coupling_tol:g})"
        )

    def step(self, dt: float | None = None) -> StepInfo:
        """Advance one step (halving on failure); return its diagnostics."""
        t0 = _time.perf_counter()
        dt = self.stepping.dt if dt is None else dt
        w_saved = self.w.x.array.copy()
        A_n = self.fabric.values() if self.has_fabric else None
        halvings, last_error = 0, None
        while True:
            try:
                newton, passes = self._attempt(dt, A_n)
                break
            except (SolveError, FabricError) as exc:
                last_error = exc
                self.w.x.array[:] = w_saved
                self.w.x.scatter_forward()
                if A_n is not None:
                    self.fabric.set(A_n)
                if halvings >= self.stepping.max_halvings:
                    message = (
                        f"time step from t = {self.t:.6g} failed after {halvings} halvings "
                        f"(last dt = {dt:.3g}): {last_error}"
                    ) + self._diag.confinement_note()
                    if self._ill_posed_message:
                        raise IllPosedError(
                            f"{message}; the likely cause: {self._ill_posed_message}"
                        ) from exc
                    raise TransientError(message) from exc
                halvings += 1
                dt *= 0.5
        # accept
        self.w_nm1.x.array[:] = self.w_n.x.array
        self.w_n.x.array[:] = self.w.x.array
        self._dt_prev = dt
        self.t += dt
        self.step_count += 1
        dmin, where, frac = self._diag.evaluate()
        if dmin < 0 and not any(h.min_dissipation < 0 for h in self.history):
            warnings.warn(
                f"negative dissipation density T:D = {dmin:.3e} W/m³ at x = {np.round(where, 4).tolist()}, "
                f"t = {self.t:.4g}: the law does negative work there (thesis 3.14 fails; MODEL.md 3). "
                "StepInfo.min_dissipation reports it every step.",
                RuntimeWarning,
                stacklevel=2,
            )
        rough = self._diag.roughness()
        r_min = self._diag.min_roughness
        self._diag.min_roughness = rough if r_min is None else min(r_min, rough)
        growing = r_min is not None and rough > GRID_SCALE_ROUGHNESS and rough > 100 * r_min
        if growing and frac > 0:
            raise IllPosedError(
                f"grid-scale growth detected at t = {self.t:.4g}: the velocity-gradient roughness rose from "
                f"{r_min:.2e} (its smallest value so far) to {rough:.2e} while the law is ill-posed for the "
                f"state ({100 * frac:.0f} % of the flowing nodes have dτ/dγ̇ < 0 at fixed p and fabric: the "
                "'rate' ν-weight with ν < 0, MODEL.md section 7); the solution is no longer meaningful and "
                "was not continued"
            )
        if growing and not self._growth_warned:
            self._growth_warned = True
            warnings.warn(
                f"grid-scale growth at t = {self.t:.4g}: the velocity-gradient roughness rose from "
                f"{r_min:.2e} to {rough:.2e}, while dτ/dγ̇ > 0 at fixed p and fabric everywhere. Likely "
                "causes: fabric softening (τ12 falling along the fabric path at a rate-independent μ) or "
                "oblique short waves (a rate-independent μ is ill-posed in 2-D/3-D, Barker et al. 2015); "
                "docs/stability.md 9d. "
                "Refine the mesh to see whether the pattern is resolved; the run continues.",
                RuntimeWarning,
                stacklevel=2,
            )
        if frac > 0:
            msg = (
                f"the law is ill-posed for the state at t = {self.t:.4g}: dτ/dγ̇ < 0 at fixed p and fabric "
                f"at {100 * frac:.1f} % of the flowing nodes (the 'rate' ν-weight with ν < 0 makes the "
                "shear stress fall as the shear rate rises: backward diffusion, growth at the grid "
                "scale; MODEL.md section 7; the criterion at fixed p is conservative for layered waves "
                "under a confining wall stress, granular_fem.wellposed.shear_rate_sensitivity(hold='T22')). "
                "Use nu_weight='unit', or on_ill_posed='warn' to continue a homogeneous flow that hides it."
            )
            self._ill_posed_message = msg
            if self.stepping.on_ill_posed == "stop":
                raise IllPosedError(msg)
            if not any(h.ill_posed_fraction > 0 for h in self.history):
                warnings.warn(msg, RuntimeWarning, stacklevel=2)
        info = StepInfo(
            self.t, dt, newton, passes, halvings, dmin, where, frac, rough, _time.perf_counter() - t0
        )
        self.history.append(info)
        return info

    # -- the time loop -------------------------------------------------------
    def run(
        self,
        t_end: float | None = None,
        callback: Callable[[TransientFlow, StepInfo], None] | None = None,
        progress: Callable[[TransientFlow, StepInfo], None] | None = None,
    ) -> list[StepInfo]:
        """March to t_end (default stepping.t_end); call ``callback`` after every step.

        The last step is shortened to land on t_end exactly. This is the only
        time loop of the package: scenes pass callbacks (outputs, wall reversal
        via :meth:`BoundaryData.set_velocity`, diagnostics) instead of copying it.
        """
        t_end = self.stepping.t_end if t_end is None else t_end
        eps = 1e-12 * max(1.0, abs(t_end))
        while self.t < t_end - eps:
            dt = min(self.stepping.dt, t_end - self.t)
            info = self.step(dt)
            if callback is not None:
                callback(self, info)
            if progress is not None:
                progress(self, info)
        return self.history

    # -- checkpoint and restart ----------------------------------------------
    def save_checkpoint(self, path) -> None:
        """Write the full state (fields, BDF history, fabric, wall data, clock) to ``path``.

        One ``.npz`` per rank plus nothing else; written to a temporary name and
        renamed, so a run killed while writing keeps the previous checkpoint.
        A restart needs the same mesh and the same number of ranks.
        """
        import os
        import pathlib

        path = pathlib.Path(path)
        comm = self.domain.comm
        if comm.rank == 0:
            path.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        state = {
            "w": self.w.x.array,
            "w_n": self.w_n.x.array,
            "w_nm1": self.w_nm1.x.array,
            "clock": np.array(
                [
                    self.t,
                    self.step_count,
                    -1.0 if self._dt_prev is None else self._dt_prev,
                    -1.0 if self._diag.min_roughness is None else self._diag.min_roughness,
                ]
            ),
            "ranks": np.array([comm.size]),
        }
        if self.has_fabric:
            state["fabric"] = self.fabric.A.x.array
        for name, holder in self.boundary.velocity_values.items():
            state[f"bc:{name}"] = holder.x.array
        for name, const in self.boundary.loads.items():
            state[f"load:{name}"] = np.atleast_1d(const.value)
        tmp = path / f".rank{comm.rank}.tmp.npz"
        np.savez(tmp, **state)
        os.replace(tmp, path / f"rank{comm.rank}.npz")
        comm.barrier()

    def load_checkpoint(self, path) -> None:
        """Restore a state written by :meth:`save_checkpoint` (same mesh, same ranks)."""
        import pathlib

        comm = self.domain.comm
        file = pathlib.Path(path) / f"rank{comm.rank}.npz"
        ok = file.is_file()
        if not all(comm.allgather(ok)):
            raise FileNotFoundError(
                f"load_checkpoint: no complete checkpoint at {str(path)!r} for {comm.size} ranks"
            )
        data = np.load(file)
        if int(data["ranks"][0]) != comm.size or data["w"].shape != self.w.x.array.shape:
            raise ValueError(
                f"load_checkpoint: the checkpoint at {str(path)!r} was written by "
                f"{int(data['ranks'][0])} ranks for another partition; restart with the same mesh "
                f"and {int(data['ranks'][0])} ranks"
            )
        for f, key in ((self.w, "w"), (self.w_n, "w_n"), (self.w_nm1, "w_nm1")):
            f.x.array[:] = data[key]
        if self.has_fabric:
            self.fabric.A.x.array[:] = data["fabric"]
        for name, holder in self.boundary.velocity_values.items():
            holder.x.array[:] = data[f"bc:{name}"]
        for name, const in self.boundary.loads.items():
            const.value = data[f"load:{name}"].reshape(np.shape(const.value))
        t, steps, dt_prev, rough0 = data["clock"]
        self.t, self.step_count = float(t), int(steps)
        self._dt_prev = None if dt_prev < 0 else float(dt_prev)
        self._diag.min_roughness = None if rough0 < 0 else float(rough0)

    # -- fields and diagnostics ----------------------------------------------
    @property
    def dissipation_field(self) -> fem.Function:
        """The dissipation density T:D at the DG nodes, updated after every step (W/m³)."""
        return self._diag.D

    def velocity(self) -> fem.Function:
        """The current velocity (a collapsed copy, named "velocity")."""
        return _collapsed(self.w, 0, "velocity")

    def pressure(self) -> fem.Function:
        """The current pressure (a collapsed copy, named "pressure")."""
        return _collapsed(self.w, 1, "pressure")

    def _integrals(self, key: tuple, make: Callable[[], tuple]) -> tuple:
        """The compiled forms of a diagnostic integral, compiled on the first call only.

        ``make()`` returns (measure of the region, forms...); the measure is
        assembled once (the mesh does not move), the forms are kept compiled and
        re-assembled with the current fields on every call.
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

    def _mean(self, key: tuple, make: Callable[[], tuple]) -> np.ndarray:
        comm = self.domain.comm
        size, compiled = self._integrals(key, make)
        local = np.array([fem.assemble_scalar(f) for f in compiled], dtype=float)
        return comm.allreduce(local, op=MPI.SUM) / size

    def boundary_traction(self, name: str) -> np.ndarray:
        """Mean traction T n over boundary ``name`` (Pa), from the stress field.

        Its forms are compiled on the first call for ``name`` and reused.
        """

        def make():
            t = ufl.dot(self.stress, ufl.FacetNormal(self.domain.mesh))
            return (self.domain.ds(name), *(t[i] for i in range(self.domain.dim)))

        return self._mean(("traction", name), make)

    def mean_stress(self) -> np.ndarray:
        """Volume average of the Cauchy stress (d, d) (forms compiled on the first call)."""
        d = self.domain.dim
        return self._mean(
            ("stress",), lambda: (self.dx, *(self.stress[i, j] for i in range(d) for j in range(d)))
        ).reshape(d, d)

    def mean_fabric(self) -> np.ndarray:
        """Volume average of the fabric A (d, d); 1/d for a problem without fabric.

        Forms compiled on the first call and reused.
        """
        d = self.domain.dim
        if not self.has_fabric:
            return np.eye(d) / d
        A = self.fabric.A
        dx = ufl.dx(domain=self.domain.mesh)
        return self._mean(("fabric",), lambda: (dx, *(A[i, j] for i in range(d) for j in range(d)))).reshape(
            d, d
        )


def _collapsed(w: fem.Function, i: int, name: str) -> fem.Function:
    V, vmap = C.collapse(w.function_space.sub(i))
    f = fem.Function(V)
    f.x.array[:] = w.x.array[vmap]
    f.name = name
    return f


class _NodalDiagnostics:
    """Dissipation density and the rate-sensitivity criterion at the nodes of a DG space.

    The dissipation density T:D is the core's closed formula (UFL namespace);
    the rate sensitivity N : ∂τ/∂γ̇ at fixed A and p is evaluated with the core's
    NumPy law from L, A, p at the same nodes (a centred difference in the
    shear-rate magnitude), so both use the one definition of the law.
    """

    def __init__(self, flow: TransientFlow, v, p, A):
        msh = flow.domain.mesh
        d = flow.domain.dim
        deg = flow.fabric.degree if flow.fabric is not None else 0
        self.flow = flow
        self.S = C.functionspace(msh, C.element("DG", msh, deg, ()))
        self.T = C.functionspace(msh, C.element("DG", msh, deg, (d, d)))
        law = forms.law_with_constant_delta(flow.law, flow.delta)
        p_plus = forms.positive_pressure(p, flow.p_min)
        self.D = fem.Function(self.S)
        self.D.name = "dissipation_density"
        self._D_expr = C.expression(
            dissipation_density(law, ufl.grad(v), A, p_plus, xp=UFL), C.interpolation_points(self.S), msh
        )
        self.L = fem.Function(self.T)
        self._L_expr = C.expression(ufl.grad(v), C.interpolation_points(self.T), msh)
        self.P = fem.Function(self.S)
        self._P_expr = C.expression(p_plus, C.interpolation_points(self.S), msh)
        self.check_rate = flow.law.nu != 0.0 and flow.law.nu_weight == "rate"
        self.X = self.S.tabulate_dof_coordinates()
        # grid-scale roughness: the jump of the velocity gradient across interior
        # facets relative to the gradient itself, R = sqrt(Σ_F ∫_F h [[∇v]]² dS / ∫ |∇v|² dx);
        # O(h^k)-small for a resolved flow, O(1) for a grid-scale mode
        h = fem.Function(C.functionspace(msh, C.element("DG", msh, 0, ())))
        h.x.array[:] = C.cell_sizes(msh)  # (CellDiameter is not available on curved cells)
        jump = ufl.jump(ufl.grad(v))
        self._rough_num = C.form(ufl.avg(h) * ufl.inner(jump, jump) * ufl.dS)
        self._rough_den = C.form(ufl.inner(ufl.grad(v), ufl.grad(v)) * ufl.dx)
        self.min_roughness: float | None = None  # the smallest R seen so far

    def roughness(self) -> float:
        """The grid-scale roughness indicator R of the current velocity."""
        comm = self.flow.domain.comm
        num = comm.allreduce(fem.assemble_scalar(self._rough_num), op=MPI.SUM)
        den = comm.allreduce(fem.assemble_scalar(self._rough_den), op=MPI.SUM)
        return float(np.sqrt(max(num, 0.0) / den)) if den > 0 else 0.0

    def evaluate(self) -> tuple[float, tuple, float]:
        comm = self.flow.domain.comm
        self.D.interpolate(self._D_expr)
        n_own = self.S.dofmap.index_map.size_local
        vals = self.D.x.array[:n_own]
        if vals.size:
            i = int(np.argmin(vals))
            local = (float(vals[i]), tuple(self.X[i, : self.flow.domain.dim]))
        else:
            local = (np.inf, ())
        dmin, where = min(comm.allgather(local), key=lambda x: x[0])
        if not np.isfinite(dmin) and vals.size:
            raise TransientError("the dissipation density is not finite: the solution has NaN values")
        frac = 0.0
        if self.check_rate:
            frac = self._ill_posed_fraction(n_own)
        return dmin, where, frac

    def _ill_posed_fraction(self, n_own: int) -> float:
        flow = self.flow
        d = flow.domain.dim
        self.L.interpolate(self._L_expr)
        self.P.interpolate(self._P_expr)
        L = self.L.x.array.reshape(-1, d, d)[:n_own]
        p = self.P.x.array[:n_own]
        A = flow.fabric.values()[:n_own] if flow.fabric is not None else None
        D = 0.5 * (L + np.swapaxes(L, 1, 2))
        nD = np.sqrt(np.einsum("nij,nij->n", D, D))
        flowing = nD > 100 * flow.law.delta
        if not np.any(flowing):
            count, total = 0, 0
        else:
            L, p, nD, D = L[flowing], p[flowing], nD[flowing], D[flowing]
            A = A[flowing] if A is not None else None
            N = D / nD[:, None, None]
            eps = 1e-4
            tp = deviatoric_stress(flow.law, L * (1 + eps), A, p, xp=NUMPY)
            tm = deviatoric_stress(flow.law, L * (1 - eps), A, p, xp=NUMPY)
            slope = np.einsum("nij,nij->n", tp - tm, N)  # ∝ N:∂τ/∂γ̇ (positive factor)
            scale = np.abs(np.einsum("nij,nij->n", tp + tm, N)) + 1e-300
            count, total = int(np.sum(slope < -1e-9 * scale)), int(len(slope))
        count = _comm_sum(flow.domain.comm, count)
        total = _comm_sum(flow.domain.comm, total)
        return count / total if total else 0.0

    def confinement(self) -> tuple[float, tuple]:
        """The largest λ_max(τ)/p over the nodes, and where (collective).

        λ_max(τ) ≥ p means a principal Cauchy stress -p + λ_max(τ) ≥ 0: the
        grains would carry tension there, and no pressure balances a confining
        normal stress (in the channel: 1 - μS22 ≤ 0, MODEL.md 6.2).
        """
        flow = self.flow
        d = flow.domain.dim
        n_own = self.S.dofmap.index_map.size_local
        self.L.interpolate(self._L_expr)
        self.P.interpolate(self._P_expr)
        L = self.L.x.array.reshape(-1, d, d)[:n_own]
        p = self.P.x.array[:n_own]
        A = flow.fabric.values()[:n_own] if flow.fabric is not None else None
        local = (-np.inf, ())
        if len(p):
            tau = deviatoric_stress(flow.law, L, A, p, xp=NUMPY)
            ratio = np.linalg.eigvalsh(0.5 * (tau + np.swapaxes(tau, 1, 2)))[:, -1] / p
            i = int(np.argmax(ratio))
            local = (float(ratio[i]), tuple(self.X[i, :d]))
        return max(flow.domain.comm.allgather(local), key=lambda x: x[0])

    def confinement_note(self) -> str:
        """A sentence for a failure message when the last accepted state nearly lost its confinement."""
        ratio, where = self.confinement()
        if not ratio >= 0.9:
            return ""
        return (
            f"; at the last accepted state the largest principal deviatoric stress reached {ratio:.3g} p at "
            f"x = {np.round(where, 4).tolist()}: where it reaches p a principal Cauchy stress is no longer "
            "compressive, the grains would carry tension and no pressure balances the confining normal "
            "stress (in the channel 1 - μS22 ≤ 0; docs/stability.md 9a)"
        )


def _rate_independent(law: StressLaw) -> bool:
    """Whether the law's μ(I) is the same at every inertial number (dμ/dI = 0)."""
    I = np.array([1e-4, 1e-2, 1.0])
    return bool(np.all(np.asarray(law.friction.dmu_dI(I), dtype=float) == 0.0))


def _comm_sum(comm, value):
    return comm.allreduce(value, op=MPI.SUM)

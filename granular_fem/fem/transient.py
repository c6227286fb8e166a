"""Transient incompressible granular flow with pointwise fabric, on any mesh.

Momentum with inertia, BDF1 or BDF2 in time (variable-step BDF2 after a step
change), Taylor-Hood in space (the core, :class:`~granular_fem.fem.problem.FlowProblem`);
the fabric A in a DG tensor space, advanced at its nodes by the core's
model (``FabricModel.advance``, Nadler's equation by default) from the velocity
gradient at the same nodes. Forms are compiled once; the time step, the BDF
coefficients and the wall data are ``fem.Constant``s changed in place. The
time loop is written once, in :meth:`TransientFlow.run`.

Coupling of momentum and fabric (per step, t_n -> t_{n+1} = t_n + Δt):

* ``"implicit"`` (default): a fixed point on the coupled update
  ``v^{n+1} = M(A^{n+1})`` (the BDF momentum step with the stress at n + 1)
  and ``A^{n+1} = Φ_Δt(A^n; L^{n+1/2})`` with ``L^{n+1/2} = grad (v^n + v^{n+1})/2``
  and Φ the exponential integrator (exact for frozen L, so second order with
  the midpoint gradient), iterated until max |ΔA| < ``coupling_tol``: the
  scheme has the order of the BDF formula on smooth solutions
  (docs/benchmarks.md section 3).
* ``"lagged"``: one pass (the stress uses A^n, then A is advanced with the new
  L): a first-order splitting, one momentum solve per step.

Failure handling: a Newton failure, a NaN, or a fabric step that leaves the
PSD cone makes the step retry with Δt/2, at most ``max_halvings`` times, then
:class:`TransientError` says what failed, at which time. Where the law is
ill-posed for the state reached (∂τ/∂γ̇ < 0 while flowing: the "rate" weight
with ν < 0, MODEL.md section 7), the run stops with that diagnosis unless
``on_ill_posed="warn"``. The diagnostics and their messages are in
:mod:`granular_fem.fem.monitors`.
"""

from __future__ import annotations

import os
import time as _time
import warnings
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..fabric import FabricError
from . import checkpoint, forms, monitors
from .monitors import GRID_SCALE_ROUGHNESS, EventKind, NodalDiagnostics, StateEvent, rate_independent
from .problem import FlowProblem
from .solver import SolveError
from .stepping import IllPosedError, StepInfo, TimeStepping, TransientError, bdf_coefficients

if TYPE_CHECKING:
    from ..material import Material
    from ..stress import StressLaw
    from .domain import Domain

__all__ = ["TimeStepping", "TransientFlow", "TransientError", "StepInfo", "IllPosedError"]


#: notices shown once per process (a catch_warnings block resets Python's own once-registries)
_SHOWN: set[str] = set()


class TransientFlow(FlowProblem):
    """A transient flow problem.

    Args:
        domain: mesh with named boundaries.
        law: the stress law.
        conditions: boundary conditions by name.
        stepping: time-stepping configuration.
        inflow_fabric: the fabric entering through inflow boundaries when
            ``stepping.advect_fabric`` (a (d, d) array; default isotropic).
        **kwargs: shape, body_force, density (default ``law.rho_s``), options,
            periodic, as for :class:`~granular_fem.fem.problem.FlowProblem`.
    """

    kind = "TransientFlow"

    def __init__(
        self,
        domain: Domain,
        law: StressLaw | Material,
        conditions: Sequence,
        stepping: TimeStepping,
        *,
        inflow_fabric: Any = None,
        **kwargs: Any,
    ) -> None:
        if stepping.advect_fabric and kwargs.get("periodic") is not None:
            raise ValueError(monitors.PERIODIC_ADVECTION)
        self.stepping = stepping
        super().__init__(domain, law, conditions, **kwargs)
        v, p = ufl.split(self.w)
        self.advection = None
        if self.has_fabric and stepping.advect_fabric:
            from .advection import FabricAdvection

            assert self.fabric is not None  # has_fabric

            self.advection = FabricAdvection(
                self.fabric,
                self._fabric_rate_velocity(v),
                self.dt,
                scheme=stepping.advection_scheme,
                inflow=inflow_fabric,
            )
        self._diag = NodalDiagnostics(self, v, p, self.fabric.A if self.fabric is not None else None)
        self.t = 0.0
        self.step_count = 0
        self._dt_prev: float | None = None
        self.history: list[StepInfo] = []
        self.events: list[StateEvent] = []
        self._ill_posed_message = ""
        #: called as on_halving(flow, halved dt, error) before a failed step is retried (progress lines)
        self.on_halving: Callable[[TransientFlow, float, Exception], None] | None = None
        if domain.dim >= 2 and rate_independent(self.law) and "rate-independent" not in _SHOWN:
            _SHOWN.add("rate-independent")
            warnings.warn(
                monitors.rate_independent_notice(self.law, domain.dim),
                RuntimeWarning,
                stacklevel=2,
            )

    # -- the core's hooks --------------------------------------------------------
    def _history(self) -> None:
        """The BDF history w_n, w_{n-1}, the step Δt and the BDF coefficients as Constants."""
        msh = self.domain.mesh
        self.w_n = fem.Function(self.W)
        self.w_nm1 = fem.Function(self.W)
        self.dt = fem.Constant(msh, C.ScalarType(self.stepping.dt))
        self.a = [fem.Constant(msh, C.ScalarType(c)) for c in bdf_coefficients(1)]

    def _history_states(self) -> tuple[fem.Function, ...]:
        """The BDF history w_n, w_{n-1}: an initial state is also the state before it."""
        return (self.w_n, self.w_nm1)

    def _fabric_rate_velocity(self, v: Any) -> Any:
        """The midpoint velocity (v + v_n)/2: its gradient advances A over the step."""
        v_n, _ = ufl.split(self.w_n)
        return 0.5 * (v + v_n)

    def _extra_terms(self, v: Any, w_test: Any) -> dict[str, ufl.Form]:
        """The BDF inertia, and the convection ρ (grad v) v if the stepping asks for it."""
        v_n, _ = ufl.split(self.w_n)
        v_nm1, _ = ufl.split(self.w_nm1)
        terms = {"inertia": forms.inertia_bdf(self.rho, v, (v_n, v_nm1), self.a, self.dt, w_test, self.dx)}
        if self.stepping.convection:
            terms["convection"] = forms.convection(self.rho, v, w_test, self.dx)
        return terms

    # -- the state -----------------------------------------------------------
    def scale_velocity(self, factor: float) -> None:
        """Multiply the velocity and its BDF history by ``factor`` (e.g. -1: a kinematic reversal)."""
        _, vmap = C.collapse(self.W.sub(0))
        for f in (self.w, *self._history_states()):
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
        assert self.fabric is not None and self.fabric_model is not None and A_n is not None  # has_fabric
        passes = 1 if st.coupling == "lagged" else st.coupling_max_it
        comm = self.domain.comm
        n_own = self.fabric.num_owned
        for it in range(1, passes + 1):
            newton += self.solver.solve()
            A_prev = self.fabric.values()
            L_mid = self.fabric.velocity_gradient()
            if self.advection is None:
                A_new = self.fabric_model.advance(
                    A_n, L_mid, dt, method=st.fabric_method, substeps=st.fabric_substeps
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
                    self.fabric_model,
                    method=st.fabric_method,
                    substeps=st.fabric_substeps,
                )
                A_new = self.fabric.values()
            change = float(np.max(np.abs(A_new - A_prev)[:n_own], initial=0.0))
            change = comm.allreduce(change, op=MPI.MAX)
            self.fabric.set(A_new)
            if st.coupling == "lagged" or change < st.coupling_tol:
                return newton, it
        raise SolveError(monitors.coupling_failed(passes, change, st.coupling_tol))

    def step(self, dt: float | None = None) -> StepInfo:
        """Advance one step (halving on failure); return its diagnostics."""
        t0 = _time.perf_counter()
        dt = self.stepping.dt if dt is None else dt
        w_saved = self.w.x.array.copy()
        A_n = self.fabric.values() if self.fabric is not None else None
        halvings = 0
        while True:
            try:
                newton, passes = self._attempt(dt, A_n)
                break
            except (SolveError, FabricError) as exc:
                self.w.x.array[:] = w_saved
                self.w.x.scatter_forward()
                if A_n is not None:
                    assert self.fabric is not None  # A_n is its saved state
                    self.fabric.set(A_n)
                if halvings >= self.stepping.max_halvings:
                    message = monitors.step_failed(self.t, halvings, dt, exc)
                    message += self._diag.confinement_note()
                    if self._ill_posed_message:
                        raise IllPosedError(
                            f"{message}; the likely cause: {self._ill_posed_message}"
                        ) from exc
                    raise TransientError(message) from exc
                halvings += 1
                dt *= 0.5
                if self.on_halving is not None:
                    self.on_halving(self, dt, exc)
        # accept
        self.w_nm1.x.array[:] = self.w_n.x.array
        self.w_n.x.array[:] = self.w.x.array
        self._dt_prev = dt
        self.t += dt
        self.step_count += 1
        dmin, where, frac = self._diag.evaluate()
        rough = self._assess_state(dmin, where, frac)
        info = StepInfo(
            self.t, dt, newton, passes, halvings, dmin, where, frac, rough, _time.perf_counter() - t0
        )
        self.history.append(info)
        return info

    def _assess_state(self, dmin: float, where: tuple, frac: float) -> float:
        """Record, warn about or stop at a state the law cannot be trusted in; return the roughness.

        Three criteria (docs/stability.md): negative dissipation (thesis 3.14),
        grid-scale growth of the velocity gradient (roughness up 100-fold from
        its smallest value and above GRID_SCALE_ROUGHNESS) and ill-posedness
        (dτ/dγ̇ < 0 at fixed p and fabric). Each is recorded once in
        :attr:`events` with the time it first fired.
        """
        if dmin < 0:
            self._event("negative_dissipation", monitors.negative_dissipation(dmin, where, self.t))
        rough = self._diag.roughness()
        r_min = self._diag.min_roughness
        self._diag.min_roughness = rough if r_min is None else min(r_min, rough)
        growing = r_min is not None and rough > GRID_SCALE_ROUGHNESS and rough > 100 * r_min
        if growing and frac > 0:
            assert r_min is not None  # growing
            message = monitors.ill_posed_growth(self.t, r_min, rough, frac)
            self._event("grid_scale_growth", message, warn=False)
            raise IllPosedError(message)
        if growing:
            assert r_min is not None
            self._event("grid_scale_growth", monitors.grid_scale_growth(self.t, r_min, rough))
        if frac > 0:
            self._ill_posed_message = monitors.ill_posed(self.t, frac)
            if self.stepping.on_ill_posed == "stop":
                self._event("ill_posed", self._ill_posed_message, warn=False)
                raise IllPosedError(self._ill_posed_message)
            self._event("ill_posed", self._ill_posed_message)
        return rough

    def _event(self, kind: EventKind, message: str, warn: bool = True) -> None:
        """Record the first time a criterion fires (and warn once about it)."""
        if any(e.kind == kind for e in self.events):
            return
        self.events.append(StateEvent(self.t, kind, message))
        if warn:
            warnings.warn(message, RuntimeWarning, stacklevel=4)

    # -- the time loop -------------------------------------------------------
    def run(
        self,
        t_end: float | None = None,
        callback: Callable[[TransientFlow, StepInfo], None] | None = None,
        progress: Callable[[TransientFlow, StepInfo], None] | None = None,
        until: Callable[[TransientFlow, StepInfo], bool] | None = None,
        dt: float | None = None,
    ) -> list[StepInfo]:
        """March to t_end (default stepping.t_end); call ``callback`` after every step.

        The last step is shortened to land on t_end exactly. This is the only
        time loop of the package: scenes pass callbacks (outputs, wall reversal
        via :meth:`BoundaryData.set_velocity`, diagnostics) instead of copying it.

        Args:
            t_end: the end time (s).
            callback: called after every accepted step.
            progress: called after the callback (a progress line).
            until: a predicate checked after every step: True stops the run
                before t_end (e.g. a steady-state test).
            dt: the step for this call (default ``stepping.dt``).
        """
        t_end = self.stepping.t_end if t_end is None else t_end
        step = self.stepping.dt if dt is None else dt
        if not (np.isfinite(step) and step > 0):
            raise ValueError(f"run: dt = {dt!r} must be a positive number")
        eps = 1e-12 * max(1.0, abs(t_end))
        if progress is not None and hasattr(progress, "halved"):  # a ProgressLine also reports step halvings
            self.on_halving = progress.halved
        while self.t < t_end - eps:
            info = self.step(min(step, t_end - self.t))
            if callback is not None:
                callback(self, info)
            if progress is not None:
                progress(self, info)
            if until is not None and until(self, info):
                break
        return self.history

    # -- checkpoint and restart ----------------------------------------------
    def save_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Write the full state to the checkpoint directory ``path`` (:func:`.checkpoint.save_checkpoint`)."""
        checkpoint.save_checkpoint(self, path)

    def load_checkpoint(self, path: str | os.PathLike[str]) -> None:
        """Restore a state written by :meth:`save_checkpoint` (:func:`.checkpoint.load_checkpoint`)."""
        checkpoint.load_checkpoint(self, path)

    # -- fields ------------------------------------------------------------------
    @property
    def dissipation_field(self) -> fem.Function:
        """The dissipation density T:D at the DG nodes, updated after every step (W/m³)."""
        return self._diag.D

"""Steady incompressible flow with the anisotropic μ(I) stress, on any mesh.

The core (:class:`~granular_fem.fem.problem.FlowProblem`) owns the
Taylor-Hood space, the residual as the sum of the terms of
:mod:`granular_fem.fem.forms` and the SNES solver (Newton with backtracking
line search); :class:`SteadyFlow` adds the steady fabric and the
continuation in δ.

Fabric in steady problems is by default the *local-equilibrium* fabric: at
every node of a DG tensor space, A = A_ss(L), the steady solution of the
fabric model for the local velocity gradient (``FabricModel.steady``). It is
coupled to the momentum solve by a fixed point (Picard) iteration: solve
momentum with A frozen, recompute A_ss from the new L, repeat until A
changes by less than ``fabric_tol``. A fixed point rather than Newton on the
coupled system, because A_ss(L) is the root of a pointwise nonlinear system,
not a UFL expression (a consistent Jacobian would need dA_ss/dL at every
node), and the stress depends on A only through bounded, rate-independent
terms, so in homogeneous plane shear the fixed point converges in two
updates. Every momentum solve after a fabric update takes at least one Newton
step (SNES force iteration): a fabric change whose residual is below
``snes_atol`` would otherwise pass unseen and the fixed point would
"converge" without testing its stability.

A_ss(L) drops the transport (v·∇)A. It is the steady fabric in rectilinear
flows (plane shear, the sheared layer and box, Bagnold and Poiseuille-type
flows), where A is constant along streamlines; it is not where streamlines
curve (annular Couette: the fixed point does not settle), and it is not
defined where |D| → 0 (a free surface, a plug, a stagnant corner), where the
discretisation's spurious gradients set the direction of L and the fixed
point diverges: it stops as soon as max |ΔA| has grown over
``GROWTH_ITERATIONS`` successive iterations. ``SolverOptions(fabric_solver=
"pseudo_time")`` is the formulation defined everywhere: the coupled transient
problem marched to steady state (:mod:`granular_fem.fem.pseudo_time`), with
the fabric transported where the mesh has inflow and outflow; rigid zones keep
the fabric they have. Where each applies: docs/stability.md, "Steady fabric".

Continuation in δ: if Newton fails at the target δ, it is solved for a
sequence δ_0 > δ_1 > ... > δ (factor ``continuation_factor``), each from the
previous solution, and the failure is raised only if that fails too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from dolfinx import fem
from mpi4py import MPI

from .problem import FlowProblem, SolverOptions, collapsed
from .pseudo_time import PseudoTime, PseudoTimeResult, march_to_steady
from .solver import SolveError

if TYPE_CHECKING:
    from ..material import Material
    from ..stress import StressLaw
    from .boundary import Condition
    from .domain import Domain

__all__ = ["PseudoTime", "SolverOptions", "SteadyFlow", "SteadyResult"]

#: successive growing fabric changes after which the local fixed point is declared divergent
GROWTH_ITERATIONS = 3


@dataclass
class SteadyResult:
    """What a steady solve returns (copies: a later solve does not change them).

    Attributes:
        velocity: v (collapsed Function, name "velocity").
        pressure: p (collapsed Function, name "pressure").
        fabric: A (DG tensor Function, name "fabric") or None for spheres.
        newton_iterations: Newton iterations of each momentum solve.
        fabric_iterations: fixed-point iterations (0 without fabric).
        fabric_change: max |ΔA| at the last fixed-point iteration.
        delta_path: the δ values solved for (one value without continuation).
        pseudo_time: what the pseudo-time march did ("pseudo_time" mode), else None.
    """

    velocity: fem.Function
    pressure: fem.Function
    fabric: fem.Function | None
    newton_iterations: list[int] = field(default_factory=list)
    fabric_iterations: int = 0
    fabric_change: float = 0.0
    delta_path: list[float] = field(default_factory=list)
    pseudo_time: PseudoTimeResult | None = None


class SteadyFlow(FlowProblem):
    """A steady flow problem: domain, law, boundary conditions, body force.

    The arguments are those of :class:`~granular_fem.fem.problem.FlowProblem`;
    the density defaults to ``law.rho_s``. ``pseudo_time`` sets the march of
    ``SolverOptions(fabric_solver="pseudo_time")`` (default :class:`PseudoTime`).
    """

    kind = "SteadyFlow"

    def __init__(
        self,
        domain: Domain,
        law: StressLaw | Material,
        conditions: Sequence,
        *,
        pseudo_time: PseudoTime | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(domain, law, conditions, **kwargs)
        self.pseudo_time = pseudo_time or PseudoTime()
        if self.has_fabric:
            # at least one Newton step after each fabric update: otherwise a fabric change whose
            # residual is below snes_atol passes unseen and the fixed point "converges" at once
            self.solver.snes.setForceIteration(True)
        self._default_pressure(conditions)

    def _default_pressure(self, conditions: Sequence[Condition]) -> None:
        """Start from the largest confining stress of the conditions, if any.

        At p = 0 the law has no stiffness (τ ∝ p), so Newton's first Jacobian
        would be singular; a uniform p = max P_wall is the natural first guess.
        """
        from .boundary import NormalStress

        P = [c.P for c in conditions if isinstance(c, NormalStress)]
        if P:
            self.set_initial(pressure=max(P))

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
        path: list[float] = []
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
        """Solve the steady problem (elongated grains: the fabric of ``options.fabric_solver``)."""
        result = SteadyResult(None, None, None)
        if not self.has_fabric:
            self._solve_momentum(result)
        elif self.options.fabric_solver == "pseudo_time":
            self._solve_pseudo_time(result)
        else:
            self._solve_local(result)
        if self.fabric is not None:
            result.fabric = self.fabric.A.copy()
            result.fabric.name = "fabric"
        result.velocity, result.pressure = collapsed(self.w, 0, "velocity"), collapsed(self.w, 1, "pressure")
        self.check_pressure(result)
        return result

    def _solve_pseudo_time(self, result: SteadyResult) -> None:
        """Momentum at the initial fabric, the pseudo-time march, and a last steady momentum solve."""
        try:
            self._solve_momentum(result)
        except SolveError:
            pass  # march from the initial guess itself: the transient step needs no balanced start
        result.pseudo_time = march_to_steady(self, self.pseudo_time)
        result.fabric_iterations = result.pseudo_time.steps
        result.fabric_change = result.pseudo_time.fabric_change
        self._solve_momentum(result)

    def update_local_fabric(self) -> float:
        """One local-equilibrium update, A ← A_ss(L(v)) at every node; returns max |ΔA| over all ranks."""
        fabric, model = self.fabric, self.fabric_model
        assert fabric is not None and model is not None  # called only for problems with fabric
        A_old = fabric.values()
        A_new = np.asarray(model.steady(fabric.velocity_gradient()))
        change = float(np.max(np.abs(A_new - A_old)[: fabric.num_owned], initial=0.0))
        fabric.set(A_new)
        return self.domain.comm.allreduce(change, op=MPI.MAX)

    def _solve_local(self, result: SteadyResult) -> None:
        """The local-equilibrium fixed point A = A_ss(L), stopped early where it diverges."""
        changes: list[float] = []
        for it in range(1, self.options.fabric_max_it + 1):
            self._solve_momentum(result)
            change = self.update_local_fabric()
            changes.append(change)
            result.fabric_iterations, result.fabric_change = it, change
            if change < self.options.fabric_tol:
                # one last momentum solve with the converged fabric, not forced: the fabric
                # test has passed, and a forced step from a residual below snes_atol only
                # moves an ill-conditioned state (the 'rate' weight) by round-off times |J^-1|
                self.solver.snes.setForceIteration(False)
                try:
                    self._solve_momentum(result)
                finally:
                    self.solver.snes.setForceIteration(True)
                return
            recent = changes[-GROWTH_ITERATIONS - 1 :]
            if len(recent) > GROWTH_ITERATIONS and all(
                b > a for a, b in zip(recent, recent[1:], strict=False)
            ):
                raise SolveError(
                    "the local-equilibrium fabric fixed point diverges: max |dA| grew over "
                    f"{GROWTH_ITERATIONS} successive iterations ({', '.join(f'{c:.2e}' for c in recent)}): "
                    "use SolverOptions(fabric_solver='pseudo_time') (docs/stability.md, 'Steady fabric')"
                )
        raise SolveError(
            f"the fabric fixed point did not converge in {self.options.fabric_max_it} iterations (last max "
            f"|dA| = {change:.3e} > fabric_tol = {self.options.fabric_tol:g}); on curved streamlines use "
            "SolverOptions(fabric_solver='pseudo_time') (docs/stability.md, 'Steady fabric')"
        )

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

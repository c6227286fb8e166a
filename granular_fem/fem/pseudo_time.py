"""The steady fabric by pseudo-time continuation: the coupled transient problem marched to steady state.

The local-equilibrium fabric A = A_ss(L) of :mod:`granular_fem.fem.steady`
depends only on the direction of L, so where |D| → 0 (free surfaces, plugs,
stagnant corners) it is set by whatever gradient the discretisation leaves
there, and its fixed point can diverge (the inclined layer on triangles,
docs/stability.md section "Steady fabric"). The steady state of the
*transient* problem has no such defect:

    ρ ∂v/∂t = div T(v, p, A) + ρ g,    ∂A/∂t + (v·∇)A = RHS(A, L),

marched in a pseudo-time s with BDF1 and the implicit momentum-fabric
coupling of :class:`~granular_fem.fem.transient.TransientFlow` (exponential
fabric integrator, exact for frozen L; upwind DG transport of A, BDF1 in
time, where the mesh has inflow and outflow boundaries, not with periodic
sides). The transport is what makes the steady fabric defined where |D| → 0:
without it the march's steady state is the local-equilibrium fixed point
again, and on the inclined layer the pointwise-fabric transient drifts away
from the exact state from the lateral sides (max |ΔA| per unit strain rising
from 5e-2 to 1.6e-1 over 100 steps on 4 crossed cells). Nadler's
RHS is proportional to L, so where |D| → 0 the fabric keeps what it has (the
initial fabric, or what the flow carried in): rigid zones are left
undetermined by the steady equations and the march writes that value there.
Precisely: a node with |L| ≪ γ̇_c (below) sees the strain σ |L|/γ̇_c over a
march of total strain σ (σ = 1-50 in the inclined layer), so its fabric
moves from the value it had toward A_ss(L) by that fraction of an e-folding
at most; ``PseudoTimeResult.strain`` reports σ.

Step control (switched evolution relaxation, Mulder & van Leer 1985): the
step is measured in strain, Δσ = Δt γ̇_c with γ̇_c the largest nodal |L|, and

    Δσ_{k+1} = Δσ_k · clip(r_{k-1}/r_k, 1/2, 2),    Δσ ≤ ``max_strain_step``,

with r_k the rate of change below. The bound matters: the exponential step
Φ_Δt(A; L) tends to A_ss(L) as Δt|L| → ∞, so an unbounded step turns the
march back into the local-equilibrium fixed point it replaces.

Steady-state test (both, after a step):

    ‖v^{k+1} - v^k‖ / (Δσ ‖v^{k+1}‖) < ``tol``   and   max |A^{k+1} - A^k| / Δσ < ``tol``,

changes per unit strain of the fastest node (norms of the owned dof vectors,
reduced over ranks). After it passes, one steady momentum solve at the
marched fabric removes the inertia left by the last step.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from mpi4py import MPI

from .. import _compat as C
from .solver import SolveError

if TYPE_CHECKING:
    from .steady import SteadyFlow
    from .transient import TransientFlow

__all__ = ["PseudoTime", "PseudoTimeResult", "march_to_steady", "transient_twin"]


@dataclass(frozen=True)
class PseudoTime:
    """Settings of the pseudo-time continuation (strain units: Δσ = Δt · max |L|).

    Attributes:
        first_strain_step: Δσ of the first step (dimensionless), > 0.
        max_strain_step: the largest Δσ (dimensionless), > 0: bounds how far
            the exponential step moves toward A_ss(L) in one step.
        tol: steady-state tolerance on the changes per unit strain, > 0.
        max_steps: step limit (an error if the test has not passed by then).
        max_rising: stop (an error) when the rate of change has grown over this
            many successive steps: the march is leaving the steady state.
        advect: transport the fabric, (v·∇)A; None: on unless the problem has
            periodic sides (the transport does not support them).
        inflow_fabric: the fabric entering through inflow boundaries when
            advecting, a (d, d) array (None: isotropic).
    """

    first_strain_step: float = 0.05
    max_strain_step: float = 2.0
    tol: float = 1e-6
    max_steps: int = 400
    max_rising: int = 12
    advect: bool | None = None
    inflow_fabric: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("first_strain_step", "max_strain_step", "tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"PseudoTime: {name} = {v!r} must be a positive number")
        for name in ("max_steps", "max_rising"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"PseudoTime: {name} = {v!r} must be a positive integer")


@dataclass
class PseudoTimeResult:
    """What the march did.

    Attributes:
        steps: pseudo-time steps taken.
        strain: total strain Σ Δσ marched.
        velocity_change: the last ‖Δv‖/(Δσ‖v‖).
        fabric_change: the last max |ΔA|/Δσ.
        strain_steps: Δσ of every step.
    """

    steps: int = 0
    strain: float = 0.0
    velocity_change: float = math.inf
    fabric_change: float = math.inf
    strain_steps: list[float] = dataclasses.field(default_factory=list)


def _rate_scale(problem: SteadyFlow | TransientFlow) -> float:
    """γ̇_c = max over the fabric nodes of |L| (1/s), reduced over ranks."""
    fabric = problem.fabric
    assert fabric is not None  # the march and the twin are for problems with fabric
    L = fabric.velocity_gradient()[: fabric.num_owned]
    local = float(np.sqrt(np.einsum("nij,nij->n", L, L)).max(initial=0.0))
    return problem.domain.comm.allreduce(local, op=MPI.MAX)


def _norm2(x: np.ndarray, comm: Any) -> float:
    return math.sqrt(comm.allreduce(float(x @ x), op=MPI.SUM))


def transient_twin(
    steady: SteadyFlow, advect: bool, inflow_fabric: np.ndarray | None = None
) -> TransientFlow:
    """The BDF1 transient twin of ``steady`` (a SteadyFlow with fabric), started from its v, p and A.

    Same mesh, material, conditions, body force, density and options (the
    options prefix gets ``pseudo_time_``); implicit momentum-fabric coupling;
    ``advect``: transport the fabric, with ``inflow_fabric`` entering (None:
    isotropic). Every step is given its own Δt (``twin.step(dt)``).
    """
    from .stepping import TimeStepping
    from .transient import TransientFlow

    options = steady.options
    if options.prefix is not None:
        options = dataclasses.replace(options, prefix=options.prefix + "pseudo_time_")
    # dt and t_end are placeholders: every step is given its own Δt; BDF1 transport (L-stable,
    # first order: the steady state is all that matters) damps the period-2 flip that the
    # default SDIRK2 transport left at the outflow corner of the inclined layer (max |ΔA| 3e-4)
    stepping = TimeStepping(dt=1.0, t_end=1.0, scheme="bdf1", advect_fabric=advect, advection_scheme="bdf1")
    twin = TransientFlow(
        steady.domain,
        steady.material,
        steady.conditions,
        stepping,
        inflow_fabric=inflow_fabric if advect else None,
        body_force=steady.body_force,
        density=steady.density,
        options=options,
        periodic=steady.periodic,
    )
    twin.w.x.array[:] = steady.w.x.array
    twin.w.x.scatter_forward()
    for dst in (twin.w_n, twin.w_nm1):
        dst.x.array[:] = twin.w.x.array
    assert twin.fabric is not None and steady.fabric is not None  # a twin is for problems with fabric
    twin.fabric.set(steady.fabric.values())
    return twin


def march_to_steady(steady: SteadyFlow, settings: PseudoTime) -> PseudoTimeResult:
    """March ``steady`` (a SteadyFlow with fabric) to steady state in pseudo-time; update it in place.

    The transient twin of ``steady`` (same mesh, material, conditions, body
    force, density, options; BDF1, implicit coupling) starts from the steady
    problem's current v, p and A; the final state is copied back.

    Raises:
        SolveError: a step failed after its halvings, or the steady-state test
            did not pass within ``settings.max_steps``.
    """
    from .stepping import TransientError

    comm = steady.domain.comm
    advect = (steady.periodic is None) if settings.advect is None else settings.advect
    twin = transient_twin(steady, advect, settings.inflow_fabric)
    assert twin.fabric is not None and steady.fabric is not None  # the march is for problems with fabric
    _, vmap = C.collapse(twin.W.sub(0))
    vmap = np.asarray(vmap)
    n_owned = twin.W.dofmap.index_map.size_local * twin.W.dofmap.index_map_bs
    vmap = vmap[vmap < n_owned]
    n_fab = twin.fabric.num_owned
    fabric = twin.fabric

    out = PseudoTimeResult()
    strain_step, r_prev, rising = settings.first_strain_step, None, 0
    try:
        for k in range(1, settings.max_steps + 1):
            rate = max(_rate_scale(twin), float(steady.law.delta))
            v_old = twin.w.x.array[vmap].copy()
            A_old = fabric.values()[:n_fab].copy()
            try:
                info = twin.step(strain_step / rate)
            except TransientError as exc:
                raise SolveError(
                    f"pseudo-time continuation: step {k} (strain step {strain_step:.3g}) failed: {exc}"
                ) from exc
            taken = info.dt * rate
            v_new = twin.w.x.array[vmap]
            dv = _norm2(v_new - v_old, comm) / (taken * max(_norm2(v_new, comm), 1e-300))
            dA = float(np.abs(fabric.values()[:n_fab] - A_old).max(initial=0.0))
            dA = comm.allreduce(dA, op=MPI.MAX) / taken
            out.steps, out.strain = k, out.strain + taken
            out.velocity_change, out.fabric_change = dv, dA
            out.strain_steps.append(taken)
            if dv < settings.tol and dA < settings.tol:
                break
            r = max(dv, dA)
            rising = rising + 1 if r_prev is not None and r > r_prev else 0
            if rising >= settings.max_rising:
                raise SolveError(
                    f"pseudo-time continuation: the rate of change grew over {rising} successive steps "
                    f"(now ‖Δv‖/(Δσ‖v‖) = {dv:.2e}, max|ΔA|/Δσ = {dA:.2e}, after strain {out.strain:.3g}): "
                    "the state moves away from steady, so the steady state is unstable here or the law "
                    "is ill-posed at this state (docs/stability.md 8, 'Steady fabric'); a march from "
                    "another start, a coarser mesh or a well-posed law may reach one"
                )
            factor = 2.0 if r_prev is None else min(2.0, max(0.5, r_prev / max(r, 1e-300)))
            strain_step = min(settings.max_strain_step, taken * factor)
            r_prev = r
        else:
            raise SolveError(
                f"pseudo-time continuation did not reach steady state in {settings.max_steps} steps "
                f"(strain {out.strain:.3g}; last ‖Δv‖/(Δσ‖v‖) = {out.velocity_change:.2e}, "
                f"max|ΔA|/Δσ = {out.fabric_change:.2e} > tol = {settings.tol:g}): the flow may be "
                "unsteady; raise PseudoTime.max_steps or run TransientFlow and look at the history"
            )
        steady.w.x.array[:] = twin.w.x.array
        steady.w.x.scatter_forward()
        steady.fabric.set(twin.fabric.values())
    finally:
        twin.solver.destroy()
    return out

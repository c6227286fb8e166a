"""The calibration box's steady fabric fixed point, and a probe of its stability.

The steady fabric of a :class:`~granular_fem.fem.steady.SteadyFlow` is the
local equilibrium A = A_ss(L), reached by the fixed point
A_{k+1} = A_ss(L(v(A_k))): a momentum solve at frozen fabric, then
:meth:`~granular_fem.fem.steady.SteadyFlow.update_local_fabric`. The box drives
that same update with its own loop (:func:`box_fixed_point`), because it asks
more of it than ``SteadyFlow.solve`` does: it starts from the 0-D fabric; every
momentum solve, the last included, takes at least one Newton step, so that no
fabric change is absorbed by the SNES absolute tolerance; and where the fixed
point does not converge it reports so with its fabric changes and keeps the
homogeneous state at the 0-D fabric, instead of raising. The probe
(:func:`probe_fabric_fixed_point`) then measures the gain of the fixed point at
the converged state (docs/validation.md, "The calibration box's fabric fixed
point").

Where the cheap local fixed point does not settle (it is unstable at most
elongated states, gain > 1), the box falls back to the pseudo-time march of
``SolverOptions(fabric_solver="pseudo_time")``
(:func:`~granular_fem.fem.pseudo_time.march_to_steady`: the coupled transient
marched to steady state) from the homogeneous flow at the 0-D fabric. Whether
that steady state is stable is a question for the coupled dynamics, not for the
fixed point (whose gain G relates to the transient's Jacobian J = ∂F/∂A (1 - G)
only when the fabric relaxes at one scalar rate): :func:`probe_transient`
perturbs the fabric by ε and marches the transient at a fixed strain step, and
its growth rate per unit strain says whether the homogeneous state is stable
(λ < 0) or a real instability of the coupled problem (λ > 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from ..fem.steady import SteadyFlow

__all__ = [
    "BOX_PETSC_OPTIONS",
    "BOX_FABRIC_TOL",
    "PROBE_EPSILON",
    "PROBE_RTOL",
    "PROBE_STRAIN_STEP",
    "FabricMethod",
    "TransientProbing",
    "BoxFixedPoint",
    "box_fixed_point",
    "FixedPointProbe",
    "probe_fabric_fixed_point",
    "TransientProbe",
    "probe_transient",
]

BOX_PETSC_OPTIONS = {"snes_force_iteration": True, "snes_atol": 1e-12}
"""SNES options of the box: at least one Newton step per momentum solve (a fabric update
changes the residual by less than the default absolute tolerance 1e-10 near the solution,
which would otherwise end the solve at once and stop the fixed point without iterating it)."""

BOX_FABRIC_TOL = 1e-9
"""The box's fixed-point tolerance on max |ΔA| (A is O(1), so it is a relative test), the tightest
the fixed point reaches with the momentum solved to the SNES tolerances (docs/validation.md)."""

PROBE_EPSILON = 1e-6
"""Size of the fabric perturbation of the fixed-point probe (max |δA|)."""

PROBE_RTOL = 1e-4
"""The probe stops once the fabric change is below PROBE_RTOL · PROBE_EPSILON (it came back)."""

PROBE_STRAIN_STEP = 0.5
"""The strain step Δσ = Δt |γ̇_w| of the transient probe (:func:`probe_transient`)."""

PROBE_COUPLING_PASSES = 12
"""Staggered momentum-fabric passes a probe step may take (the twin's default is 30): a step
whose passes have not converged by then is diverging (fixed-point gains of 7-19 at the failing
states), and the probe moves on to half the strain step."""

PROBE_STEP_HALVINGS = 2
"""Where a probe step fails (the twin's staggered momentum-fabric passes diverge at Δσ), the probe
is run again with Δσ/2, up to this many times (Δσ = 0.5, 0.25, 0.125)."""

FabricMethod = Literal["local", "pseudo_time"]
"""How the box's steady fabric was found: the local fixed point, or the pseudo-time march."""

TransientProbing = Literal["fallback", "all", "none"]
"""Where the box runs :func:`probe_transient`: where pseudo-time gave the fabric, everywhere, nowhere."""


@dataclass(frozen=True)
class BoxFixedPoint:
    """The box's steady fabric (:func:`box_fixed_point`).

    Attributes:
        converged: the local fixed point met max |ΔA| ≤ :data:`BOX_FABRIC_TOL`, or
            the pseudo-time march passed its steady-state test.
        iterations: fabric updates of the local fixed point.
        changes: max |ΔA| of each of those updates.
        newton_iterations: Newton iterations of each momentum solve.
        method: which one gave the fabric (``"pseudo_time"`` only where the local
            fixed point did not settle).
        final_change: max |ΔA| of the last fabric update (local) or of the last
            pseudo-time step.
        pseudo_time_steps: steps of the march (0 if not run).
        failure: why the march failed, or None.
    """

    converged: bool
    iterations: int
    changes: list[float]
    newton_iterations: list[int]
    method: FabricMethod = "local"
    final_change: float = float("nan")
    pseudo_time_steps: int = 0
    failure: str | None = None


def _restore(problem: SteadyFlow, w: np.ndarray, A: np.ndarray) -> None:
    """Set the problem's (v, p) dof vector and fabric back to saved values."""
    assert problem.fabric is not None
    problem.fabric.set(A)
    problem.w.x.array[:] = w
    problem.w.x.scatter_forward()


def box_fixed_point(problem: SteadyFlow, max_it: int = 25) -> BoxFixedPoint:
    """The steady fabric of the box, from the fabric already set (the 0-D one).

    Momentum solve (at least one Newton step, :data:`BOX_PETSC_OPTIONS`), then
    A ← A_ss(L) and another momentum solve, until max |ΔA| ≤ :data:`BOX_FABRIC_TOL`.
    It stops early when the change has grown three times in a row to 100 times the
    tolerance (the fixed point is unstable there, :func:`probe_fabric_fixed_point`;
    below that the changes are round-off of the momentum solve). It then restores
    the state of the first momentum solve (the homogeneous flow at the 0-D fabric)
    and marches the coupled transient from there to steady state
    (:func:`~granular_fem.fem.pseudo_time.march_to_steady`, default
    :class:`~granular_fem.fem.pseudo_time.PseudoTime`), followed by a steady
    momentum solve at the marched fabric. If the march fails, the first momentum
    solve's state is kept and the result is flagged unconverged.
    """
    from ..fem.pseudo_time import PseudoTime, march_to_steady
    from ..fem.solver import SolveError

    fabric = problem.fabric
    assert fabric is not None  # the box carries a fabric when its law needs one
    newton = [problem.solver.solve()]
    first_w, first_A = problem.w.x.array.copy(), fabric.values()
    changes: list[float] = []
    for _ in range(max_it):
        change = problem.update_local_fabric()
        newton.append(problem.solver.solve())
        changes.append(change)
        if change <= BOX_FABRIC_TOL:
            return BoxFixedPoint(True, len(changes), changes, newton, "local", change)
        growing = len(changes) >= 4 and all(b > a for a, b in zip(changes[-4:-1], changes[-3:], strict=True))
        if growing and change > 100.0 * BOX_FABRIC_TOL:
            break
    _restore(problem, first_w, first_A)
    try:
        march = march_to_steady(problem, PseudoTime())
        newton.append(problem.solver.solve())
    except SolveError as exc:
        _restore(problem, first_w, first_A)
        return BoxFixedPoint(False, len(changes), changes, newton, "pseudo_time", failure=str(exc))
    final = march.fabric_change * march.strain_steps[-1]
    return BoxFixedPoint(True, len(changes), changes, newton, "pseudo_time", final, march.steps)


@dataclass(frozen=True)
class FixedPointProbe:
    """The steady fabric fixed point perturbed at its converged state (:func:`probe_fabric_fixed_point`).

    Attributes:
        gain: geometric mean of the ratios of the last three successive fabric
            changes max |A_{k+1} - A_k| (the first iterations carry the
            perturbation's non-dominant modes).
        stable: gain < 1 (the fixed point contracts), or the change fell below
            :data:`PROBE_RTOL` ε; False also if a momentum solve failed.
        iterations: fixed-point iterations run.
        deviations: ε, then the fabric change max |A_{k+1} - A_k| of each iteration.
        multiplier: the signed ratio ⟨ΔA_{k+1}, ΔA_k⟩/⟨ΔA_k, ΔA_k⟩ of the last
            iteration: the dominant eigenvalue of the fixed-point map if it is real.
            Below -1 the iteration overshoots and under-relaxation would converge;
            above 1 no under-relaxation helps (1 + ω(μ - 1) > 1), and a fabric
            relaxing towards A_ss(L) at one scalar rate would move away from the
            homogeneous state (whether Nadler's equation itself does depends on its
            Jacobian in A, which the probe does not measure).
        failure: why the probe stopped early (a momentum solve failed), or None.
    """

    gain: float
    stable: bool
    iterations: int
    deviations: list[float]
    multiplier: float = float("nan")
    failure: str | None = None


def _hash_field(X: np.ndarray) -> np.ndarray:
    """A deterministic pseudo-random number in [-1, 1) per point (the same on any number of ranks)."""
    h = np.sin(X @ np.array([12.9898, 78.233, 37.719]) + 0.5) * 43758.5453
    return 2.0 * (h - np.floor(h)) - 1.0


def _perturbation(problem: SteadyFlow) -> np.ndarray:
    """A traceless symmetric fabric perturbation of size max |δA| = ε, pseudo-random per DG node."""
    from mpi4py import MPI

    fabric = problem.fabric
    assert fabric is not None
    X = fabric.space.tabulate_dof_coordinates()[: fabric.num_nodes]
    dA = np.zeros((fabric.num_nodes, 3, 3))
    for k, (i, j) in enumerate(((0, 0), (1, 1), (0, 1), (0, 2), (1, 2))):
        r = _hash_field(X + 0.37 * k)
        dA[:, i, j] += r
        if i != j:
            dA[:, j, i] += r
    dA[:, 2, 2] -= dA[:, 0, 0] + dA[:, 1, 1]
    size = problem.domain.comm.allreduce(float(np.abs(dA[: fabric.num_owned]).max(initial=0.0)), op=MPI.MAX)
    return dA * (PROBE_EPSILON / size)


def probe_fabric_fixed_point(problem: SteadyFlow, max_it: int = 8) -> FixedPointProbe:
    """Perturb the converged fabric by ε and iterate the steady fixed point: does it come back?

    Near its converged state the deviation δA_k of the fixed point
    A_{k+1} = A_ss(L(v(A_k))) obeys δA_{k+1} ≈ G δA_k; the ratio of successive
    max |δA_k| tends to the spectral radius of G (power iteration). The
    perturbation is traceless, symmetric, ε = :data:`PROBE_EPSILON` in size,
    pseudo-random per DG node (from its coordinates). Each momentum solve takes at
    least one Newton step (:data:`BOX_PETSC_OPTIONS`). The problem's velocity and
    fabric are restored afterwards.
    """
    from mpi4py import MPI

    from ..fem.solver import SolveError

    comm = problem.domain.comm
    fabric = problem.fabric
    assert fabric is not None  # probed only where the box carries a fabric
    n_own = fabric.num_owned
    A_h = fabric.values()
    w_backup = problem.w.x.array.copy()
    dA = _perturbation(problem)
    fabric.set(A_h + dA)
    changes, failure, multiplier = [PROBE_EPSILON], None, float("nan")
    prev = dA[:n_own]
    for _ in range(max_it):
        try:
            problem.solver.solve()
        except SolveError as exc:
            failure = f"momentum solve failed in the probe: {exc}"
            break
        A_old = fabric.values()
        change = problem.update_local_fabric()
        delta = (fabric.values() - A_old)[:n_own]
        num = comm.allreduce(float(np.sum(delta * prev)), op=MPI.SUM)
        den = comm.allreduce(float(np.sum(prev * prev)), op=MPI.SUM)
        multiplier, prev = num / den if den > 0 else float("nan"), delta
        changes.append(change)
        if change < PROBE_RTOL * PROBE_EPSILON or change > 1e4 * PROBE_EPSILON:
            break
    fabric.set(A_h)
    problem.w.x.array[:] = w_backup
    problem.w.x.scatter_forward()
    n = len(changes) - 1
    if n >= 4:
        gain = (changes[-1] / changes[-4]) ** (1.0 / 3.0)
    elif n >= 1:
        gain = (changes[-1] / changes[0]) ** (1.0 / n)
    else:
        gain = float("nan")
    stable = failure is None and (gain < 1.0 or changes[-1] < PROBE_RTOL * PROBE_EPSILON)
    return FixedPointProbe(float(gain), bool(stable), n, changes, float(multiplier), failure)


@dataclass(frozen=True)
class TransientProbe:
    """The coupled transient linearised at the box's steady state (:func:`probe_transient`).

    Attributes:
        growth_rate: the largest real part of the Ritz growth rates λ (per unit
            strain): λ > 0, the steady state is unstable under the coupled dynamics.
        uncertainty: |λ|'s error estimate, residual/(|μ|² Δσ) (dλ = dμ/(μ² Δσ),
            |dμ| ≤ residual for a normal map).
        stable: True if growth_rate + uncertainty < 0, False if growth_rate -
            uncertainty > 0, None if the probe cannot tell (its steps failed at every
            strain step tried, or the rate is within its uncertainty of 0).
        rates: the Ritz growth rates λ = (1 - 1/μ)/Δσ, rightmost first, as
            (real, imaginary) pairs (μ: the Ritz values of the step map).
        residual: ‖(Φ' - μ) y‖ of the rightmost Ritz pair (unit y; the Arnoldi
            estimate |h_{m+1,m} e_m·y|): how well its μ is converged.
        steps: transient steps taken (the Krylov dimension, plus the base step).
        failure: why the probe stopped (a step failed), or None.
        strain_step: the strain step Δσ of the probe's transient steps.
    """

    growth_rate: float
    uncertainty: float
    stable: bool | None
    rates: list[tuple[float, float]]
    residual: float
    steps: int
    failure: str | None = None
    strain_step: float = PROBE_STRAIN_STEP


def _step_map(
    problem: SteadyFlow, rate: float, strain_step: float
) -> tuple[Callable[[np.ndarray], np.ndarray], np.ndarray, Callable[[], None]]:
    """Φ(x): one BDF1 step of strain ``strain_step`` of the transient twin, on scaled state vectors.

    x = (w/s, A) over the owned dofs of the mixed (v, p) space and the owned fabric
    nodes, s = max |w| at the steady state (v scaled to O(1), like A). Returns
    (Φ, x_h, destroy): the map, the steady state's vector and the twin's clean-up.
    """
    from mpi4py import MPI

    from ..fem.pseudo_time import transient_twin

    twin = transient_twin(problem, advect=False)
    # a failed step ends the probe at this Δσ: fail at once instead of retrying smaller
    # steps; PROBE_COUPLING_PASSES bounds the staggered passes of a step that diverges
    twin.stepping = replace(twin.stepping, max_halvings=0, coupling_max_it=PROBE_COUPLING_PASSES)
    fabric = twin.fabric
    assert fabric is not None
    n_w = twin.W.dofmap.index_map.size_local * twin.W.dofmap.index_map_bs
    n_A, d = fabric.num_owned, fabric.dim
    speed = float(np.abs(twin.w.x.array[:n_w]).max(initial=0.0))  # the largest of |v|, p: the wall speed
    speed = problem.domain.comm.allreduce(speed, op=MPI.MAX) or 1.0
    dt = strain_step / rate

    def pack() -> np.ndarray:
        return np.concatenate([twin.w.x.array[:n_w] / speed, fabric.values()[:n_A].ravel()])

    def phi(x: np.ndarray) -> np.ndarray:
        for dst in (twin.w, twin.w_n, twin.w_nm1):  # w_nm1 = w_n: the predictor starts from w_n
            dst.x.array[:n_w] = x[:n_w] * speed
            dst.x.scatter_forward()
        A = fabric.values()
        A[:n_A] = x[n_w:].reshape(n_A, d, d)
        fabric.set(A)
        twin.step(dt)  # raises TransientError where the step fails (no halvings)
        return pack()

    return phi, pack(), twin.solver.destroy


def probe_transient(problem: SteadyFlow, rate: float, krylov: int = 10) -> TransientProbe:
    """The rightmost growth rates of the coupled transient at the box's steady state (Arnoldi).

    The state x = (v, p, A) of the BDF1 transient twin
    (:func:`~granular_fem.fem.pseudo_time.transient_twin`; no fabric transport: the
    box is periodic and homogeneous) near the steady state x_h evolves as
    δx_{k+1} = Φ' δx_k, Φ the step of strain Δσ = :data:`PROBE_STRAIN_STEP`
    (Δt = Δσ/``rate``, ``rate`` = |γ̇_w|). Φ' is applied by finite differences,
    Φ'q ≈ (Φ(x_h + εq) - Φ(x_h))/ε with ε = :data:`PROBE_EPSILON`, in ``krylov``
    steps of Arnoldi (modified Gram-Schmidt, inner products over all ranks) from
    the fixed-point probe's fabric perturbation. Each Ritz value μ gives the
    growth rate λ = (1 - 1/μ)/Δσ of a mode e^{λσ} (BDF1: μ = 1/(1 - λΔσ), exact for
    a linear mode), so the rates are those of the time-continuous dynamics (up to
    the spatial discretisation). Ritz values |μ| < 1/2 are left out: they are the
    fast-decaying modes, the pressure (no state of its own: μ = 0, where the
    finite-difference noise would map to any λ) and modes with λΔσ > 3, which
    BDF1 damps (|μ| < 1 for λΔσ > 2) and Arnoldi does not resolve; the probe
    sees growth rates up to 3/Δσ = 6 per unit strain. Unlike a power iteration,
    Arnoldi separates a weakly growing mode from the slow decaying ones of the
    momentum diffusion. The problem is not changed.

    Where a step of the probe fails (the twin's staggered passes do not converge at
    that Δσ), the probe is repeated with Δσ/2, up to :data:`PROBE_STEP_HALVINGS`
    times; if every step size fails, ``stable`` is None (not decided) and
    ``failure`` says why.
    """
    strain_step = PROBE_STRAIN_STEP
    for _ in range(PROBE_STEP_HALVINGS):
        probe = _probe_transient_at(problem, rate, krylov, strain_step)
        if probe.failure is None:
            return probe
        strain_step /= 2
    return _probe_transient_at(problem, rate, krylov, strain_step)


def _probe_transient_at(problem: SteadyFlow, rate: float, krylov: int, strain_step: float) -> TransientProbe:
    """:func:`probe_transient` with the strain step Δσ = ``strain_step``."""
    from mpi4py import MPI

    from ..fem.stepping import TransientError

    comm = problem.domain.comm
    assert problem.fabric is not None  # probed only where the box carries a fabric

    def dot(a: np.ndarray, b: np.ndarray) -> float:
        return comm.allreduce(float(a @ b), op=MPI.SUM)

    phi, x_h, destroy = _step_map(problem, rate, strain_step)
    n_w = x_h.size - problem.fabric.num_owned * problem.fabric.dim**2
    start = np.zeros_like(x_h)
    start[n_w:] = _perturbation(problem)[: problem.fabric.num_owned].ravel()
    V, H = [start / np.sqrt(dot(start, start))], np.zeros((krylov + 1, krylov))
    failure, steps = None, 0
    try:
        base = phi(x_h)
        steps = 1
        for j in range(krylov):
            w = (phi(x_h + PROBE_EPSILON * V[j]) - base) / PROBE_EPSILON
            steps += 1
            for i in range(j + 1):
                H[i, j] = dot(w, V[i])
                w = w - H[i, j] * V[i]
            H[j + 1, j] = np.sqrt(dot(w, w))
            if H[j + 1, j] < 1e-12:
                break
            V.append(w / H[j + 1, j])
    except TransientError as exc:
        failure = f"transient step failed in the probe: {exc}"
    finally:
        destroy()
    m = steps - 1
    mu, Y = np.linalg.eig(H[:m, :m]) if m >= 1 else (np.zeros(0), np.zeros((0, 0)))
    keep = np.flatnonzero(np.abs(mu) >= 0.5)
    if failure is not None or keep.size == 0:  # failed: no rate to report, the verdict is open
        nan, why = float("nan"), failure or "no Ritz value |μ| ≥ 1/2"
        return TransientProbe(nan, nan, None, [], nan, steps, why, strain_step)
    lam = (1.0 - 1.0 / mu[keep]) / strain_step
    order = np.argsort(-lam.real)
    k = int(keep[order[0]])
    residual = float(abs(H[m, m - 1] * Y[m - 1, k]) / np.linalg.norm(Y[:, k]))
    growth = float(lam[order[0]].real)
    uncertainty = residual / (abs(mu[k]) ** 2 * strain_step)
    stable: bool | None = None
    if growth - uncertainty > 0.0:
        stable = False
    elif growth + uncertainty < 0.0:
        stable = True
    rates = [(float(lam[i].real), float(lam[i].imag)) for i in order[:4]]
    return TransientProbe(growth, uncertainty, stable, rates, residual, steps, None, strain_step)

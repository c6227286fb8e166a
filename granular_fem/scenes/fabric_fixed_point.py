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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..fem.steady import SteadyFlow

__all__ = [
    "BOX_PETSC_OPTIONS",
    "BOX_FABRIC_TOL",
    "PROBE_EPSILON",
    "PROBE_RTOL",
    "BoxFixedPoint",
    "box_fixed_point",
    "FixedPointProbe",
    "probe_fabric_fixed_point",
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


@dataclass(frozen=True)
class BoxFixedPoint:
    """The box's steady fabric fixed point (:func:`box_fixed_point`).

    Attributes:
        converged: max |ΔA| ≤ :data:`BOX_FABRIC_TOL` was reached.
        iterations: fabric updates made.
        changes: max |ΔA| of each update.
        newton_iterations: Newton iterations of each momentum solve.
    """

    converged: bool
    iterations: int
    changes: list[float]
    newton_iterations: list[int]


def box_fixed_point(problem: SteadyFlow, max_it: int = 25) -> BoxFixedPoint:
    """The steady fabric fixed point of the box, from the fabric already set (the 0-D one).

    Momentum solve (at least one Newton step, :data:`BOX_PETSC_OPTIONS`), then
    A ← A_ss(L) and another momentum solve, until max |ΔA| ≤ :data:`BOX_FABRIC_TOL`.
    It stops early when the change has grown three times in a row to 100 times the
    tolerance (the fixed point is unstable there, :func:`probe_fabric_fixed_point`;
    below that the changes are round-off of the momentum solve), and then restores
    the state of the first momentum solve (the homogeneous flow at the 0-D fabric),
    so that the stresses reported are those, flagged as unconverged.
    """
    fabric = problem.fabric
    assert fabric is not None  # the box carries a fabric when its law needs one
    newton = [problem.solver.solve()]
    first_w, first_A = problem.w.x.array.copy(), fabric.values()
    changes: list[float] = []
    converged = False
    for _ in range(max_it):
        change = problem.update_local_fabric()
        newton.append(problem.solver.solve())
        changes.append(change)
        if change <= BOX_FABRIC_TOL:
            converged = True
            break
        growing = len(changes) >= 4 and all(b > a for a, b in zip(changes[-4:-1], changes[-3:], strict=True))
        if growing and change > 100.0 * BOX_FABRIC_TOL:
            break
    if not converged:
        fabric.set(first_A)
        problem.w.x.array[:] = first_w
        problem.w.x.scatter_forward()
    return BoxFixedPoint(converged, len(changes), changes, newton)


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

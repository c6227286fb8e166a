"""Pointwise diagnostics of a flow: dissipation, rate sensitivity, roughness, confinement.

Evaluated at the nodes of a DG0/DG1 space after every accepted step of a
transient problem: the dissipation density T:D (thesis 3.14, MODEL.md 3),
the fraction of flowing nodes where the law is ill-posed (N : ∂τ/∂γ̇ < 0 at
fixed A and p, MODEL.md 7), the grid-scale roughness of the velocity
gradient (docs/stability.md 9d) and the largest principal deviatoric stress
over p (loss of confinement, docs/stability.md 9a). The messages a transient
run warns, stops or fails with are written here, each short, naming the cause
and the fix and pointing to the section of the docs that explains it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..backend import NUMPY, UFL
from ..n1_stress import AnyStressLaw, law_deviatoric_stress, law_dissipation_density
from . import forms
from .stepping import TransientError

if TYPE_CHECKING:
    from .transient import TransientFlow

__all__ = [
    "GRID_SCALE_ROUGHNESS",
    "EventKind",
    "NodalDiagnostics",
    "StateEvent",
    "rate_independent",
    "negative_dissipation",
    "grid_scale_growth",
    "ill_posed",
    "ill_posed_growth",
    "rate_independent_notice",
    "PERIODIC_ADVECTION",
    "step_failed",
    "coupling_failed",
]

#: Roughness above which, where the law is ill-posed, the growth is called grid-scale.
GRID_SCALE_ROUGHNESS = 1e-3


EventKind = Literal["negative_dissipation", "grid_scale_growth", "ill_posed"]
"""The criteria a transient run records in its events (:class:`StateEvent`)."""


@dataclass(frozen=True)
class StateEvent:
    """The first time a run's state left what the law and the mesh can be trusted with.

    Attributes:
        t: time at which the criterion first fired (s).
        kind: which criterion: "negative_dissipation", "grid_scale_growth" or "ill_posed".
        message: what was seen, and what to change.
    """

    t: float
    kind: EventKind
    message: str


def negative_dissipation(dmin: float, where: tuple, t: float) -> str:
    """The message of a negative dissipation density T:D < 0 (thesis 3.14 fails; MODEL.md 3)."""
    return (
        f"negative dissipation density T:D = {dmin:.3e} W/m³ at x = {np.round(where, 4).tolist()}, "
        f"t = {t:.4g}: the law does negative work there (MODEL.md 3); StepInfo.min_dissipation has it"
    )


def grid_scale_growth(t: float, r_min: float, rough: float) -> str:
    """The message of grid-scale growth where the law is not ill-posed in the rate (docs/stability.md 9d)."""
    return (
        f"grid-scale growth at t = {t:.4g}: the velocity-gradient roughness rose from {r_min:.2e} to "
        f"{rough:.2e} (fabric softening or oblique short waves, docs/stability.md 9d); values from here on "
        "depend on the mesh: refine it to check; the run continues"
    )


def ill_posed(t: float, frac: float) -> str:
    """The message of a law ill-posed in the rate (dτ/dγ̇ < 0 at fixed p and A; MODEL.md 7)."""
    return (
        f"the law is ill-posed for the state at t = {t:.4g}: dτ/dγ̇ < 0 at fixed p and fabric at "
        f"{100 * frac:.1f} % of the flowing nodes (the 'rate' ν-weight with ν < 0; MODEL.md 7, "
        "docs/stability.md); use nu_weight='unit', or on_ill_posed='warn' to continue"
    )


def ill_posed_growth(t: float, r_min: float, rough: float, frac: float) -> str:
    """The message of grid-scale growth while the law is ill-posed: the run stops."""
    return (
        f"grid-scale growth at t = {t:.4g}: roughness {r_min:.2e} -> {rough:.2e} while the law is "
        f"ill-posed at {100 * frac:.0f} % of the flowing nodes (dτ/dγ̇ < 0, MODEL.md 7); the solution is "
        "no longer meaningful and was not continued"
    )


#: Why a transient problem refuses fabric advection with periodic sides, and what to do.
PERIODIC_ADVECTION = (
    "TransientFlow: fabric advection does not support periodic sides (the periodic inlet would "
    "be fed the inflow fabric); switch advect_fabric off where (v·grad)A = 0, as in plane shear"
)


def step_failed(t: float, halvings: int, dt: float, error: Exception) -> str:
    """The message of a time step that failed at every step size it tried."""
    return f"time step from t = {t:.6g} failed after {halvings} halvings (last dt = {dt:.3g}): {error}"


def coupling_failed(passes: int, change: float, tol: float) -> str:
    """The message of a momentum-fabric fixed point that did not converge within a step."""
    return (
        f"the momentum-fabric coupling did not converge in {passes} passes "
        f"(max |dA| = {change:.2e} > coupling_tol = {tol:g})"
    )


class NodalDiagnostics:
    """Dissipation density and the rate-sensitivity criterion at the nodes of a DG space.

    The dissipation density T:D is the core's closed formula (UFL namespace);
    the rate sensitivity N : ∂τ/∂γ̇ at fixed A and p is evaluated with the core's
    NumPy law from L, A, p at the same nodes (a centred difference in the
    shear-rate magnitude), so both use the one definition of the law.
    """

    def __init__(self, flow: TransientFlow, v: Any, p: Any, A: Any | None) -> None:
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
            law_dissipation_density(law, ufl.grad(v), A, p_plus, xp=UFL), C.interpolation_points(self.S), msh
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
        """The minimum dissipation density, where, and the ill-posed fraction (collective)."""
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
            tp = law_deviatoric_stress(flow.law, L * (1 + eps), A, p, xp=NUMPY)
            tm = law_deviatoric_stress(flow.law, L * (1 - eps), A, p, xp=NUMPY)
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
            tau = law_deviatoric_stress(flow.law, L, A, p, xp=NUMPY)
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


def rate_independent(law: AnyStressLaw) -> bool:
    """Whether the law's μ(I) is the same at every inertial number (dμ/dI = 0)."""
    I = np.array([1e-4, 1e-2, 1.0])
    return bool(np.all(np.asarray(law.friction.dmu_dI(I), dtype=float) == 0.0))


def rate_independent_notice(law: AnyStressLaw, dim: int) -> str:
    """The notice of a rate-independent μ in 2-D or 3-D (ill-posed for short oblique waves)."""
    return (
        f"TransientFlow: friction law {type(law.friction).__name__} is rate-independent: in "
        f"{dim}-D it is ill-posed for short oblique waves, so fields may not converge under "
        "refinement; use a rate-dependent μ(I) (Jop, power law, Barker-Gray) to avoid it "
        "(docs/stability.md 8). Shown once."
    )


def _comm_sum(comm: Any, value: int) -> int:
    return comm.allreduce(value, op=MPI.SUM)

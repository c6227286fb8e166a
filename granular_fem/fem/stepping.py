"""How a transient problem is advanced in time: the configuration and the BDF formulas.

:class:`TimeStepping` is the frozen configuration of the time loop
(:meth:`granular_fem.fem.transient.TransientFlow.run`), :class:`StepInfo` the
diagnostics of one accepted step, :func:`bdf_coefficients` the variable-step
BDF1/BDF2 formulas of the inertia term (:func:`granular_fem.fem.forms.inertia_bdf`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..fabric.advance import FabricMethod
from ..options import check_choice
from ..validate import positive, positive_int

__all__ = [
    "TimeStepping",
    "StepInfo",
    "TransientError",
    "IllPosedError",
    "bdf_coefficients",
    "Scheme",
    "Coupling",
    "OnIllPosed",
    "AdvectionScheme",
]


class TransientError(RuntimeError):
    """A time step that failed even after the allowed step halvings."""


class IllPosedError(TransientError):
    """The law is ill-posed for the state reached (backward diffusion in shear)."""


Scheme = Literal["bdf1", "bdf2"]
"""BDF order of the inertia term (:func:`bdf_coefficients`)."""
Coupling = Literal["implicit", "lagged"]
"""Velocity-fabric coupling of a step: fixed point to a tolerance, or the fabric one step behind."""
OnIllPosed = Literal["stop", "warn"]
"""What a step does when the law is ill-posed for the state reached."""
AdvectionScheme = Literal["sdirk2", "cn", "bdf1"]
"""Time scheme of the fabric's advection (:mod:`granular_fem.fem.advection`)."""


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
    scheme: Scheme = "bdf2"
    convection: bool = False
    fabric_method: FabricMethod = "exp"
    fabric_substeps: int = 1
    coupling: Coupling = "implicit"
    coupling_tol: float = 1e-10
    coupling_max_it: int = 30
    max_halvings: int = 6
    on_ill_posed: OnIllPosed = "stop"
    advect_fabric: bool = False
    advection_scheme: AdvectionScheme = "sdirk2"

    def __post_init__(self) -> None:
        for name in ("dt", "t_end", "coupling_tol"):
            positive("TimeStepping", name, getattr(self, name))
        check_choice("TimeStepping", "scheme", self.scheme, Scheme)
        check_choice("TimeStepping", "fabric_method", self.fabric_method, FabricMethod)
        check_choice("TimeStepping", "coupling", self.coupling, Coupling)
        check_choice("TimeStepping", "advection_scheme", self.advection_scheme, AdvectionScheme)
        check_choice("TimeStepping", "on_ill_posed", self.on_ill_posed, OnIllPosed)
        for name in ("fabric_substeps", "coupling_max_it"):
            positive_int("TimeStepping", name, getattr(self, name))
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

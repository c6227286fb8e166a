"""The 0-D homogeneous model: fabric and stress of a uniform flow with a prescribed L(t).

In a homogeneous flow (uniform velocity gradient, as in the thesis's simple
shear of chapter 3 started from a linear profile) the momentum balance is
satisfied identically and the advection term (v·grad)A vanishes, so the model
reduces to an ODE for the fabric at one material point (thesis eq. 2.9 / 3.32)
and an algebraic stress law (thesis eq. 3.12 / 2.29, ``MODEL.md`` section 3)::

    dA/dt = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/d),
    T = -p 1 + τ(L, A, p).

This is the reference that the finite-element solver must reproduce in
homogeneous flows (plane Couette without gravity, the sheared box).

Pressure, one of two modes:

* imposed: ``p`` given (a number or a function of t, Pa);
* confining normal stress (the channel's wall condition, ``MODEL.md`` 6.2):
  ``e2·T e2 = -P_wall``, i.e. ``-p + τ22(p) = -P_wall``. Because
  ``τ22 = p μ(I(p)) g22`` with g22 independent of p (``g22`` is τ22 of the same
  law with μ ≡ 1 at p = 1), this is the scalar equation
  ``p (1 - μ(I(p)) g22) = P_wall``: linear for a rate-independent μ
  (``p = P_wall/(1 - μ_s g22)``), solved by Newton otherwise
  (``I ∝ p^{-1/2}``).

Time stepping: the fabric is advanced by the fabric model's ``advance``
(:class:`granular_fem.fabric.FabricModel`; for Nadler's equation
:func:`granular_fem.fabric.advance_fabric`) with L frozen at each step's
midpoint, and step boundaries are placed on every breakpoint of L(t) (the
reversal time): exact to round-off for piecewise-constant flows with
``method="exp"``, of the method's order for constant L, and second order for
smooth L(t) whatever the method (the frozen-midpoint error; "exp" is then the
exponential midpoint rule, and RK4 gains nothing over it), which is how the FE
solver advances the fabric too (L frozen over each time step). The strain is
the accumulated ``∫ γ̇ dt`` with ``γ̇ = sqrt(2)|D|`` (no δ), so that runs that
differ only in the shear rate have identical strain grids. Stresses are
evaluated at the output times with L(t) taken right-continuous (at a reversal
the reversed L).

For spheres (isotropic law and a fabric model without ``needs_fabric``, e.g.
Nadler's with λ = 0) no fabric is carried: A stays at its start, 1/d by default.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from .confinement import confining_pressure
from .fabric import FABRIC_METHODS, FabricMethod, FabricModel, check_fabric, isotropic_fabric
from .stress import (
    StressLaw,
    cauchy_stress,
    dissipation_density,
    inertial_number_of,
)
from .validate import finite, instance_of, integer, positive

__all__ = [
    "VelocityGradientHistory",
    "SimpleShear",
    "ShearReversal",
    "PlanarExtension",
    "RigidRotation",
    "CustomFlow",
    "HomogeneousConfig",
    "HomogeneousResult",
    "run_homogeneous",
    "confining_pressure",
]


# ----------------------------------------------------------------------------
# Prescribed velocity gradients L(t)
# ----------------------------------------------------------------------------


class VelocityGradientHistory(Protocol):
    """A prescribed homogeneous flow: ``L(t)`` ((d, d) array, 1/s), ``dim`` and ``breakpoints``."""

    dim: int

    def L(self, t: float) -> np.ndarray:  # pragma: no cover - protocol
        """Velocity gradient at time t (s)."""

    @property
    def breakpoints(self) -> tuple[float, ...]:  # pragma: no cover - protocol
        """Times (s) where L(t) jumps; the time grid puts a step boundary on each."""


def _check_dim(owner: str, dim: object) -> None:
    if dim not in (2, 3):
        raise ValueError(f"{owner}: dim = {dim!r}; the dimension must be 2 or 3")


class _ConstantFlow:
    """A flow with a constant ``L = rate · Σ sign e_i⊗e_j`` over the class's ``_entries`` (i, j, sign).

    ``_rate`` names the dataclass field that holds the rate.
    """

    dim: int
    _rate: ClassVar[str]
    _entries: ClassVar[tuple[tuple[int, int, float], ...]]

    def __post_init__(self) -> None:
        owner = type(self).__name__
        finite(owner, self._rate, getattr(self, self._rate))
        _check_dim(owner, self.dim)

    def L(self, t: float) -> np.ndarray:
        """The constant velocity gradient (the class docstring's L)."""
        L = np.zeros((self.dim, self.dim))
        rate = getattr(self, self._rate)
        for i, j, sign in self._entries:
            L[i, j] = sign * rate
        return L

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """None: L is constant."""
        return ()


@dataclass(frozen=True)
class SimpleShear(_ConstantFlow):
    """Simple shear ``v = γ̇ x2 e1``: ``L = γ̇ e1⊗e2`` (γ̇ < 0 shears the other way).

    Attributes:
        gamma_dot: ∂v1/∂x2 (1/s).
        dim: 2 or 3.
    """

    gamma_dot: float = 1.0
    dim: int = 2
    _rate = "gamma_dot"
    _entries = ((0, 1, 1.0),)


@dataclass(frozen=True)
class ShearReversal:
    """Simple shear ``L = γ̇ e1⊗e2`` reversed to ``-γ̇ e1⊗e2`` at a given time or strain.

    Attributes:
        gamma_dot: ∂v1/∂x2 before the reversal (1/s), ≠ 0.
        reversal_strain: accumulated strain |γ̇| t at which the shear reverses.
        reversal_time: time (s) of the reversal; give exactly one of the two.
        dim: 2 or 3.
    """

    gamma_dot: float = 1.0
    reversal_strain: float | None = None
    reversal_time: float | None = None
    dim: int = 2

    def __post_init__(self) -> None:
        finite("ShearReversal", "gamma_dot", self.gamma_dot)
        _check_dim("ShearReversal", self.dim)
        if self.gamma_dot == 0.0:
            raise ValueError("ShearReversal: gamma_dot must be non-zero")
        if (self.reversal_strain is None) == (self.reversal_time is None):
            raise ValueError("ShearReversal: give exactly one of reversal_strain and reversal_time")
        v = self.reversal_strain if self.reversal_time is None else self.reversal_time
        assert v is not None  # exactly one of the two is given (above)
        finite("ShearReversal", "reversal time/strain", v)
        if v <= 0.0:
            raise ValueError(f"ShearReversal: the reversal must come after t = 0 (got {v!r})")

    @property
    def t_reverse(self) -> float:
        """Reversal time (s)."""
        if self.reversal_time is not None:
            return float(self.reversal_time)
        assert self.reversal_strain is not None  # exactly one is given (__post_init__)
        return float(self.reversal_strain) / abs(self.gamma_dot)

    def L(self, t: float) -> np.ndarray:
        """``γ̇ e1⊗e2`` for t < t_r, ``-γ̇ e1⊗e2`` for t ≥ t_r."""
        L = np.zeros((self.dim, self.dim))
        L[0, 1] = self.gamma_dot if t < self.t_reverse else -self.gamma_dot
        return L

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The reversal time."""
        return (self.t_reverse,)


@dataclass(frozen=True)
class PlanarExtension(_ConstantFlow):
    """Planar extension ``v = ε̇ (x1 e1 - x2 e2)``: ``L = ε̇ (e1⊗e1 - e2⊗e2)``.

    Attributes:
        rate: ε̇ (1/s).
        dim: 2 or 3 (in 3-D, no flow along e3).
    """

    rate: float = 1.0
    dim: int = 2
    _rate = "rate"
    _entries = ((0, 0, 1.0), (1, 1, -1.0))


@dataclass(frozen=True)
class RigidRotation(_ConstantFlow):
    """Rigid rotation ``v = ω (-x2 e1 + x1 e2)``: ``L = ω (e2⊗e1 - e1⊗e2)``, D = 0.

    Attributes:
        omega: angular velocity ω (rad/s).
        dim: 2 or 3 (in 3-D, about e3).
    """

    omega: float = 1.0
    dim: int = 2
    _rate = "omega"
    _entries = ((1, 0, 1.0), (0, 1, -1.0))


@dataclass(frozen=True)
class CustomFlow:
    """Any prescribed L(t).

    Attributes:
        function: ``t -> L`` returning a (dim, dim) array (1/s).
        dim: 2 or 3.
        breakpoints: times (s) where the function jumps.
    """

    function: Callable[[float], np.ndarray]
    dim: int
    breakpoints: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        _check_dim("CustomFlow", self.dim)
        if not callable(self.function):
            raise ValueError("CustomFlow: function must be callable t -> L(t)")
        object.__setattr__(self, "breakpoints", tuple(float(b) for b in self.breakpoints))

    def L(self, t: float) -> np.ndarray:
        """Velocity gradient given by the user's function, checked."""
        L = np.asarray(self.function(t), dtype=float)
        if L.shape != (self.dim, self.dim) or not np.isfinite(L).all():
            raise ValueError(
                f"CustomFlow: L({t}) has shape {L.shape} or is not finite; "
                f"expected finite ({self.dim}, {self.dim})"
            )
        return L


Flow = SimpleShear | ShearReversal | PlanarExtension | RigidRotation | CustomFlow


# ----------------------------------------------------------------------------
# Configuration and result
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class HomogeneousConfig:
    """Settings of a 0-D homogeneous run.

    Attributes:
        law: the stress law (:class:`granular_fem.stress.StressLaw`).
        fabric: the fabric model (:class:`granular_fem.fabric.FabricModel`), e.g.
            ``NadlerFabric.from_shape(GrainShape(r_g))`` or ``GrainShape(r_g).fabric_model()``.
        flow: the prescribed L(t) (:class:`SimpleShear`, :class:`ShearReversal`,
            :class:`PlanarExtension`, :class:`RigidRotation`, :class:`CustomFlow`).
        t_end: duration (s), > 0.
        dt: time step (s), > 0 (the last step and the steps at breakpoints are shorter).
        pressure: imposed pressure p (Pa, > 0), a number or a function of t.
        wall_pressure: confining normal stress P_wall (Pa, > 0): T22 = -P_wall.
            Give exactly one of ``pressure`` and ``wall_pressure``.
        A0: initial fabric ((dim, dim), tr = 1, PSD); default isotropic 1/d.
        method: fabric integrator (:data:`granular_fem.fabric.FabricMethod`).
        substeps: fabric substeps per time step.
    """

    law: StressLaw
    fabric: FabricModel
    flow: Flow
    t_end: float
    dt: float
    pressure: float | Callable[[float], float] | None = None
    wall_pressure: float | None = None
    A0: np.ndarray | None = field(default=None, compare=False)
    method: FabricMethod = "exp"
    substeps: int = 1

    def __post_init__(self) -> None:
        owner = "HomogeneousConfig"
        instance_of(owner, "law", self.law, StressLaw)
        instance_of(owner, "fabric", self.fabric, FabricModel, "e.g. GrainShape(r_g).fabric_model()")
        dim = getattr(self.flow, "dim", None)
        if not (callable(getattr(self.flow, "L", None)) and dim in (2, 3)):
            raise ValueError(f"HomogeneousConfig: flow = {self.flow!r} has no L(t) or a dim other than 2, 3")
        for name in ("t_end", "dt"):
            positive("HomogeneousConfig", name, getattr(self, name))
        if (self.pressure is None) == (self.wall_pressure is None):
            raise ValueError(
                "HomogeneousConfig: give exactly one of pressure (imposed p) and wall_pressure "
                "(confining stress T22 = -P_wall)"
            )
        if self.pressure is not None and not callable(self.pressure):
            positive("HomogeneousConfig", "pressure", self.pressure)
        if self.wall_pressure is not None:
            positive("HomogeneousConfig", "wall_pressure", self.wall_pressure)
        if self.method not in FABRIC_METHODS:
            raise ValueError(f"HomogeneousConfig: method = {self.method!r}; choose one of {FABRIC_METHODS}")
        integer("HomogeneousConfig", "substeps", self.substeps)
        if self.A0 is not None:
            A0 = np.array(self.A0, dtype=float)
            if A0.shape != (dim, dim):
                raise ValueError(f"HomogeneousConfig: A0 has shape {A0.shape}; expected ({dim}, {dim})")
            check_fabric(A0)
            A0.setflags(write=False)
            object.__setattr__(self, "A0", A0)

    @property
    def dim(self) -> int:
        """Spatial dimension (that of the flow)."""
        return self.flow.dim

    @property
    def carries_fabric(self) -> bool:
        """False for the isotropic law with a model that keeps 1/d (spheres): A is then not integrated."""
        return not (self.law.is_isotropic and not self.fabric.needs_fabric)


@dataclass(frozen=True)
class HomogeneousResult:
    """Time series of a 0-D run (nt output times, the step boundaries).

    Attributes:
        t: times (s), (nt,).
        strain: accumulated strain ∫ γ̇ dt, γ̇ = sqrt(2)|D|, (nt,).
        L: velocity gradients at the output times (right-continuous), (nt, d, d).
        A: fabric, (nt, d, d).
        T: Cauchy stress, (nt, d, d) (Pa).
        p: pressure, (nt,) (Pa).
        I: inertial number, (nt,).
        dissipation: T:D (W/m³), (nt,).
        fabric_carried: whether A was integrated (False for spheres).
        config: the settings.
    """

    t: np.ndarray
    strain: np.ndarray
    L: np.ndarray
    A: np.ndarray
    T: np.ndarray
    p: np.ndarray
    I: np.ndarray
    dissipation: np.ndarray
    fabric_carried: bool
    config: HomogeneousConfig

    @property
    def stress_ratio(self) -> np.ndarray:
        """T12 / p, (nt,)."""
        return self.T[:, 0, 1] / self.p


def _time_grid(t_end: float, dt: float, breakpoints: Iterable[float]) -> np.ndarray:
    n = max(1, math.ceil(t_end / dt - 1e-9))
    t = np.arange(n + 1, dtype=float) * dt
    t[-1] = t_end
    t = t[t <= t_end]
    if t[-1] != t_end:
        t = np.append(t, t_end)
    inner = [float(b) for b in breakpoints if 0.0 < b < t_end]
    if inner:
        snap = 1e-9 * dt
        keep = np.ones(t.size, dtype=bool)
        for b in inner:
            keep &= (np.abs(t - b) > snap) | (t == 0.0) | (t == t_end)
        t = np.unique(np.concatenate([t[keep], inner]))
    return t


def run_homogeneous(config: HomogeneousConfig) -> HomogeneousResult:
    """Integrate the 0-D model of ``config`` and evaluate its stress history.

    The fabric is advanced step by step (see the module docstring); the
    stresses, pressure, inertial number and dissipation are then evaluated at
    all output times at once with :mod:`granular_fem.stress`.

    Args:
        config: the run's settings.

    Returns:
        A :class:`HomogeneousResult`.
    """
    d = config.dim
    flow = config.flow
    t = _time_grid(config.t_end, config.dt, flow.breakpoints)
    nt = t.size
    Ls = np.empty((nt, d, d))
    for k in range(nt):
        Ls[k] = flow.L(float(t[k]))
    A = np.empty((nt, d, d))
    A[0] = isotropic_fabric(d) if config.A0 is None else config.A0
    strain = np.zeros(nt)
    fabric = config.fabric
    carry = config.carries_fabric
    for k in range(nt - 1):
        h = float(t[k + 1] - t[k])
        Lm = flow.L(0.5 * float(t[k] + t[k + 1]))
        Dm = 0.5 * (Lm + Lm.T)
        strain[k + 1] = strain[k] + math.sqrt(2.0 * float((Dm * Dm).sum())) * h
        if carry:
            A[k + 1] = fabric.advance(A[k], Lm, h, method=config.method, substeps=config.substeps)
        else:
            A[k + 1] = A[k]
    A_law = A if config.law.needs_fabric else None
    if config.wall_pressure is not None:
        p = np.asarray(confining_pressure(config.law, Ls, A_law, config.wall_pressure), dtype=float)
    elif callable(config.pressure):
        p = np.array([float(config.pressure(float(tk))) for tk in t])
        if not np.all(np.isfinite(p) & (p > 0.0)):
            raise ValueError(
                "run_homogeneous: the pressure function returned a non-positive or non-finite value"
            )
    else:
        assert config.pressure is not None  # no wall_pressure: pressure is given (__post_init__)
        p = np.full(nt, float(config.pressure))
    T = cauchy_stress(config.law, Ls, A_law, p)
    I = inertial_number_of(config.law, Ls, p)
    diss = dissipation_density(config.law, Ls, A_law, p)
    return HomogeneousResult(
        t=t,
        strain=strain,
        L=Ls,
        A=A,
        T=T,
        p=p,
        I=np.asarray(I, dtype=float),
        dissipation=np.asarray(diss, dtype=float),
        fabric_carried=carry,
        config=config,
    )

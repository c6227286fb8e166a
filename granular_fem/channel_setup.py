"""The plane shear channel as its two 1-D references see it: walls, confinement, start, reversal.

Grains between two walls, y = 0 moving at ``v_bottom`` and y = H at ``v_top``,
no slip, pressed with the normal stress ``e2·T e2 = -P_wall`` (``MODEL.md`` 6.2,
thesis chapter 3). :class:`ChannelSetup` holds these settings once for the
method-of-lines reference (:class:`granular_fem.channel1d.ChannelConfig`) and the
thesis's explicit scheme (:class:`granular_fem.verification.thesis_fd.FDConfig`),
which add their own grid and integrator; :func:`thesis_channel_law` is the
thesis's law for a shape ratio, which both are run with.

Mesh-free (NumPy only).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .friction import ConstantFriction, FrictionLaw
from .options import NuWeight, check_choice, choices
from .parameters import THESIS_MU_S, channel_parameters
from .shape import GrainShape
from .stress import StressLaw
from .validate import finite, positive

__all__ = ["Start", "ReversalMode", "STARTS", "REVERSAL_MODES", "ChannelSetup", "thesis_channel_law"]

Start = Literal["linear", "rest"]
ReversalMode = Literal["walls", "field"]
STARTS = choices(Start)
REVERSAL_MODES = choices(ReversalMode)


@dataclass(frozen=True, kw_only=True)
class ChannelSetup:
    """The walls, confinement, density, start and reversal of a 1-D channel run (keyword-only).

    Attributes:
        height: channel height H, > 0.
        v_bottom: velocity of the wall y = 0 (default +1).
        v_top: velocity of the wall y = H (default -1).
        p_wall: confining normal stress P_wall > 0 (e2·T e2 = -P_wall), Pa.
        rho: bulk density ρ > 0 (default 1).
        start: ``"linear"`` (v1 = V_bottom + (V_top - V_bottom) y/H, the thesis's; the
            flow is then homogeneous) or ``"rest"`` (v1 = 0 inside: an impulsive start).
        t_reversal: time of the shear reversal, in (0, t_end), or None (no reversal).
        reversal_mode: ``"walls"`` (only the wall velocities change sign, the physical
            experiment) or ``"field"`` (the whole velocity field does: a homogeneous
            flow stays homogeneous, the 0-D model's reversal).
        perturbation: amplitude of a deterministic velocity perturbation added to the
            start inside (pseudo-random node values, seed 0, times this number), ≥ 0;
            for instability studies; default 0.
    """

    height: float = 1.0
    v_bottom: float = 1.0
    v_top: float = -1.0
    p_wall: float = 0.1
    rho: float = 1.0
    start: Start = "linear"
    t_reversal: float | None = None
    reversal_mode: ReversalMode = "walls"
    perturbation: float = 0.0

    def _check_setup(self, owner: str, t_end: float) -> None:
        """Validate (and store as floats) the settings above; ``t_end`` bounds the reversal."""
        for name in ("height", "p_wall", "rho"):
            object.__setattr__(self, name, positive(owner, name, getattr(self, name)))
        for name in ("v_bottom", "v_top"):
            object.__setattr__(self, name, finite(owner, name, getattr(self, name)))
        check_choice(owner, "start", self.start, Start)
        check_choice(owner, "reversal_mode", self.reversal_mode, ReversalMode)
        if self.t_reversal is not None:
            tr = positive(owner, "t_reversal", self.t_reversal)
            if not tr < t_end:
                raise ValueError(f"{owner}: t_reversal = {tr!r} must lie in (0, t_end = {t_end!r})")
            object.__setattr__(self, "t_reversal", tr)
        pert = finite(owner, "perturbation", self.perturbation)
        if pert < 0.0:
            raise ValueError(f"{owner}: perturbation = {pert!r} must be >= 0")
        object.__setattr__(self, "perturbation", pert)

    @property
    def strain_rate(self) -> float:
        """Nominal shear rate (V_top - V_bottom)/H (negative for the thesis's walls)."""
        return (self.v_top - self.v_bottom) / self.height

    def strain(self, t: np.ndarray) -> np.ndarray:
        """Accumulated strain |V_top - V_bottom| t/H at the times t (a reversal keeps |ΔV|)."""
        return abs(self.v_top - self.v_bottom) / self.height * t

    def linear_velocity(self, y: np.ndarray) -> np.ndarray:
        """The homogeneous profile V_bottom + (V_top - V_bottom) y/H at the positions y."""
        return self.v_bottom + (self.v_top - self.v_bottom) * y / self.height

    def initial_velocity(self, y: np.ndarray) -> np.ndarray:
        """Node velocities at t = 0 on the nodes y (walls at both ends): the start plus the perturbation."""
        v = self.linear_velocity(y) if self.start == "linear" else np.zeros(y.size)
        if self.perturbation > 0.0:
            v[1:-1] += self.perturbation * np.random.default_rng(0).uniform(-1.0, 1.0, y.size - 2)
        v[0], v[-1] = self.v_bottom, self.v_top
        return v


def thesis_channel_law(
    r_g: float,
    nu_weight: NuWeight = "unit",
    friction: FrictionLaw | None = None,
    **kw: Any,
) -> tuple[StressLaw, GrainShape]:
    """Stress law and grain shape of the thesis's channel runs (chapter 3) for a shape ratio.

    r_g = 0: the isotropic μ(I) law (φ = 1, η = ν = 0). r_g ≠ 0: the thesis's 2-D
    law (eq. 3.12, ν = η) with φ, η from :func:`~granular_fem.parameters.channel_parameters`
    (the thesis's Table 3.2 at r_g = 0.5, a stated stand-in at other r_g).

    Args:
        r_g: shape ratio.
        nu_weight: ``"unit"`` or ``"rate"`` (:class:`~granular_fem.stress.StressLaw`).
        friction: μ(I); default ``ConstantFriction(0.4)`` (thesis 3.16).
        **kw: further :class:`~granular_fem.stress.StressLaw` fields (delta, d_g, rho_s, ...).

    Returns:
        (law, shape).
    """
    shape = GrainShape(r_g)
    friction = ConstantFriction(THESIS_MU_S) if friction is None else friction
    if r_g == 0.0:
        return StressLaw.isotropic(friction, nu_weight=nu_weight, **kw), shape
    phi, eta = channel_parameters(r_g)
    law = StressLaw.thesis_2d(friction, phi, eta, nu_weight=nu_weight, **kw)
    return law, shape

"""The 2-D shear channel with shear reversal (thesis chapter 3, MODEL.md 6.2).

Grains between two walls, the bottom moving at +V, the top at -V (no slip on
the tangential component), the confining normal stress e2·T e2 = -P_wall on
both walls (their normal velocity free), no gravity, constant friction
μ = μ_s = 0.4, isotropic initial fabric, periodic lateral sides. Two starts:
the thesis's linear profile (the flow then stays homogeneous, so the FE
history must equal the 0-D model) and rest. After ``reversal_strain`` the wall
velocities flip sign.

Parameters per shape ratio (MODEL.md 5 and 6.2): r_g = 0.5 the thesis's
Table 3.2 (φ_thesis = 4.01, so φ = 4.01/√2 in the library's normalisation,
η = ν = -0.26); r_g = 0 spheres (isotropic law, no fabric); r_g = 0.2 the
values passed in (the calibration's, see demos/shear_channel_2d.py).

The mesh is any 2-D domain with boundaries "bottom", "top", "left", "right"
whose left and right boundaries match under translation; the built-in one is
a rectangle. The strain unit is |ΔV|/H, the shear rate of the linear profile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

from ..fem import NormalStress, SolverOptions, Velocity, rectangle
from ..fem.domain import Domain
from ..fem.transient import TimeStepping, TransientFlow
from ..friction import ConstantFriction
from ..shape import GrainShape
from ..stress import StressLaw, phi_from_thesis

__all__ = ["ShearChannel", "channel_law", "build_shear_channel", "set_wall_speed", "THESIS_R05"]

#: The thesis's 2-D parameters for r_g = 0.5 (Table 3.2): (φ_thesis, η).
THESIS_R05 = (4.01, -0.26)


@dataclass(frozen=True)
class ShearChannel:
    """The channel's configuration.

    Attributes:
        r_g: shape ratio (0 spheres).
        phi: φ in the library's normalisation; None takes the thesis's for r_g = 0.5
            and 1 for spheres (required for other r_g).
        eta: η (= ν, thesis 3.11); None as for phi.
        nu_weight: "unit" (default) or "rate" (the thesis's |D| A^dev form).
        start: "linear" (the thesis's linear profile) or "rest".
        V_wall: wall speed V (m/s): bottom +V, top -V.
        P_wall: confining normal stress (Pa).
        mu_s: the constant friction μ_s.
        height: H (m).
        length: the periodic length (m).
        ny: cells across the height.
        nx: cells along the length.
        density: bulk density ρ (kg/m³).
        reversal_strain: strain |ΔV| t/H at which the walls reverse; None for none.
        delta: the regularisation rate δ (1/s).
    """

    r_g: float = 0.5
    phi: float | None = None
    eta: float | None = None
    nu_weight: str = "unit"
    start: str = "linear"
    V_wall: float = 1.0
    P_wall: float = 0.1
    mu_s: float = 0.4
    height: float = 2.0
    length: float = 0.25
    ny: int = 16
    nx: int = 2
    density: float = 1.0
    reversal_strain: float | None = None
    delta: float = 1e-6

    def __post_init__(self) -> None:
        GrainShape(self.r_g)  # validates r_g
        if self.start not in ("linear", "rest"):
            raise ValueError(f"ShearChannel: start = {self.start!r}; use 'linear' or 'rest'")
        for name in ("V_wall", "P_wall", "height", "length", "density", "delta"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"ShearChannel: {name} = {v!r} must be positive")
        if self.r_g not in (0.0, 0.5) and (self.phi is None or self.eta is None):
            raise ValueError(
                f"ShearChannel: r_g = {self.r_g} has no built-in parameters; pass phi and eta "
                "(e.g. from the calibration)"
            )

    @property
    def shear_rate(self) -> float:
        """∂v1/∂y of the linear profile: -2V/H (negative, as in the thesis)."""
        return -2.0 * self.V_wall / self.height

    def time_of_strain(self, strain: float) -> float:
        """Time (s) at which the linear profile has accumulated ``strain``."""
        return strain / abs(self.shear_rate)


def channel_law(cfg: ShearChannel) -> tuple[StressLaw, GrainShape]:
    """The stress law and the grain shape of the channel's grains."""
    shape = GrainShape(cfg.r_g)
    friction = ConstantFriction(cfg.mu_s)
    if cfg.r_g == 0.0 and cfg.phi is None:
        return StressLaw.isotropic(friction, delta=cfg.delta), shape
    if cfg.phi is None:
        phi, eta = phi_from_thesis(THESIS_R05[0]), THESIS_R05[1]
    else:
        phi, eta = cfg.phi, cfg.eta
    return StressLaw.thesis_2d(friction, phi, eta, nu_weight=cfg.nu_weight, delta=cfg.delta), shape


def build_shear_channel(
    cfg: ShearChannel,
    stepping: TimeStepping,
    options: SolverOptions | None = None,
    domain: Domain | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> TransientFlow:
    """The transient problem of the channel, initialised (call ``.run()`` on it)."""
    if domain is None:
        domain = rectangle(comm, cfg.length, cfg.height, cfg.nx, cfg.ny)
    domain.require(["bottom", "top", "left", "right"])
    law, shape = channel_law(cfg)
    V = cfg.V_wall
    conditions = [
        Velocity("bottom", (V,), (0,)),
        Velocity("top", (-V,), (0,)),
        NormalStress("bottom", cfg.P_wall),
        NormalStress("top", cfg.P_wall),
    ]
    x = domain.mesh.geometry.x
    xmin = comm.allreduce(x[:, 0].min(initial=np.inf), op=MPI.MIN)
    xmax = comm.allreduce(x[:, 0].max(initial=-np.inf), op=MPI.MAX)
    y0 = comm.allreduce(x[:, 1].min(initial=np.inf), op=MPI.MIN)
    flow = TransientFlow(
        domain,
        law,
        conditions,
        stepping,
        shape=shape if law.needs_fabric else None,
        density=cfg.density,
        options=options,
        periodic=("right", "left", (xmin - xmax, 0.0)),
    )
    H = cfg.height

    def linear(xx):
        return np.vstack([V * (1.0 - 2.0 * (xx[1] - y0) / H), np.zeros_like(xx[0])])

    def rest(xx):
        v = np.zeros((2, xx.shape[1]))
        v[0] = np.where(np.isclose(xx[1], y0), V, np.where(np.isclose(xx[1], y0 + H), -V, 0.0))
        return v

    flow.set_initial(velocity=linear if cfg.start == "linear" else rest, pressure=cfg.P_wall)
    return flow


def set_wall_speed(flow: TransientFlow, V: float) -> None:
    """Set the bottom wall to +V and the top to -V, in place (V < 0 is the reversed shear)."""
    flow.boundary.set_velocity("bottom", (V,))
    flow.boundary.set_velocity("top", (-V,))

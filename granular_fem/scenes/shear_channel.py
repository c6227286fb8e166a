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

from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from ..fem import NormalStress, SolverOptions, Velocity, rectangle
from ..fem.domain import Domain
from ..fem.transient import TimeStepping, TransientFlow
from ..friction import ConstantFriction
from ..parameters import THESIS_ETA, THESIS_PHI, channel_parameters
from ..shape import GrainShape
from ..stress import StressLaw
from ..validate import positive_fields

__all__ = [
    "ShearChannel",
    "ChannelRun",
    "channel_law",
    "build_shear_channel",
    "set_wall_speed",
    "run_channel",
    "summarise",
    "THESIS_R05",
]

#: The thesis's 2-D parameters for r_g = 0.5 (Table 3.2): (φ_thesis, η).
THESIS_R05 = (THESIS_PHI, THESIS_ETA)


@dataclass(frozen=True)
class ShearChannel:
    """The channel's configuration.

    Attributes:
        r_g: shape ratio (0 spheres).
        phi: φ in the library's normalisation; None takes
            :func:`granular_fem.parameters.channel_parameters` (the thesis's at
            r_g = 0.5, 1 for spheres, a stated stand-in between).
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
        reversal: "field" (default): at the reversal the whole velocity field
            (and its BDF history) changes sign with the walls, the quasi-static
            limit in which the thesis reverses the shear (its velocity profile
            stays linear); "walls": only the walls flip and inertia carries the
            interior (with ρ = 1, P_wall = 0.1 the layer takes ~ρVH/(μ_s P_wall)
            = 50 s to re-shear: the interior coasts meanwhile).
        reversal_strain: strain |ΔV| t/H at which the walls reverse; None for none.
        delta: the regularisation rate δ (1/s); 1e-3 of the wall shear rate by
            default: the homogeneous stress then differs from δ = 0 by a relative
            δ²/(2|D|²) ~ 1e-6, and Newton copes with the reversal, where the
            near-wall shear rate passes through zero (see docs/stability.md).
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
    reversal: str = "field"
    reversal_strain: float | None = None
    delta: float = 1e-3

    def __post_init__(self) -> None:
        GrainShape(self.r_g)  # validates r_g
        if self.reversal not in ("field", "walls"):
            raise ValueError(f"ShearChannel: reversal = {self.reversal!r}; use 'field' or 'walls'")
        if self.start not in ("linear", "rest"):
            raise ValueError(f"ShearChannel: start = {self.start!r}; use 'linear' or 'rest'")
        positive_fields(self, ("V_wall", "P_wall", "height", "length", "density", "delta"))
        if not 0.0 <= self.r_g <= 0.5 and (self.phi is None or self.eta is None):
            raise ValueError(
                f"ShearChannel: r_g = {self.r_g} has no built-in parameters (those cover 0 <= r_g <= 0.5); "
                "pass phi and eta (e.g. from the calibration)"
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
        phi, eta = channel_parameters(cfg.r_g)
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


@dataclass
class ChannelRun:
    """The history of one channel run (one row per accepted step, plus t = 0).

    Attributes:
        config: the channel.
        t: times (s).
        strain: |ΔV| t / H, the strain of the linear profile.
        wall_T12: mean T12 on the top wall (Pa) (its traction's tangential component).
        wall_T22: mean T22 on the top wall (Pa).
        A: volume-averaged fabric (nt, 2, 2).
        newton: Newton iterations per step.
        min_dissipation: minimum dissipation density per step (W/m³).
        status: "completed" or the reason the run stopped.
        reversal_strain: strain of the reversal (None if none).
    """

    config: ShearChannel
    t: list = field(default_factory=list)
    strain: list = field(default_factory=list)
    wall_T12: list = field(default_factory=list)
    wall_T22: list = field(default_factory=list)
    A: list = field(default_factory=list)
    newton: list = field(default_factory=list)
    min_dissipation: list = field(default_factory=list)
    status: str = "completed"
    reversal_strain: float | None = None

    def arrays(self) -> dict:
        """The history as NumPy arrays."""
        return {
            k: np.asarray(getattr(self, k))
            for k in ("t", "strain", "wall_T12", "wall_T22", "A", "newton", "min_dissipation")
        }


def _mean_fabric(flow: TransientFlow) -> np.ndarray:
    """The volume-averaged fabric (2, 2) (TransientFlow.mean_fabric: forms compiled once)."""
    return flow.mean_fabric()


def run_channel(
    cfg: ShearChannel,
    stepping: TimeStepping,
    total_strain: float,
    options: SolverOptions | None = None,
    writer_path=None,
    write_every: int = 1,
    progress=None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> ChannelRun:
    """Run the channel to ``total_strain`` (reversing at cfg.reversal_strain), recording its history.

    An ill-posed or failed run is not an exception here: the history up to
    the failure is returned with ``status`` naming the cause (and nothing
    non-finite in it).
    """
    from ..fem.output import FIELD_NAMES, XDMFSeries, fabric_fields
    from ..fem.transient import TransientError

    flow = build_shear_channel(cfg, stepping, options, comm=comm)
    run = ChannelRun(cfg, reversal_strain=cfg.reversal_strain)
    rate = abs(cfg.shear_rate)
    writer = None
    if writer_path is not None:
        import ufl

        v, p = ufl.split(flow.w)
        fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["pressure"]: p, FIELD_NAMES["stress"]: flow.stress}
        fields[FIELD_NAMES["dissipation"]] = flow.dissipation_field
        if flow.has_fabric:
            fields[FIELD_NAMES["fabric"]] = flow.fabric.A
            fields.update(fabric_fields(flow.fabric.A))
        writer = XDMFSeries(writer_path, flow.domain.mesh, fields)
        writer.write(0.0)

    def record(f: TransientFlow, info) -> None:
        tr = f.boundary_traction("top")
        run.t.append(f.t)
        run.strain.append(rate * f.t)
        run.wall_T12.append(tr[0])
        run.wall_T22.append(tr[1])
        run.A.append(_mean_fabric(f))
        if info is not None:
            run.newton.append(info.newton_iterations)
            run.min_dissipation.append(info.min_dissipation)
        if writer is not None and info is not None and f.step_count % write_every == 0:
            writer.write(f.t)

    record(flow, None)
    t_rev = cfg.time_of_strain(cfg.reversal_strain) if cfg.reversal_strain is not None else None
    t_end = cfg.time_of_strain(total_strain)
    try:
        if t_rev is not None and t_rev < t_end:
            flow.run(t_rev, callback=record, progress=progress)
            set_wall_speed(flow, -cfg.V_wall)
            if cfg.reversal == "field":
                flow.scale_velocity(-1.0)
        flow.run(t_end, callback=record, progress=progress)
    except TransientError as exc:
        run.status = f"stopped at t = {flow.t:.4g}: {exc}"
    return run


def summarise(run: ChannelRun) -> dict:
    """The summary numbers of a run (MODEL.md 6.2; issue list of the scene)."""
    h = run.arrays()
    cfg = run.config
    P = cfg.P_wall
    strain = h["strain"]
    forward = strain <= (run.reversal_strain if run.reversal_strain is not None else np.inf) + 1e-12
    if forward.sum() < 2:
        return {"status": run.status}
    A = h["A"][forward]
    T12 = h["wall_T12"][forward] / P
    eig = np.linalg.eigvalsh(A[-1])[::-1]
    dA11 = A[:, 0, 0] - A[0, 0, 0]
    target = 0.95 * dA11[-1]
    reach = np.flatnonzero(np.abs(dA11) >= abs(target) - 1e-15) if abs(dA11[-1]) > 1e-12 else []
    i_min = int(np.argmin(np.abs(T12)))
    out = {
        "status": run.status,
        "steady_A_eigenvalues": eig.tolist(),
        "steady_A11_A12_A22": [A[-1, 0, 0], A[-1, 0, 1], A[-1, 1, 1]],
        "steady_wall_T12_over_P": float(T12[-1]),
        "min_wall_abs_T12_over_P": float(abs(T12[i_min])),
        "strain_of_min": float(strain[forward][i_min]),
        "strain_to_95pct_A11": float(strain[forward][reach[0]]) if len(reach) else None,
        "newton_per_step_mean": float(np.mean(h["newton"])) if len(h["newton"]) else 0.0,
        "newton_per_step_max": int(np.max(h["newton"])) if len(h["newton"]) else 0,
        "min_dissipation": float(np.min(h["min_dissipation"])) if len(h["min_dissipation"]) else None,
        "final_strain": float(strain[-1]),
    }
    if run.reversal_strain is not None and (~forward).any():
        Ar = h["A"][~forward]
        out["after_reversal_A11_A12_A22"] = [Ar[-1, 0, 0], Ar[-1, 0, 1], Ar[-1, 1, 1]]
        out["after_reversal_wall_T12_over_P"] = float(h["wall_T12"][~forward][-1] / P)
        out["min_abs_A12_after_reversal"] = float(np.min(np.abs(Ar[:, 0, 1])))
    return out

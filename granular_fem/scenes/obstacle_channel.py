"""A cylinder towed through a channel of elongated grains: fabric advected around an obstacle (2-D).

The problem, in the frame of the cylinder
-----------------------------------------
In the laboratory a cylinder of radius R is towed at speed U along the
middle of a channel of height H filled with grains at rest under the
pressure P. In the cylinder's frame (the one the mesh
``meshes/obstacle_channel.py`` describes, cylinder at (x_c, H/2)) the grains
enter on the left with the plug velocity v = U e1, the walls slide at U e1
(no slip: they are at rest in the laboratory), the cylinder is at rest (no
slip), and the grains leave on the right, where the traction is the ambient
pressure, T n = -P n::

    "left"      v = (U, 0)                      inflow; the fabric entering: isotropic
    "bottom"    v = (U, 0)                      the walls, at rest in the laboratory
    "top"       v = (U, 0)
    "obstacle"  v = 0                           the cylinder
    "right"     T n = -P n                      outflow at the ambient pressure

    ρ (∂v/∂t + (v·∇)v) = div T,  div v = 0,  T = -p 1 + τ(D, A, p),
    ∂A/∂t + (v·∇)A = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/2).

The set-up, the fresh-material start and the choice of the defaults (walls
sliding with the grains, the isotropic inflow fabric, φ = 1/(1 + η), the
pressure floor) are explained in docs/validation.md ("The towed cylinder:
why this formulation"). The flow is solved first at steady state with the
fabric frozen at 1/2 (:func:`fresh_law`, continuation in δ), then marched in
time with the fabric advected until it is steady round the cylinder.

What a run gives (:func:`run_obstacle_channel`): the drag on the cylinder
and the window means of the fabric (probes of :mod:`.obstacle_probes`), their
history, the fields (XDMF), and a summary that says whether the drag and the
fabric reached a steady state by a stated test, whether a state criterion
fired, and what is known of their convergence in h.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal, cast

import numpy as np
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..fem import NormalStress, SolverOptions, SteadyFlow, Velocity
from ..fem.domain import Domain
from ..fem.probes import Probe
from ..fem.steady import SteadyResult
from ..fem.stepping import StepInfo
from ..fem.transient import TimeStepping, TransientError, TransientFlow
from ..friction import BarkerGrayFriction, FrictionLaw, PowerLawFriction
from ..material import Material
from ..options import NuWeight
from ..parameters import THESIS_ETA
from ..shape import GrainShape
from ..stress import StressLaw
from ..validate import positive_fields
from .obstacle_probes import CavityFraction, Drag, WindowMean, fabric_of, order_parameter
from .shear_channel import ChannelRun, breakdown
from .verdict import NOT_CHECKED, event_records, steady_test

__all__ = [
    "ObstacleChannel",
    "ObstacleRun",
    "FRICTIONS",
    "WINDOWS",
    "STEADY_WINDOW",
    "STEADY_TOL",
    "channel_laws",
    "channel_material",
    "fresh_law",
    "build_obstacle_channel",
    "obstacle_probes",
    "window_fabric",
    "run_obstacle_channel",
    "convergence_in_h",
    "fabric_samples",
]

#: Averaging windows, as x-intervals in units of R measured from the cylinder's centre
#: (full channel height); "inlet" and "outlet" are measured from the channel's ends.
WINDOWS = {"inlet": (0.0, 2.0), "upstream": (-5.0, -2.0), "wake": (2.0, 5.0), "outlet": (-3.0, 0.0)}

#: The scene's friction laws by name (the demo's ``--friction``): "power", the default power law
#: 0.4 + 0.5 I^0.4, ill-posed at fixed fabric in part of the flow; "barker-gray", Barker & Gray's
#: regularised μ(I) (the OpenFOAM-muI values), well-posed at every state the runs reach and
#: converging in h (docs/validation.md, the towed cylinder).
FRICTIONS: dict[str, FrictionLaw] = {
    "power": PowerLawFriction(0.4, 0.5, 0.4),
    "barker-gray": BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069),
}

#: The steady-state test of a run: over the last STEADY_WINDOW transit times L/U, the drag F_x
#: and each window's mean order parameter vary by less than STEADY_TOL[quantity], relatively.
STEADY_WINDOW = 0.25
STEADY_TOL = {"drag": 1e-3, "fabric": 1e-2}


@dataclass(frozen=True)
class ObstacleChannel:
    """The towed cylinder's configuration (SI units; the defaults are dimensionless-like).

    The grains' fields (friction to phi) define the scene's default material,
    :func:`channel_material`; a material passed to :func:`build_obstacle_channel`
    replaces them.

    Attributes:
        length: channel length L (m).
        height: channel height H (m).
        radius: cylinder radius R (m).
        centre_x: the cylinder's centre x_c (m) (at mid-height).
        order: geometry order of the mesh (2: curved cylinder).
        h: mesh size (m) away from the cylinder.
        h_obstacle: mesh size on the cylinder (m).
        U: towing speed (m/s): the inflow and wall velocity in the cylinder's frame.
        P: ambient pressure (Pa), the traction -P n at the outlet.
        friction: μ(I); default power law 0.4 + 0.5 I^0.4.
        r_g: grain shape ratio (λ(r_g), ψ(r_g) of Nadler et al.).
        eta: alignment parameter η (= ν, thesis 3.11).
        nu_weight: "unit" or "rate" (MODEL.md 3).
        d_g: grain diameter (m), in I = γ̇ d_g sqrt(ρ_s/p).
        delta: the regularisation rate δ (1/s), a few percent of U/R.
        phi: interlocking φ (library units); None: 1/(1 + η), so that the fresh
            (isotropic) material is the spheres' μ(I) law (docs/validation.md).
        p_floor: the smallest pressure the law sees, as a fraction of P (the
            solver option ``p_min = p_floor P``): behind the cylinder the
            pressure falls to zero (the grains would open a cavity), where μ(I)
            has no strength; the floor gives the material there a small
            strength c μ φ p_min, so that Newton converges on fine meshes.
            :attr:`ObstacleRun.cavity_fraction` reports the area it acts on.
        density: bulk density ρ (kg/m³) in the inertia term.
    """

    length: float = 2.0
    height: float = 1.0
    radius: float = 0.1
    centre_x: float = 0.6
    order: Literal[1, 2] = 2
    h: float = 0.1
    h_obstacle: float = 0.03
    U: float = 1.0
    P: float = 1.0
    friction: FrictionLaw = field(default_factory=lambda: FRICTIONS["power"])
    r_g: float = 0.5
    eta: float = THESIS_ETA
    nu_weight: NuWeight = "unit"
    d_g: float = 0.01
    delta: float = 0.05
    phi: float | None = None
    p_floor: float = 0.01
    density: float = 0.01

    def __post_init__(self) -> None:
        GrainShape(self.r_g)  # validates r_g
        positive_fields(self, ("length", "height", "radius", "U", "P", "d_g", "delta", "p_floor"))
        positive_fields(self, ("density", "h", "h_obstacle"))
        R, xc = self.radius, self.centre_x
        if not (R < 0.5 * self.height and 5 * R <= xc <= self.length - 5 * R):
            raise ValueError(
                f"ObstacleChannel: the cylinder (centre x = {xc}, radius {R}) needs 5 radii of channel "
                f"on either side (0 <= x <= {self.length}) and R < H/2 = {0.5 * self.height}, for the "
                "averaging windows; lengthen the channel or move the cylinder"
            )
        if not -0.5 <= self.eta <= 0.0:
            raise ValueError(f"ObstacleChannel: eta = {self.eta!r} must lie in [-1/2, 0] (alignment softens)")

    @property
    def centre(self) -> tuple[float, float]:
        """The cylinder's centre (m)."""
        return (self.centre_x, 0.5 * self.height)

    @property
    def shear_rate(self) -> float:
        """U/R (1/s), the shear-rate scale by the cylinder: U t/R is the strain of a summary (radii towed)."""
        return self.U / self.radius

    @property
    def transit_time(self) -> float:
        """L/U (s): the time grains take to cross the channel in the plug."""
        return self.length / self.U

    def window(self, name: str) -> tuple[float, float]:
        """The x-interval (m) of averaging window ``name`` (:data:`WINDOWS`)."""
        if name not in WINDOWS:
            raise KeyError(f"ObstacleChannel: no window {name!r}; there are {sorted(WINDOWS)}")
        a, b = WINDOWS[name]
        R = self.radius
        if name == "inlet":
            return (a * R, b * R)
        if name == "outlet":
            return (self.length + a * R, self.length + b * R)
        return (self.centre_x + a * R, self.centre_x + b * R)


def channel_laws(cfg: ObstacleChannel) -> tuple[StressLaw, StressLaw, GrainShape]:
    """(the anisotropic law, the same law at A = 1/2, the grain shape) of the configuration's grains.

    At A = 1/2, N A + A N - (N:A) 1 = N and A - 1/2 = 0, so τ = c p μ φ (1 + η) N:
    the isotropic μ(I) law with φ(1 + η) in place of φ (:func:`fresh_law`).
    """
    shape = GrainShape(cfg.r_g)
    phi = 1.0 / (1.0 + cfg.eta) if cfg.phi is None else cfg.phi
    kw = {"d_g": cfg.d_g, "delta": cfg.delta}
    law = StressLaw.thesis_2d(cfg.friction, phi, cfg.eta, nu_weight=cfg.nu_weight, **kw)
    return law, fresh_law(law), shape


def channel_material(cfg: ObstacleChannel) -> Material:
    """The scene's default material: :func:`channel_laws`' law with Nadler's fabric equation."""
    law, _, shape = channel_laws(cfg)
    return Material.of_shape(law, shape)


def fresh_law(law: StressLaw) -> StressLaw:
    """The law ``law`` at the isotropic fabric A = 1/2 (2-D): φ → φ(1 + η), η = ν = 0."""
    return StressLaw(
        law.friction,
        phi=law.phi * (1.0 + law.eta),
        eta=0.0,
        nu=0.0,
        delta=law.delta,
        d_g=law.d_g,
        rho_s=law.rho_s,
        c=law.c,
        dim=2,
    )


def _conditions(cfg: ObstacleChannel) -> list:
    U = cfg.U
    walls = [Velocity(name, (U, 0.0)) for name in ("left", "bottom", "top")]
    return walls + [Velocity("obstacle", (0.0, 0.0)), NormalStress("right", cfg.P)]


def build_obstacle_channel(
    cfg: ObstacleChannel,
    material: Material,
    stepping: TimeStepping,
    options: SolverOptions | None = None,
    domain: Domain | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> tuple[TransientFlow, SteadyResult]:
    """The transient problem, started from the steady flow of the fresh (isotropic) material.

    ``options`` (default :class:`SolverOptions`) get ``p_min = cfg.p_floor * cfg.P``;
    the steady start uses them with continuation in δ from U/(10 R) (a nearly
    viscous flow) down to the law's δ.

    Returns:
        (flow, start): the :class:`TransientFlow` with its initial state set
        (velocity and pressure of the steady solution, A = 1/2), and the
        :class:`~granular_fem.fem.SteadyResult` of the start.
    """
    if not stepping.advect_fabric:
        import warnings

        warnings.warn(
            "build_obstacle_channel: advect_fabric is off; the fabric will not be carried round the "
            "cylinder (a comparison run only)",
            RuntimeWarning,
            stacklevel=2,
        )
    if domain is None:
        from ..fem.meshes import obstacle_channel

        mesh: dict[str, Any] = {"h": cfg.h, "h_obstacle": cfg.h_obstacle, "order": cfg.order}
        mesh |= {"length": cfg.length, "height": cfg.height, "centre": cfg.centre, "radius": cfg.radius}
        domain = obstacle_channel(comm, **mesh, periodic=False)
    domain.require(["left", "right", "bottom", "top", "obstacle"])
    conditions = _conditions(cfg)
    options = replace(options or SolverOptions(), p_min=cfg.p_floor * cfg.P)
    start_options = replace(options, continuation_start=cfg.U / cfg.radius / 10.0)
    steady = SteadyFlow(domain, fresh_law(material.law), conditions, options=start_options)
    steady.set_initial(velocity=lambda x: np.vstack([np.full(x.shape[1], cfg.U), np.zeros(x.shape[1])]))
    start = steady.solve()
    A0 = np.eye(2) / 2
    flow = TransientFlow(
        domain, material, conditions, stepping, density=cfg.density, options=options, inflow_fabric=A0
    )
    flow.set_initial(velocity=start.velocity, pressure=start.pressure, fabric=A0)
    return flow, start


def obstacle_probes(cfg: ObstacleChannel) -> dict[str, Probe]:
    """The scene's probes: "drag" (by reaction) and the mean order parameter λ₁ - λ₂ per window."""
    probes: dict[str, Probe] = {"drag": Drag("drag [N/m]")}
    for name in WINDOWS:
        label = f"{name} window mean λ1 - λ2 [1]"
        probes[name] = WindowMean(label, interval=cfg.window(name), expression=order_parameter)
    return probes


def window_fabric(cfg: ObstacleChannel, flow: TransientFlow) -> dict:
    """Window name -> {"S": mean order parameter, "A": mean fabric Ā (2, 2), "theta": its direction}.

    θ = atan2(2 Ā12, Ā11 - Ā22)/2, the principal direction of Ā (rad from e1).
    """
    out = {}
    for name in WINDOWS:
        S = WindowMean("S", interval=cfg.window(name), expression=order_parameter).evaluate(flow)
        A = np.asarray(WindowMean("A", interval=cfg.window(name), expression=fabric_of).evaluate(flow))
        out[name] = {"S": S, "A": A, "theta": float(0.5 * np.arctan2(2.0 * A[0, 1], A[0, 0] - A[1, 1]))}
    return out


#: The scene's friction laws whose mesh convergence was measured (docs/validation.md, the towed
#: cylinder: benchmarks/convergence.py obstacle, h = 0.1 … 0.025 on the quick channel).
MEASURED_IN_H = {
    FRICTIONS["power"]: {
        "drag": "not converged: the law is ill-posed at fixed fabric in 3-5 % of the shearing cells; drag "
        "differences 0.080, 0.124, 0.043 on h = 0.1 … 0.035 (docs/validation.md)",
    },
    FRICTIONS["barker-gray"]: {
        "drag": "converging, not converged on this mesh: the reaction drag converges in h to "
        "F_x = 3.35 ± 0.02 (Richardson on two ladders to h = 0.025, about first order); the quick "
        "mesh (h = 0.1) is 5 % above it, h = 0.05 2.4 % (docs/validation.md)",
        "wake_S": "not converged: at t = 2 the fabric still changes (max |ΔA|/Δt 0.07-0.22 /s); "
        "0.360, 0.366, 0.367, 0.367, 0.359 on h = 0.1 … 0.025 (docs/validation.md)",
    },
}

#: The stress-integral drag is a diagnostic for every law (docs/validation.md, the towed cylinder).
TRACTION_DRAG = (
    "not converged (a diagnostic; the drag is drag_N_per_m, by reaction): the stress integrated on "
    "the cylinder, the P1 pressure and the P2 velocity's gradient at the no-slip wall, is 4-11 % "
    "below the reaction on h = 0.1 … 0.035, a gap closing at order 0.5-1 (docs/validation.md)"
)


def convergence_in_h(cfg: ObstacleChannel, material: Material) -> dict[str, str]:
    """What refinement measured of each summary quantity, or "not checked".

    A measurement applies to the channel's cross-section (H, R, U, P, ρ, the floor)
    and grains as measured, at any length and mesh size. The stress-integral drag
    ("traction_drag") is flagged as a diagnostic for every configuration.
    """
    out = {key: NOT_CHECKED for key in ["drag"] + [f"{w}_S" for w in WINDOWS]}
    out["traction_drag"] = TRACTION_DRAG
    plain = replace(cfg, length=2.0, centre_x=0.6, h=0.1, h_obstacle=0.03)
    for friction, facts in MEASURED_IN_H.items():
        if plain == ObstacleChannel(friction=friction) and material == channel_material(cfg):
            out.update(facts)
    return out


@dataclass
class ObstacleRun:
    """The history of a run (t = 0, then one row per accepted step) and its end state.

    Attributes:
        config: the channel.
        material: the grains.
        start: the steady start (its Newton iterations per δ of the continuation, the δ path).
        status: "completed" or why the run stopped.
        t: times (s).
        drag: force on the cylinder (N/m), (nt, 2) (the :class:`Drag` probe, by reaction).
        traction_drag: the same at the end, from the stress on the cylinder: a diagnostic
            (its shear part converges slowly, :data:`TRACTION_DRAG`), not the drag.
        S: window name -> mean order parameter per time.
        final: the windows' fabric at the end (:func:`window_fabric`).
        fabric_rate: max over the nodes of |ΔA|/Δt over the last step (1/s): how steady the fabric is.
        trace_defect: max |tr A - 1| at the end (all nodes, all ranks).
        min_eigenvalue: the smallest eigenvalue of A at the end (all nodes).
        cavity_fraction: area fraction where p < p_min at the end (:attr:`ObstacleChannel.p_floor`).
        newton: Newton iterations per step.
        coupling: momentum-fabric passes per step.
        psd_points: fabric nodes projected onto the PSD cone per step (transport).
        min_dissipation: minimum dissipation density per step (W/m³).
        events: the first time each state criterion fired (``TransientFlow.events``).
    """

    config: ObstacleChannel
    material: Material
    start: SteadyResult | None = None
    status: str = "completed"
    t: list = field(default_factory=list)
    drag: list = field(default_factory=list)
    traction_drag: list = field(default_factory=list)
    S: dict = field(default_factory=dict)
    final: dict = field(default_factory=dict)
    fabric_rate: float = float("nan")
    trace_defect: float = float("nan")
    min_eigenvalue: float = float("nan")
    cavity_fraction: float = float("nan")
    newton: list = field(default_factory=list)
    coupling: list = field(default_factory=list)
    psd_points: list = field(default_factory=list)
    min_dissipation: list = field(default_factory=list)
    events: list = field(default_factory=list)

    def steady_state(self) -> dict:
        """The steady-state test (:data:`STEADY_WINDOW`, :data:`STEADY_TOL`) on the drag and the window S."""
        F = np.asarray(self.drag)
        window = STEADY_WINDOW * self.config.transit_time
        if not len(F):
            return steady_test([], {}, window, 0.0)
        drag = steady_test(self.t, {"drag_x": F[:, 0]}, window, STEADY_TOL["drag"])
        fabric = steady_test(self.t, {f"{w}_S": S for w, S in self.S.items()}, window, STEADY_TOL["fabric"])
        out = {"reached": drag["reached"] and fabric["reached"], "drag": drag, "fabric": fabric}
        return out

    def summary(self) -> dict:
        """The numbers of the run, JSON-ready, with verdicts: steady state, breakdown, convergence in h."""
        F = np.asarray(self.drag)
        cfg = self.config
        out = {
            "status": self.status,
            "t_end": self.t[-1] if self.t else 0.0,
            "steps": len(self.newton),
            "start_newton": list(self.start.newton_iterations) if self.start else [],
            "start_delta": list(self.start.delta_path) if self.start else [],
            "newton_per_step_mean": float(np.mean(self.newton)) if self.newton else 0.0,
            "newton_per_step_max": int(np.max(self.newton)) if self.newton else 0,
            "coupling_passes_mean": float(np.mean(self.coupling)) if self.coupling else 0.0,
            "psd_projections": int(np.sum(self.psd_points)),
            "min_dissipation": float(np.min(self.min_dissipation)) if self.min_dissipation else None,
            "drag_N_per_m": F[-1].tolist() if len(F) else None,
            "drag_coefficient_F_over_2RP": float(F[-1, 0] / (2 * cfg.radius * cfg.P)) if len(F) else None,
            "traction_drag_N_per_m": list(self.traction_drag),
            "fabric_rate_end": self.fabric_rate,
            "trace_defect": self.trace_defect,
            "min_eigenvalue": self.min_eigenvalue,
            "cavity_fraction": self.cavity_fraction,
        }
        for name, w in self.final.items():
            out[f"{name}_S"] = w["S"]
            out[f"{name}_theta_deg"] = float(np.degrees(w["theta"]))
            out[f"{name}_A"] = w["A"].tolist()
        # breakdown reads a run's .events and .config.shear_rate only; its "strain" is U t/R, the radii towed
        broken = breakdown(cast("ChannelRun", self))
        steady = self.steady_state()
        out["steady_state"] = steady
        out["breakdown"] = broken
        out["events"] = event_records(self.events)
        out["converged_in_h"] = convergence_in_h(cfg, self.material)
        if broken is not None:
            out["values_are"] = "grid-dependent (after a breakdown)"
        elif self.status != "completed":
            out["values_are"] = "NOT steady: the run stopped (the last accepted step's values)"
        else:
            out["values_are"] = "steady (by the stated test)" if steady["reached"] else "NOT steady: at t_end"
        return out


#: The scene's output fields (granular_fem.fem.output.FIELD_NAMES keys).
OUTPUT_FIELDS = (
    "velocity",
    "pressure",
    "stress",
    "dissipation",
    "fabric",
    "fabric_eigenvalues",
    "fabric_direction",
)


def run_obstacle_channel(
    cfg: ObstacleChannel,
    stepping: TimeStepping,
    material: Material | None = None,
    options: SolverOptions | None = None,
    writer_path: str | pathlib.Path | None = None,
    write_every: int = 1,
    progress: Callable[[TransientFlow, StepInfo], None] | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> tuple[ObstacleRun, TransientFlow]:
    """Build the channel (``material`` default :func:`channel_material`), march it to ``stepping.t_end``.

    A failed step is not an exception here: the history up to the failure is
    returned with ``status`` naming the cause.

    Returns:
        (run, flow): the :class:`ObstacleRun` and the :class:`TransientFlow` at the end.
    """
    from ..fem.output import XDMFSeries, output_fields

    material = channel_material(cfg) if material is None else material
    flow, start = build_obstacle_channel(cfg, material, stepping, options, comm=comm)
    probes = obstacle_probes(cfg)
    run = ObstacleRun(cfg, material, start=start)
    writer = None
    if writer_path is not None:
        writer = XDMFSeries(writer_path, flow.domain.mesh, output_fields(flow, include=OUTPUT_FIELDS))
        writer.write(0.0)
    assert flow.fabric is not None  # the scene's grains are non-spherical
    state = {"A": flow.fabric.values()}
    n_own = flow.fabric.num_owned

    def record(f: TransientFlow, info: StepInfo | None) -> None:
        for probe in probes.values():
            probe.record(f)
        if info is None:
            return
        run.newton.append(info.newton_iterations)
        run.coupling.append(info.coupling_iterations)
        run.min_dissipation.append(info.min_dissipation)
        run.psd_points.append(f.advection.stats["psd_points"] if f.advection is not None else 0)
        assert f.fabric is not None  # the scene's grains are non-spherical
        A = f.fabric.values()
        change = float(np.max(np.abs(A - state["A"])[:n_own], initial=0.0))
        run.fabric_rate = comm.allreduce(change, op=MPI.MAX) / info.dt
        state["A"] = A
        if writer is not None and f.step_count % write_every == 0:
            writer.write(f.t)

    record(flow, None)
    try:
        flow.run(callback=record, progress=progress)
    except TransientError as exc:
        run.status = f"stopped at t = {flow.t:.4g}: {exc}"
    run.events = list(flow.events)
    if run.psd_points:  # the transport's counter is cumulative: per-step counts
        run.psd_points = np.diff(np.concatenate([[0], run.psd_points])).tolist()
    run.t, run.drag = probes["drag"].t, probes["drag"].data
    run.S = {name: probes[name].data for name in WINDOWS}
    run.final = window_fabric(cfg, flow)
    run.traction_drag = Drag("stress drag", method="stress").evaluate(flow).tolist()
    run.cavity_fraction = float(CavityFraction("cavity").evaluate(flow))
    A = flow.fabric.values()[:n_own]
    tr = np.abs(np.einsum("nii->n", A) - 1.0).max(initial=0.0)
    run.trace_defect = comm.allreduce(float(tr), op=MPI.MAX)
    lmin = np.linalg.eigvalsh(A)[:, 0].min(initial=np.inf) if len(A) else np.inf
    run.min_eigenvalue = comm.allreduce(float(lmin), op=MPI.MIN)
    if writer is not None and flow.step_count % write_every:
        writer.write(flow.t)
    return run, flow


def fabric_samples(flow: TransientFlow) -> tuple[np.ndarray, np.ndarray] | None:
    """Cell-centre points (n, 2) and fabric (n, 2, 2) of the whole mesh, on rank 0 (None elsewhere).

    The fabric is evaluated at the cell centres (its DG0 interpolation), for
    :func:`granular_fem.plots.fabric_figure`.
    """
    msh = flow.domain.mesh
    S = C.functionspace(msh, C.element("DG", msh, 0, (2, 2)))
    A0 = fem.Function(S)
    assert flow.fabric is not None  # the scene's grains are non-spherical
    A0.interpolate(C.expression(flow.fabric.A, C.interpolation_points(S), msh))
    n = S.dofmap.index_map.size_local
    X = S.tabulate_dof_coordinates()[:n, :2]
    A = A0.x.array.reshape(-1, 2, 2)[:n]
    parts = msh.comm.gather((X, A), root=0)
    if msh.comm.rank != 0:
        return None
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

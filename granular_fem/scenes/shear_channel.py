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

import pathlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from mpi4py import MPI

from ..fem import NormalStress, SolverOptions, Velocity, rectangle
from ..fem.domain import Domain
from ..fem.probes import MeanFabric, WallTraction
from ..fem.stepping import StepInfo
from ..fem.transient import TimeStepping, TransientFlow
from ..friction import ConstantFriction, PowerLawFriction
from ..material import Material
from ..options import NuWeight, check_choice
from ..parameters import CALIBRATED_2D, CALIBRATED_2D_FRICTION, THESIS_ETA, THESIS_PHI, channel_parameters
from ..shape import GrainShape
from ..stress import StressLaw
from ..validate import positive_fields

ChannelStart = Literal["linear", "rest"]
"""Initial state of :class:`ShearChannel`: the linear shear profile, or rest."""
ChannelReversal = Literal["field", "walls"]
"""How :class:`ShearChannel` reverses the shear: the whole field at once, or the walls only."""
ChannelParameters = Literal["thesis", "calibrated"]
"""The law's parameter set: the thesis's (Table 3.2, constant μ_s) or the 2-D DEM calibration's."""

__all__ = [
    "ShearChannel",
    "ChannelRun",
    "channel_law",
    "channel_material",
    "build_shear_channel",
    "set_wall_speed",
    "run_channel",
    "summarise",
    "breakdown",
    "steady_state",
    "reference_1d",
    "mesh_check",
    "verdict",
    "STEADY_WINDOW",
    "STEADY_TOL",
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
        parameters: "thesis" (default): φ, η of Table 3.2 (the stand-in at r_g = 0.2) with
            the constant μ_s; "calibrated": φ, η = ν of
            :data:`granular_fem.parameters.CALIBRATED_2D` (the 2-D DEM rods, μ_p = 0.5) with
            the DEM disks' μ(I) = μ_s + μ_1 I^0.4 (:data:`~granular_fem.parameters.CALIBRATED_2D_FRICTION`),
            for r_g = 0, 0.2, 0.5; then phi, eta and mu_s must not be given.
        d_g: grain size (m) of the calibrated μ(I): I = γ̇ d_g/sqrt(P/ρ_s), 0.032 at the
            channel's shear rate 1/s and P_wall = 0.1 (inside the DEM's 0.01-0.1).
        delta: the regularisation rate δ (1/s); 1e-3 of the wall shear rate by
            default: the homogeneous stress then differs from δ = 0 by a relative
            δ²/(2|D|²) ~ 1e-6, and Newton copes with the reversal, where the
            near-wall shear rate passes through zero (see docs/stability.md).
    """

    r_g: float = 0.5
    phi: float | None = None
    eta: float | None = None
    nu_weight: NuWeight = "unit"
    start: ChannelStart = "linear"
    V_wall: float = 1.0
    P_wall: float = 0.1
    mu_s: float = 0.4
    height: float = 2.0
    length: float = 0.25
    ny: int = 16
    nx: int = 2
    density: float = 1.0
    reversal: ChannelReversal = "field"
    reversal_strain: float | None = None
    delta: float = 1e-3
    parameters: ChannelParameters = "thesis"
    d_g: float = 0.01

    def __post_init__(self) -> None:
        GrainShape(self.r_g)  # validates r_g
        check_choice("ShearChannel", "parameters", self.parameters, ChannelParameters)
        positive_fields(self, ("d_g",))
        if self.parameters == "calibrated":
            if self.phi is not None or self.eta is not None:
                raise ValueError("ShearChannel: parameters='calibrated' sets phi and eta; pass neither")
            if self.r_g != 0.0 and self.r_g not in CALIBRATED_2D:
                raise ValueError(
                    f"ShearChannel: no calibrated 2-D parameters for r_g = {self.r_g}; "
                    f"they exist for 0 and {sorted(CALIBRATED_2D)} (docs/calibration.md section 9)"
                )
        check_choice("ShearChannel", "reversal", self.reversal, ChannelReversal)
        check_choice("ShearChannel", "start", self.start, ChannelStart)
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
    if cfg.parameters == "calibrated":
        calibrated = PowerLawFriction(*CALIBRATED_2D_FRICTION[0.5])
        if cfg.r_g == 0.0:
            return StressLaw.isotropic(calibrated, delta=cfg.delta, d_g=cfg.d_g), shape
        phi, eta, _ = CALIBRATED_2D[cfg.r_g]
        law = StressLaw.thesis_2d(calibrated, phi, eta, nu_weight=cfg.nu_weight, delta=cfg.delta, d_g=cfg.d_g)
        return law, shape
    friction = ConstantFriction(cfg.mu_s)
    if cfg.r_g == 0.0 and cfg.phi is None:
        return StressLaw.isotropic(friction, delta=cfg.delta), shape
    if cfg.phi is None:
        phi, eta = channel_parameters(cfg.r_g)
    else:
        if cfg.eta is None:
            raise ValueError("ShearChannel: phi is given without eta; pass both (e.g. from the calibration)")
        phi, eta = cfg.phi, cfg.eta
    return StressLaw.thesis_2d(friction, phi, eta, nu_weight=cfg.nu_weight, delta=cfg.delta), shape


def channel_material(cfg: ShearChannel) -> Material:
    """The channel's material: :func:`channel_law` with Nadler's fabric equation for the shape."""
    law, shape = channel_law(cfg)
    return Material.of_shape(law, shape)


def build_shear_channel(
    cfg: ShearChannel,
    stepping: TimeStepping,
    options: SolverOptions | None = None,
    domain: Domain | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    material: Material | None = None,
) -> TransientFlow:
    """The transient problem of the channel, initialised (call ``.run()`` on it).

    Args:
        cfg: the channel's configuration.
        stepping: how it is advanced in time.
        options: discretisation and solver options.
        domain: the mesh (default: the rectangle of ``cfg``), with boundaries
            "bottom", "top", "left", "right", left and right periodic.
        comm: the communicator of the built-in mesh.
        material: the grains (default :func:`channel_material` of ``cfg``).
    """
    if domain is None:
        domain = rectangle(comm, cfg.length, cfg.height, cfg.nx, cfg.ny)
    domain.require(["bottom", "top", "left", "right"])
    material = channel_material(cfg) if material is None else material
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
        material,
        conditions,
        stepping,
        density=cfg.density,
        options=options,
        periodic=("right", "left", (xmin - xmax, 0.0)),
    )
    H = cfg.height

    def linear(xx: np.ndarray) -> np.ndarray:
        return np.vstack([V * (1.0 - 2.0 * (xx[1] - y0) / H), np.zeros_like(xx[0])])

    def rest(xx: np.ndarray) -> np.ndarray:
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
        roughness: grid-scale roughness of the velocity gradient per step.
        status: "completed" or the reason the run stopped.
        reversal_strain: strain of the reversal (None if none).
        events: the first time each state criterion fired (TransientFlow.events):
            grid-scale growth, ill-posedness, negative dissipation.
    """

    config: ShearChannel
    t: list = field(default_factory=list)
    strain: list = field(default_factory=list)
    wall_T12: list = field(default_factory=list)
    wall_T22: list = field(default_factory=list)
    A: list = field(default_factory=list)
    newton: list = field(default_factory=list)
    min_dissipation: list = field(default_factory=list)
    roughness: list = field(default_factory=list)
    status: str = "completed"
    reversal_strain: float | None = None
    events: list = field(default_factory=list)

    def arrays(self) -> dict:
        """The history as NumPy arrays."""
        return {
            k: np.asarray(getattr(self, k))
            for k in ("t", "strain", "wall_T12", "wall_T22", "A", "newton", "min_dissipation")
        }


def run_channel(
    cfg: ShearChannel,
    stepping: TimeStepping,
    total_strain: float,
    options: SolverOptions | None = None,
    writer_path: str | pathlib.Path | None = None,
    write_every: int = 1,
    progress: Callable[[TransientFlow, StepInfo], None] | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
    material: Material | None = None,
    until_steady: bool = False,
    start_dt: float | None = None,
    start_strain: float = 0.5,
) -> ChannelRun:
    """Run the channel to ``total_strain`` (reversing at cfg.reversal_strain), recording its history.

    An ill-posed or failed run is not an exception here: the history up to
    the failure is returned with ``status`` naming the cause (and nothing
    non-finite in it).

    Args:
        cfg: the channel.
        stepping: the time stepping (its dt is the step after the start).
        total_strain: the strain at which the run ends; with ``until_steady``
            the strain sheared after the reversal.
        options: discretisation and solver options.
        writer_path: an XDMF file for the fields, or None.
        write_every: write the fields every this many steps.
        progress: a progress callback (e.g. ProgressLine).
        comm: the communicator of the built-in mesh.
        material: the grains (default :func:`channel_material`).
        until_steady: shear forward until the steady-state test
            (:func:`steady_state`) passes, or one strain unit past a breakdown
            (:func:`breakdown`), at most to ``cfg.reversal_strain``, then
            reverse there (the reversal strain reached is recorded).
        start_dt: the step over the first ``start_strain`` (default dt): from
            rest the wall cells shear at |ΔV|/h first, and a step that resolves
            that early transient is h/H times the later one.
        start_strain: the strain run with ``start_dt``.
    """
    from ..fem.output import FIELD_NAMES, XDMFSeries, fabric_fields
    from ..fem.transient import TransientError

    flow = build_shear_channel(cfg, stepping, options, comm=comm, material=material)
    run = ChannelRun(cfg, reversal_strain=cfg.reversal_strain)
    rate = abs(cfg.shear_rate)
    writer = None
    if writer_path is not None:
        import ufl

        v, p = ufl.split(flow.w)
        fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["pressure"]: p, FIELD_NAMES["stress"]: flow.stress}
        fields[FIELD_NAMES["dissipation"]] = flow.dissipation_field
        if flow.has_fabric:
            assert flow.fabric is not None  # has_fabric
            fields[FIELD_NAMES["fabric"]] = flow.fabric.A
            fields.update(fabric_fields(flow.fabric.A))
        writer = XDMFSeries(writer_path, flow.domain.mesh, fields)
        writer.write(0.0)

    wall, fabric = WallTraction("top wall mean T n [Pa]", boundary="top"), MeanFabric("mean fabric")

    def record(f: TransientFlow, info: StepInfo | None) -> None:
        tr = np.asarray(wall.record(f))
        run.t.append(f.t)
        run.strain.append(rate * f.t)
        run.wall_T12.append(tr[0])
        run.wall_T22.append(tr[1])
        run.A.append(fabric.record(f))
        if info is not None:
            run.newton.append(info.newton_iterations)
            run.min_dissipation.append(info.min_dissipation)
            run.roughness.append(info.roughness)
        if writer is not None and info is not None and f.step_count % write_every == 0:
            writer.write(f.t)

    def steady(f: TransientFlow, info: StepInfo) -> bool:
        """Steady, or one strain unit past the breakdown (later values would be grid-dependent)."""
        h = run.arrays()
        if steady_state(h["strain"], h["wall_T12"] / cfg.P_wall, h["A"], h["strain"][-1])["reached"]:
            return True
        broken = [e.t for e in f.events if e.kind in BREAKDOWN_KINDS]
        return bool(broken) and rate * (f.t - min(broken)) >= 1.0

    record(flow, None)
    t_rev = cfg.time_of_strain(cfg.reversal_strain) if cfg.reversal_strain is not None else None
    t_end = cfg.time_of_strain(total_strain)
    if until_steady and t_rev is None:
        raise ValueError("run_channel: until_steady needs cfg.reversal_strain (the longest forward shear)")
    try:
        if start_dt is not None:
            flow.run(min(cfg.time_of_strain(start_strain), t_rev or t_end), callback=record, dt=start_dt)
        if until_steady:
            flow.run(t_rev, callback=record, progress=progress, until=steady)
            run.reversal_strain = rate * flow.t
            t_rev, t_end = flow.t, flow.t + t_end
        if t_rev is not None and (until_steady or t_rev < t_end):
            flow.run(t_rev, callback=record, progress=progress)
            set_wall_speed(flow, -cfg.V_wall)
            if cfg.reversal == "field":
                flow.scale_velocity(-1.0)
        flow.run(t_end, callback=record, progress=progress)
    except TransientError as exc:
        run.status = f"stopped at t = {flow.t:.4g}: {exc}"
    run.events = list(flow.events)
    return run


#: The steady-state test: over the last STEADY_WINDOW strain units of the forward
#: shear, T12/P and every component of the mean fabric vary by less than STEADY_TOL.
STEADY_WINDOW, STEADY_TOL = 1.0, 1e-3

#: The state criteria after which a channel's values depend on the mesh.
BREAKDOWN_KINDS = ("grid_scale_growth", "ill_posed")


def breakdown(run: ChannelRun) -> dict | None:
    """Where the run left the state the mesh can resolve: the first grid-scale growth or ill-posedness."""
    rate = abs(run.config.shear_rate)
    events = [e for e in run.events if e.kind in BREAKDOWN_KINDS]
    if not events:
        return None
    first = min(events, key=lambda e: e.t)
    return {"t": first.t, "strain": rate * first.t, "criterion": first.kind, "message": first.message}


def steady_state(strain: np.ndarray, T12: np.ndarray, A: np.ndarray, end: float) -> dict:
    """The steady-state test on the history up to strain ``end`` (STEADY_WINDOW, STEADY_TOL)."""
    window = (strain >= end - STEADY_WINDOW - 1e-12) & (strain <= end + 1e-12)
    if strain[0] > end - STEADY_WINDOW or window.sum() < 2:
        return {
            "reached": False,
            "window": [end - STEADY_WINDOW, end],
            "reason": "history shorter than the window",
        }
    t12_range = float(np.ptp(T12[window]))
    a_range = float(np.max(np.ptp(A[window].reshape(window.sum(), -1), axis=0)))
    return {
        "reached": bool(t12_range < STEADY_TOL and a_range < STEADY_TOL),
        "window": [end - STEADY_WINDOW, end],
        "T12_over_P_range": t12_range,
        "A_range": a_range,
        "tolerance": STEADY_TOL,
    }


def summarise(run: ChannelRun) -> dict:
    """The summary numbers of a run (MODEL.md 6.2), each trusted or flagged.

    Values are taken from the history before the breakdown (the first
    grid-scale growth or ill-posedness, :func:`breakdown`), where the mesh
    resolves the flow; "steady" values only where the steady-state test
    (:func:`steady_state`) passes before the breakdown and the reversal.
    Otherwise the key holds None and ``final_*`` the value at the end of the
    forward shear, with ``final_values_grid_dependent`` saying whether the
    breakdown came first.
    """
    h = run.arrays()
    cfg = run.config
    P = cfg.P_wall
    strain = h["strain"]
    forward = strain <= (run.reversal_strain if run.reversal_strain is not None else np.inf) + 1e-12
    if forward.sum() < 2:
        return {"status": run.status, "breakdown": breakdown(run)}
    broken = breakdown(run)
    trusted = forward & (strain <= (broken["strain"] if broken else np.inf) - 1e-12)
    trusted[0] = True
    A_fwd, T12_fwd = h["A"][forward], h["wall_T12"][forward] / P
    A, T12, s_tr = h["A"][trusted], h["wall_T12"][trusted] / P, strain[trusted]
    end = float(s_tr[-1])
    steady = steady_state(s_tr, T12, A, end)
    eig = np.linalg.eigvalsh(A[-1])[::-1]
    dA11 = A_fwd[:, 0, 0] - A_fwd[0, 0, 0]
    target = 0.95 * dA11[-1]
    reach: np.ndarray | list[int] = (
        np.flatnonzero(np.abs(dA11) >= abs(target) - 1e-15) if abs(dA11[-1]) > 1e-12 else []
    )
    i_min = int(np.argmin(np.abs(T12)))
    out = {
        "status": run.status,
        "breakdown": broken,
        "trusted_until_strain": end,
        "steady_state": steady,
        "steady_A_eigenvalues": eig.tolist() if steady["reached"] else None,
        "steady_A11_A12_A22": [A[-1, 0, 0], A[-1, 0, 1], A[-1, 1, 1]] if steady["reached"] else None,
        "steady_wall_T12_over_P": float(T12[-1]) if steady["reached"] else None,
        "final_wall_T12_over_P": float(T12_fwd[-1]),
        "forward_end_strain": float(strain[forward][-1]),
        "final_A_eigenvalues": np.linalg.eigvalsh(A_fwd[-1])[::-1].tolist(),
        "final_values_grid_dependent": broken is not None,
        "min_wall_abs_T12_over_P": float(abs(T12[i_min])),
        "strain_of_min": float(s_tr[i_min]),
        "strain_to_95pct_A11": float(strain[forward][reach[0]]) if len(reach) and steady["reached"] else None,
        "newton_per_step_mean": float(np.mean(h["newton"])) if len(h["newton"]) else 0.0,
        "newton_per_step_max": int(np.max(h["newton"])) if len(h["newton"]) else 0,
        "min_dissipation": float(np.min(h["min_dissipation"])) if len(h["min_dissipation"]) else None,
        "final_strain": float(strain[-1]),
    }
    if run.reversal_strain is not None and (~forward).any():
        Ar = h["A"][~forward]
        after = {
            "after_reversal_A11_A12_A22": [Ar[-1, 0, 0], Ar[-1, 0, 1], Ar[-1, 1, 1]],
            "after_reversal_wall_T12_over_P": float(h["wall_T12"][~forward][-1] / P),
            "min_abs_A12_after_reversal": float(np.min(np.abs(Ar[:, 0, 1]))),
        }
        out.update(after)
        out["after_reversal_grid_dependent"] = broken is not None
    return out


def reference_1d(cfg: ShearChannel, strain: float, n_cells: int = 64) -> dict:
    """The independent 1-D reference (:mod:`granular_fem.channel1d`) of the channel, to ``strain``.

    The steady values where its own history passes the steady-state test, else
    its values at ``strain`` with ``steady_state.reached`` False.
    """
    from ..channel1d import ChannelConfig
    from ..channel1d import run_channel as run_1d

    material = channel_material(cfg)
    res = run_1d(
        ChannelConfig(
            material.law,
            material.fabric or GrainShape(0.0).fabric_model(),
            t_end=cfg.time_of_strain(strain),
            n_cells=n_cells,
            height=cfg.height,
            v_bottom=cfg.V_wall,
            v_top=-cfg.V_wall,
            p_wall=cfg.P_wall,
            rho=cfg.density,
            start=cfg.start,
            n_output=max(2, int(20 * strain) + 1),
        )
    )
    T12, A = res.T12_wall / cfg.P_wall, res.A.mean(axis=1)
    steady = steady_state(res.strain, T12, A, float(res.strain[-1]))
    return {
        "n_cells": n_cells,
        "steady_state": steady,
        "wall_T12_over_P": float(T12[-1]),
        "A_eigenvalues": np.linalg.eigvalsh(A[-1])[::-1].tolist(),
        "strain": float(res.strain[-1]),
    }


def mesh_check(coarse: dict, fine: dict, ny_fine: int, rtol: float = 1e-2) -> dict:
    """Whether a run's trusted values agree with a run on a finer mesh (relative difference < rtol)."""
    out: dict = {"ny_fine": ny_fine, "rtol": rtol}
    for key in ("steady_wall_T12_over_P", "min_wall_abs_T12_over_P"):
        a, b = coarse.get(key), fine.get(key)
        out[key] = None if a is None or b is None else {"coarse": a, "fine": b, "rel": abs(a - b) / abs(b)}
    rels = [v["rel"] for k, v in out.items() if isinstance(v, dict)]
    both_steady = (
        coarse.get("steady_wall_T12_over_P") is not None and fine.get("steady_wall_T12_over_P") is not None
    )
    out["converged"] = bool(both_steady and rels and max(rels) < rtol)
    return out


def verdict(s: dict) -> str:
    """One line: the steady wall stress where it is trusted, else what was reached and why not."""
    if s.get("steady_wall_T12_over_P") is not None:
        text = f"steady T12/P {s['steady_wall_T12_over_P']:+.4f} by strain {s['trusted_until_strain']:.2f}"
    elif "final_wall_T12_over_P" in s:
        text = f"NOT steady: T12/P {s['final_wall_T12_over_P']:+.4f} at strain {s['forward_end_strain']:.2f}"
    else:
        text = "no forward history"
    if s.get("breakdown"):
        b = s["breakdown"]
        why = "the law ill-posed" if b["criterion"] == "ill_posed" else "grid-scale growth"
        text += f"; {why} from strain {b['strain']:.2f}: later values not converged"
    if not s["status"].startswith("completed"):
        text += f"; {s['status'][:40]}"
    return text

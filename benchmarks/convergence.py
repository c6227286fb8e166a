"""Mesh convergence of the annular shear cell, the towed cylinder and the shear channel with elongated grains.

Each scene is run on the Cauchy ladder h, h/√2, h/2 and compared between
successive meshes: for a functional Q_h, the observed order is
``log(|Q_h - Q_{h/√2}| / |Q_{h/√2} - Q_{h/2}|) / log √2``. The laws are
checked first with :func:`granular_fem.wellposed.short_wave_stability` at the
fabric and flow reached (``docs/stability.md``, section 11; the numbers are in
``docs/validation.md``).

Run (``PYTHONPATH=. .venv/bin/python benchmarks/convergence.py …``; the ladders of docs/validation.md):

* ``wellposed``: the scene laws' ill-posed I ranges (docs/stability.md section 11);
* ``annulus --hs 0.2 0.1414 0.1 0.0707 0.05 --t_end 0.5``: the demo's rods;
* ``annulus --friction barker_gray --phi 1.3513513513513513 --tau 0.45 --hs … --t_end 0.5``;
* ``annulus --friction barker_gray --phi 1 --eta 0 --tau 0.6 …``: spheres (the control);
* ``annulus --friction barker_gray --phi 1.3513513513513513 --tau 0.45 --inner_ratio 0.125
  --grading 0.25 --hs 0.2 0.1414 0.1 0.0707 0.05 --t_end 0.5``: the same on meshes graded towards
  the inner wall (size h/8 there, h from 0.25 m on);
* ``obstacle --hs 0.1 0.0707 0.05 0.0354 0.025 [--friction barker_gray]``: the drag (h on the
  cylinder 0.3 h; ``--obstacle_ratio 0.15 --hs 0.1 0.0707 0.05 0.0354``: the ladder of
  tests/test_convergence_obstacle.py);
* ``channel --nys 8 16 32 64 --ref_cells 32 64 128 256``: the shear channel from rest with the
  well-posed rods (:func:`channel_material`), Δt = 0.4 h, the 1-D reference beside it (ratio 2);
* ``--quick``: the short ladders of tests/test_wellposed_convergence.py;
* ``--out FILE`` writes a ladder's rows as JSON; ``one --h H`` runs one annulus mesh.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import ufl
from mpi4py import MPI

from granular_fem.fem import fields
from granular_fem.fem.meshes import annulus
from granular_fem.fem.stepping import TimeStepping
from granular_fem.fem.transient import TransientError
from granular_fem.friction import BarkerGrayFriction, FrictionLaw, PowerLawFriction
from granular_fem.material import Material
from granular_fem.scenes.annular_cell import AnnularCell, build_annular_cell
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, phi_from_thesis
from granular_fem.wellposed import short_wave_stability

#: The friction of demos/custom_geometry.py and of the towed cylinder.
FRICTION = PowerLawFriction(mu_s=0.4, mu_1=0.5, alpha=0.4)
#: Barker & Gray's regularised μ(I) (the OpenFOAM-muI values): well-posed for 1e-6 < I < 10 with
#: r_g = 0.5, η = ν = -0.26, φ = 1/(1 + η), at the plane-shear and the isotropic fabric.
WELL_POSED_FRICTION = BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069)
FRICTIONS = {"power": FRICTION, "barker_gray": WELL_POSED_FRICTION}
#: Radii of the Gaussian-weighted profile samples (m) and the weight's width.
PROFILE_R = (1.05, 1.1, 1.15, 1.2, 1.3)
PROFILE_WIDTH = 0.03


def rods_material(
    phi: float = 2.836,
    eta: float = -0.26,
    r_g: float = 0.5,
    delta: float = 1e-3,
    friction: FrictionLaw = FRICTION,
) -> Material:
    """The rods of demos/custom_geometry.py (thesis_2d φ = 2.836, η = ν = -0.26, r_g = 0.5) or a variant."""
    law = StressLaw.thesis_2d(friction, phi=phi, eta=eta, d_g=0.04, rho_s=1.0, delta=delta)
    return Material.of_shape(law, GrainShape(r_g))


def annulus_functionals(flow, cfg: AnnularCell) -> dict:
    """Torques (reaction), inner-wall ω, Gaussian-weighted v_θ(r) and fabric anisotropy samples."""
    x = ufl.SpatialCoordinate(flow.domain.mesh)
    v = ufl.split(flow.w)[0]
    r = ufl.sqrt(x[0] ** 2 + x[1] ** 2)
    v_theta = (x[0] * v[1] - x[1] * v[0]) / r
    # without a fabric (isotropic law) the samples are those of the isotropic fabric 1/2
    A = flow.fabric.A if flow.fabric is not None else ufl.Identity(2) / 2
    # A in the polar frame: A_rr, A_rθ (the fabric's orientation relative to the flow)
    er = ufl.as_vector([x[0] / r, x[1] / r])
    et = ufl.as_vector([-x[1] / r, x[0] / r])
    A_rr, A_rt = ufl.dot(er, A * er), ufl.dot(er, A * et)
    out = {
        "torque_inner": fields.boundary_torque(flow, "inner"),
        "torque_outer": fields.boundary_torque(flow, "outer"),
        "omega_inner": fields.boundary_average(flow, "inner", v_theta / r, key="omega"),
    }
    for rj in PROFILE_R:
        w = ufl.exp(-(((r - rj) / PROFILE_WIDTH) ** 2))
        mass = fields.average(flow, w, key=("w", rj))
        out[f"v_theta({rj})"] = fields.average(flow, w * v_theta, key=("v", rj)) / mass
        out[f"A_rr({rj})"] = fields.average(flow, w * A_rr, key=("Arr", rj)) / mass
        out[f"A_rt({rj})"] = fields.average(flow, w * A_rt, key=("Art", rj)) / mass
    out["imposed_torque"] = 2 * math.pi * cfg.R_i**2 * cfg.tau_ratio * cfg.P
    return out


def state_verdict(flow, law: StressLaw, n_max: int = 300, n_directions: int = 90) -> dict:
    """Hadamard stability at fixed fabric of the state reached, cell by cell (owned cells, all ranks).

    L = grad v, A and p at the cell midpoints (DG0 interpolation); each
    shearing cell (|D| > δ) is tested as a homogeneous state with
    :func:`~granular_fem.wellposed.short_wave_stability` (at most ``n_max``
    cells per rank, evenly spaced). Returns the fraction of the tested cells
    that are ill-posed, the smallest modulus, and the I range of the ill-posed ones.
    """
    msh = flow.domain.mesh
    v, p = ufl.split(flow.w)
    d = msh.geometry.dim
    n_own = msh.topology.index_map(d).size_local
    L = fields.sample(ufl.grad(v), msh).x.array.reshape(-1, d, d)[:n_own]
    A = None
    if flow.fabric is not None:
        A = fields.sample(flow.fabric.A, msh).x.array.reshape(-1, d, d)[:n_own]
    P = fields.sample(p, msh).x.array[:n_own]
    L = L - np.einsum("nii->n", L)[:, None, None] * np.eye(d) / d  # the isochoric part
    D = 0.5 * (L + np.transpose(L, (0, 2, 1)))
    shearing = np.flatnonzero((np.linalg.norm(D, axis=(1, 2)) > law.delta) & (P > 0))
    pick = (
        shearing[np.linspace(0, len(shearing) - 1, min(n_max, len(shearing))).astype(int)]
        if len(shearing)
        else []
    )
    moduli, I_bad = [], []
    for k in pick:
        Ak = None if A is None else A[k]
        s = short_wave_stability(law, L[k], Ak, float(P[k]), n_directions=n_directions)
        moduli.append(s.min_modulus)
        if not s.well_posed:
            gd = math.sqrt(2.0) * float(np.linalg.norm(D[k]))
            I_bad.append(gd * law.d_g / math.sqrt(float(P[k]) / law.rho_s))
    comm = msh.comm
    n = comm.allreduce(len(moduli), op=MPI.SUM)
    bad = comm.allreduce(len(I_bad), op=MPI.SUM)
    mmin = comm.allreduce(min(moduli, default=math.inf), op=MPI.MIN)
    I_lo = comm.allreduce(min(I_bad, default=math.inf), op=MPI.MIN)
    I_hi = comm.allreduce(max(I_bad, default=-math.inf), op=MPI.MAX)
    return {
        "cells_tested": n,
        "ill_posed_fraction": bad / max(n, 1),
        "min_modulus": mmin,
        "ill_posed_I": (I_lo, I_hi),
    }


def run_annulus(
    h: float,
    material: Material,
    tau_ratio: float = 1.5,
    dt: float = 0.05,
    t_end: float = 2.0,
    steady_tol: float = 1e-3,
    comm: MPI.Comm = MPI.COMM_WORLD,
    angular_momentum: bool = False,
    inner_ratio: float | None = None,
    grading: float | None = None,
) -> dict:
    """Spin the cell up from rest (isotropic fabric, advected) until ω is steady; return the functionals.

    Steady-state test: |Δω|/(Δt |ω|) < steady_tol (1/s) over the last step.
    With ``inner_ratio`` the mesh is graded towards the inner wall: size
    h·inner_ratio there, h from the distance ``grading`` on
    (:func:`granular_fem.fem.meshes.annulus`).
    With ``angular_momentum`` the history of J = ∫ ρ (x × v) dx is kept and
    ``dJ_dt`` (its BDF2 derivative at the end, the scheme's own) is returned:
    the torque balance is M_inner + M_outer = dJ/dt.
    """
    cfg = AnnularCell(h=h, tau_ratio=tau_ratio)
    stepping = TimeStepping(dt=dt, t_end=t_end, convection=True, advect_fabric=True, coupling_tol=1e-8)
    h_inner = None if inner_ratio is None else inner_ratio * h
    domain = annulus(comm, R_i=cfg.R_i, R_o=cfg.R_o, h=h, h_inner=h_inner, grading=grading)
    flow = build_annular_cell(cfg, material, stepping, domain=domain, comm=comm)
    flow.set_initial(pressure=cfg.P, fabric=np.eye(2) / 2 if material.needs_fabric else None)
    x = ufl.SpatialCoordinate(domain.mesh)
    v = ufl.split(flow.w)[0]
    omega = (x[0] * v[1] - x[1] * v[0]) / (x[0] ** 2 + x[1] ** 2)
    hist = {"t": [], "omega": [], "J": []}
    area = math.pi * (cfg.R_o**2 - cfg.R_i**2)
    rho = float(flow.rho.value)

    def record(f, info) -> None:
        hist["t"].append(f.t)
        hist["omega"].append(fields.boundary_average(f, "inner", omega, key="omega"))
        if angular_momentum:
            hist["J"].append(rho * area * fields.average(f, x[0] * v[1] - x[1] * v[0], key="J"))

    def steady(f, info) -> bool:
        if len(hist["omega"]) < 3:
            return False
        w1, w0 = hist["omega"][-1], hist["omega"][-2]
        return abs(w1 - w0) / (info.dt * max(abs(w1), 1e-12)) < steady_tol

    cpu = time.process_time()
    status = "steady"
    try:
        flow.run(t_end, callback=record, until=steady)
        if not steady(flow, flow.history[-1]):
            status = f"not steady at t = {flow.t:.3g}"
    except TransientError as exc:
        status = f"stopped at t = {flow.t:.4g}: {type(exc).__name__}: {str(exc)[:200]}"
    n_cells = comm.allreduce(domain.mesh.topology.index_map(2).size_local, op=MPI.SUM)
    out = {
        "h": h,
        "h_inner": h if h_inner is None else h_inner,
        "cells": n_cells,
        "status": status,
        "t": flow.t,
        "steps": len(flow.history),
    }
    out |= annulus_functionals(flow, cfg)
    out["verdict"] = state_verdict(flow, material.law)
    out["cpu_s"] = comm.allreduce(time.process_time() - cpu, op=MPI.SUM)
    out["omega_history"] = hist["omega"]
    if angular_momentum and len(hist["J"]) >= 3:
        J, dt_last = hist["J"], hist["t"][-1] - hist["t"][-2]
        out["dJ_dt"] = (3 * J[-1] - 4 * J[-2] + J[-3]) / (2 * dt_last)
    return out


def run_obstacle(
    h: float,
    h_obstacle: float,
    dt: float = 0.1,
    t_end: float = 2.0,
    comm: MPI.Comm = MPI.COMM_WORLD,
    verdict: bool = True,
    **cfg_kw,
) -> dict:
    """The towed cylinder (demos/obstacle_channel.py's quick channel) on one mesh: the drag by reaction.

    ``drag_x_start`` is the drag of the steady start (the fresh, isotropic grains, t = 0),
    ``drag_x`` the drag at ``t_end`` with the fabric advected; ``verdict`` (default on)
    adds :func:`state_verdict` of the end state.
    """
    from granular_fem.scenes.obstacle_channel import ObstacleChannel, channel_laws, run_obstacle_channel

    cfg = ObstacleChannel(h=h, h_obstacle=h_obstacle, **cfg_kw)
    stepping = TimeStepping(dt=dt, t_end=t_end, convection=True, advect_fabric=True, coupling="lagged")
    cpu = time.process_time()
    run, flow = run_obstacle_channel(cfg, stepping, comm=comm)
    F = np.asarray(run.drag)
    law = channel_laws(cfg)[0]
    out = {
        "h": h,
        "h_obstacle": h_obstacle,
        "status": run.status,
        "t": run.t[-1],
        "drag_x": float(F[-1, 0]),
        "drag_y": float(F[-1, 1]),
        "drag_x_previous_step": float(F[-2, 0]) if len(F) > 1 else math.nan,
        "drag_x_start": float(F[0, 0]),
        "traction_drag_x": run.traction_drag[0],
        "wake_S": run.final["wake"]["S"],
        "fabric_rate_end": run.fabric_rate,
        "cavity_fraction": run.cavity_fraction,
        "verdict": state_verdict(flow, law) if verdict else None,
        "cpu_s": comm.allreduce(time.process_time() - cpu, op=MPI.SUM),
    }
    return out


#: Strains at which the channel's wall stress is compared (strain |ΔV| t/H; t = strain for the scene).
CHANNEL_STRAINS = (0.5, 1.0, 2.5)


def channel_material(d_g: float = 1.0, delta: float = 1e-3) -> Material:
    """The shear channel's rods (r_g = 0.5, η = ν = -0.26) with φ = 1/(1 + η) and Barker–Gray μ(I).

    The scene's thesis law (φ = 4.01/√2, constant μ) is ill-posed at fixed
    fabric and softens with strain at a rate-independent stress, so its wall
    stress from rest does not converge (docs/stability.md 9c). This one is
    well-posed at every state of the run (``state_verdict``) and rate-dependent,
    so the softening is bounded. d_g = 1 m: I = γ̇ d_g/√(P/ρ_s) ≈ 3 at the mean
    shear rate of the scene (V = 1, H = 2, P = 0.1).
    """
    law = StressLaw.thesis_2d(WELL_POSED_FRICTION, 1 / 0.74, -0.26, delta=delta, d_g=d_g)
    return Material.of_shape(law, GrainShape(0.5))


def run_channel_rest(
    ny: int,
    material: Material,
    dt: float = 0.05,
    strains: tuple[float, ...] = CHANNEL_STRAINS,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> dict:
    """The shear channel (scenes.shear_channel, nx = 1) from rest on ny cells: wall T12/P at ``strains``.

    Each accepted step whose strain reaches one of ``strains`` is tested with
    :func:`state_verdict` (the law well-posed at the fabric and flow reached);
    the largest ill-posed fraction over those states is returned.
    """
    from granular_fem.scenes.shear_channel import ShearChannel
    from granular_fem.scenes.shear_channel import run_channel as run_fe

    cfg = ShearChannel(r_g=0.5, ny=ny, nx=1, start="rest")
    rate = abs(cfg.shear_rate)
    verdicts: list[dict] = []
    todo = sorted(strains)

    def check(flow, info) -> None:
        if todo and rate * flow.t >= todo[0] - 1e-9:
            todo.pop(0)
            verdicts.append(state_verdict(flow, material.law, n_max=200, n_directions=90))

    cpu = time.process_time()
    run = run_fe(
        cfg,
        TimeStepping(dt=dt, t_end=max(strains)),
        max(strains),
        material=material,
        progress=check,
        comm=comm,
    )
    h = run.arrays()
    T12 = h["wall_T12"] / cfg.P_wall
    A = h["A"]
    out = {
        "ny": ny,
        "h": cfg.height / ny,
        "dt": dt,
        "status": run.status,
        "events": [e.kind for e in run.events],
    }
    for e in strains:
        out[f"T12/P({e:g})"] = float(np.interp(e, h["strain"], T12))
        out[f"A12({e:g})"] = float(np.interp(e, h["strain"], A[:, 0, 1]))
    out["ill_posed_fraction_max"] = max((v["ill_posed_fraction"] for v in verdicts), default=math.nan)
    out["min_modulus"] = min((v["min_modulus"] for v in verdicts), default=math.nan)
    out["cpu_s"] = comm.allreduce(time.process_time() - cpu, op=MPI.SUM)
    return out


def channel_reference(n_cells: int, material: Material, strains: tuple[float, ...] = CHANNEL_STRAINS) -> dict:
    """The 1-D reference (granular_fem.channel1d, LSODA at rtol 1e-8) of :func:`run_channel_rest`."""
    from granular_fem.channel1d import ChannelConfig
    from granular_fem.channel1d import run_channel as run_1d
    from granular_fem.scenes.shear_channel import ShearChannel

    cfg = ShearChannel(r_g=0.5, start="rest")
    assert material.fabric is not None
    cpu = time.process_time()
    walls = {"v_bottom": cfg.V_wall, "v_top": -cfg.V_wall, "p_wall": cfg.P_wall, "rho": cfg.density}
    t_end, n_output = cfg.time_of_strain(max(strains)), int(round(20 * max(strains))) + 1
    one_d = ChannelConfig(
        material.law,
        material.fabric,
        t_end,
        n_cells,
        height=cfg.height,
        start="rest",
        n_output=n_output,
        **walls,
    )
    res = run_1d(one_d)
    T12, A = res.T12_wall / cfg.P_wall, res.A.mean(axis=1)
    out: dict = {"n_cells": n_cells}
    for e in strains:
        out[f"T12/P({e:g})"] = float(np.interp(e, res.strain, T12))
        out[f"A12({e:g})"] = float(np.interp(e, res.strain, A[:, 0, 1]))
    out["cpu_s"] = time.process_time() - cpu
    return out


def richardson(rows: list[dict], key: str, ratio: float) -> dict:
    """The limit of Q from its last three values (mesh ratio ``ratio``), at the observed order.

    p = log(|Q_1 - Q_2| / |Q_2 - Q_3|)/log(ratio); Q_∞ = Q_3 + (Q_3 - Q_2)/(ratio^p - 1); the error
    estimate of Q_3 is |Q_∞ - Q_3|.
    """
    q1, q2, q3 = (r[key] for r in rows[-3:])
    p = math.log(abs(q1 - q2) / abs(q2 - q3)) / math.log(ratio)
    limit = q3 + (q3 - q2) / (ratio**p - 1)
    return {"order": p, "limit": limit, "error_estimate": abs(limit - q3)}


def scene_laws() -> dict:
    """The repository's scene laws as configured (and the well-posed alternatives): name -> (law, r_g)."""
    from granular_fem.friction import ConstantFriction, JopFriction
    from granular_fem.scenes.obstacle_channel import ObstacleChannel, channel_laws
    from granular_fem.scenes.shear_channel import ShearChannel, channel_law

    out = {}
    for r_g in (0.0, 0.2, 0.5):
        out[f"shear_channel r_g={r_g} (constant mu 0.4)"] = (channel_law(ShearChannel(r_g=r_g))[0], r_g)
    spheres = StressLaw.isotropic(FRICTION, d_g=0.04, rho_s=1.0, delta=1e-3)
    out["custom_geometry spheres (power law)"] = (spheres, 0.0)
    out["custom_geometry rods (phi 2.836, power law)"] = (rods_material().law, 0.5)
    out["obstacle_channel (phi 1/(1+eta), power law)"] = (channel_laws(ObstacleChannel())[0], 0.5)
    out["rods, phi 1/(1+eta), Barker-Gray"] = (rods_material(1 / 0.74, friction=WELL_POSED_FRICTION).law, 0.5)
    wp = channel_laws(ObstacleChannel(friction=WELL_POSED_FRICTION))[0]
    out["obstacle_channel, Barker-Gray"] = (wp, 0.5)
    out["shear_channel r_g=0.5, phi 1/(1+eta), Barker-Gray"] = (channel_material().law, 0.5)
    # the inclined layers (granular_fem.verification.bagnold; tests/test_steady_fabric_layer.py)
    jop = JopFriction(0.38, 0.64, 0.3)
    out["inclined layer spheres (Jop)"] = (StressLaw.isotropic(jop, d_g=0.04, rho_s=1.0, delta=1e-4), 0.0)
    out["inclined layer rods (phi_thesis 4.01, Jop)"] = (
        StressLaw.thesis_2d(jop, phi_from_thesis(4.01), -0.26, d_g=0.04, rho_s=1.0, delta=1e-4),
        0.5,
    )
    out["inclined layer rods, phi 1/(1+eta), Barker-Gray"] = (
        StressLaw.thesis_2d(WELL_POSED_FRICTION, 1 / 0.74, -0.26, d_g=0.04, rho_s=1.0, delta=1e-4),
        0.5,
    )
    # the 3-D calibration box's fit (docs/calibration.md, mu_p = 0.5, r_g = 0.5: phi 4.016, eta -3/4)
    box = PowerLawFriction(0.333, 0.196, 0.4)
    out["calibrate_3d box spheres (power law)"] = (StressLaw.isotropic(box, delta=1e-6, dim=3), 0.0)
    out["calibrate_3d box r_g=0.5 (phi_thesis 4.016, eta -0.75)"] = (
        StressLaw.thesis_3d(box, phi_from_thesis(4.016), -0.75, delta=1e-6),
        0.5,
    )
    out["calibrate_3d box r_g=0.5, phi 1/(1+2eta/3), Barker-Gray"] = (
        StressLaw.thesis_3d(WELL_POSED_FRICTION, 1 / (1 - 0.5), -0.75, delta=1e-6),
        0.5,
    )
    del ConstantFriction
    return out


def well_posed_ranges(law: StressLaw, r_g: float, p: float = 1.0, n: int = 29) -> tuple[list, list]:
    """Plane shear at the steady fabric, I = 1e-6 … 10, pressure p: the I values tested, ill-posed or not."""
    from granular_fem.fabric.steady import steady_fabric
    from granular_fem.shape import GrainShape

    Is = np.logspace(-6, 1, n)
    bad = []
    d = law.dim or 2
    for I in Is:
        gd = I * math.sqrt(p / law.rho_s) / law.d_g
        L = np.zeros((d, d))
        L[0, 1] = gd
        A = None
        if law.needs_fabric:
            shape = GrainShape(r_g)
            A = steady_fabric(L, shape.lam, shape.psi)
        bad.append(not short_wave_stability(law, L, A, p, n_directions=180 if d == 2 else 60).well_posed)
    return Is.tolist(), bad


def observed_orders(rows: list[dict], keys: list[str], ratio: float = math.sqrt(2)) -> dict:
    """Cauchy differences |Q_k - Q_{k+1}| and the observed order from three meshes refined by ``ratio``."""
    out = {}
    for k in keys:
        q = [r[k] for r in rows]
        d = [abs(q[i] - q[i + 1]) for i in range(len(q) - 1)]
        order = [
            math.log(d[i] / d[i + 1]) / math.log(ratio) if d[i + 1] > 0 else math.inf
            for i in range(len(d) - 1)
        ]
        out[k] = {"values": q, "differences": d, "order": order}
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("what", choices=["annulus", "obstacle", "channel", "wellposed", "one"])
    parser.add_argument("--h", type=float, default=0.2)
    parser.add_argument("--phi", type=float, default=2.836)
    parser.add_argument("--eta", type=float, default=-0.26)
    parser.add_argument("--tau", type=float, default=1.5)
    parser.add_argument("--dt", type=float, default=0.05)
    parser.add_argument("--t_end", type=float, default=2.0)
    parser.add_argument("--delta", type=float, default=1e-3)
    parser.add_argument("--hs", type=float, nargs="+", default=[0.2, 0.2 / math.sqrt(2), 0.1])
    parser.add_argument("--friction", choices=sorted(FRICTIONS), default="power")
    parser.add_argument("--phi_obstacle", type=float, default=None)
    parser.add_argument("--obstacle_ratio", type=float, default=0.3, help="obstacle: h on the cylinder / h")
    parser.add_argument("--inner_ratio", type=float, default=None, help="annulus: h on the inner wall / h")
    parser.add_argument("--grading", type=float, default=None, help="annulus: width of the grading (m)")
    parser.add_argument("--nys", type=int, nargs="+", default=[8, 16, 32, 64], help="channel: cells across")
    parser.add_argument("--d_g", type=float, default=1.0, help="channel: grain diameter (m)")
    parser.add_argument("--dt_per_h", type=float, default=0.4, help="channel: Δt = this × h (0: --dt)")
    parser.add_argument("--ref_cells", type=int, nargs="+", default=[32, 64, 128], help="channel: 1-D cells")
    parser.add_argument("--quick", action="store_true", help="the tests' short ladders (a few seconds each)")
    parser.add_argument("--out", default=None, help="write the ladder's rows to this JSON file")
    args = parser.parse_args()
    if args.quick:  # the ladders of tests/test_wellposed_convergence.py
        args.hs, args.nys, args.ref_cells = [0.2, 0.2 / math.sqrt(2), 0.1], [8, 16, 32], [64]
        args.t_end = min(args.t_end, 0.5) if args.what == "annulus" else args.t_end
    ladders = {
        "obstacle": lambda h: run_obstacle(
            h,
            args.obstacle_ratio * h,
            args.dt,
            args.t_end,
            friction=FRICTIONS[args.friction],
            **({"phi": args.phi_obstacle} if args.phi_obstacle else {}),
        ),
        "annulus": lambda h: run_annulus(
            h,
            rods_material(args.phi, args.eta, delta=args.delta, friction=FRICTIONS[args.friction]),
            args.tau,
            args.dt,
            args.t_end,
            inner_ratio=args.inner_ratio,
            grading=args.grading,
        ),
    }
    if args.what == "channel":
        material = channel_material(args.d_g, args.delta)
        ladders["channel"] = lambda ny: run_channel_rest(
            int(ny), material, args.dt_per_h * 2.0 / ny if args.dt_per_h > 0 else args.dt
        )
        args.hs = args.nys
    if args.what in ladders:
        rows = []
        for h in args.hs:
            rows.append(ladders[args.what](h))
            if MPI.COMM_WORLD.rank == 0:
                print(json.dumps(rows[-1], default=float), flush=True)
                if args.out:
                    with open(args.out, "w") as fh:
                        json.dump({"args": vars(args), "rows": rows}, fh, indent=1, default=float)
        if args.what == "channel" and MPI.COMM_WORLD.rank == 0:
            keys = [k for k in rows[0] if k.startswith(("T12/P", "A12"))]
            for k, o in observed_orders(rows, keys, ratio=2.0).items():
                print(k, "differences", [f"{d:.2e}" for d in o["differences"]], "order", o["order"])
            refs = [channel_reference(n, material) for n in args.ref_cells]
            for ref in refs:
                print(json.dumps({"reference_1d": ref}), flush=True)
            if args.out:
                with open(args.out, "w") as fh:
                    json.dump(
                        {"args": vars(args), "rows": rows, "reference_1d": refs}, fh, indent=1, default=float
                    )
    if args.what == "wellposed":
        for name, (law, r_g) in scene_laws().items():
            for p in (1.0, 40.0):
                Is, bad = well_posed_ranges(law, r_g, p)
                runs, start = [], None
                for k, b in enumerate([*bad, False]):
                    if b and start is None:
                        start = k
                    if not b and start is not None:
                        runs.append(f"{Is[start]:.2g}-{Is[k - 1]:.2g}")
                        start = None
                span = ", ".join(runs) or "none"
                print(f"{name} | p = {p:g} | ill-posed I: {span}", flush=True)
    if args.what == "one":
        res = run_annulus(
            args.h,
            rods_material(args.phi, args.eta, delta=args.delta, friction=FRICTIONS[args.friction]),
            args.tau,
            args.dt,
            args.t_end,
        )
        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(res, indent=1, default=float), flush=True)

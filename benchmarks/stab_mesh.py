"""Item 9: the FE shear channel under mesh refinement where the theory says ill-posed.

All runs are the scene of ``granular_fem.scenes.shear_channel`` (H = 2, V = ±1,
P_wall = 0.1, ρ = 1, μ = μ_s = 0.4, r_g = 0.5 with the thesis's Table 3.2,
δ = 1e-3, periodic length 0.25, Taylor-Hood P2/P1, DG1 fabric, BDF2, Δt = 0.05),
except the rate-dependent comparison, which builds the same scene with a
power-law μ(I) passed in as its Material (``channel_flow`` below).

A. "rate" weight from rest on ny = 8, 16, 32: what the solver detects and when.
B. "rate" weight from the linear start (the homogeneous state hides the
   ill-posedness until round-off grows): roughness history vs h.
C. "unit" weight from rest: wall-stress history and shear-band width vs h.
D. "unit" weight from the linear start: growth of round-off vs nx and ny (the
   mesh-independent "5.5 per unit strain" of docs/validation.md), a seeded
   isotropic constant-μ run, and a smooth layered mode compared with channel1d.
"""

from __future__ import annotations

import math
import time

import numpy as np

try:
    from stab_common import growth_rate, plt, quiet, save_figure
except ImportError:
    from .stab_common import growth_rate, plt, quiet, save_figure


class _Stop(Exception):
    """Raised by a callback to end a run early (not a solver failure)."""


def _imports():
    from granular_fem.fem.transient import IllPosedError, TimeStepping, TransientError
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    return IllPosedError, TimeStepping, TransientError, ShearChannel, build_shear_channel


def channel_flow(law, shape, ny: int, nx: int, stepping, start: str = "rest"):
    """The shear-channel scene (scenes.shear_channel) with any law, on ny x nx cells."""
    from granular_fem.material import Material
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(ny=ny, nx=nx, start=start)
    return build_shear_channel(cfg, stepping, material=Material.of_shape(law, shape))


def _profile(flow):
    """v1 along the line x = 0 (P2 dofs), sorted by y."""
    v = flow.velocity()
    X = v.function_space.tabulate_dof_coordinates()
    u = v.x.array.reshape(-1, 2)
    line = np.isclose(X[:, 0], X[:, 0].min())
    order = np.argsort(X[line, 1])
    return X[line, 1][order], u[line, 0][order]


def band_width(y, v1, threshold: float = 0.1) -> float:
    """Thickness of the sheared region: total length of the intervals with |dv1/dy| ≥ threshold max."""
    g = np.abs(np.diff(v1) / np.diff(y))
    return float(np.sum(np.diff(y)[g >= threshold * g.max()]))


def _pressure_margin(flow) -> float:
    """min over DG nodes of 1 - μ S22 (≤ 0: no pressure gives -T22 = P_wall), S = τ/(p μ)."""
    import dataclasses

    from granular_fem.friction import ConstantFriction
    from granular_fem.stress import deviatoric_stress

    law = flow.law
    unit = dataclasses.replace(law, friction=ConstantFriction(1.0))
    L = flow.fabric.velocity_gradient()
    A = flow.fabric.values()
    S22 = deviatoric_stress(unit, L, A, np.ones(L.shape[0]))[:, 1, 1]
    return float(np.min(1.0 - law.friction.mu_s * S22))


def run_case(flow, t_end: float, stop=None, profile: bool = False, P_wall: float = 0.1) -> dict:
    """Run, recording the wall stress, roughness, ill-posed fraction, halvings and max |v2| per step."""
    from granular_fem.fem.transient import TransientError

    rows = []

    def cb(f, info):
        u = f.w.x.array
        tr = f.boundary_traction("top")
        v = f.velocity().x.array.reshape(-1, 2)
        rows.append(
            (
                f.t,
                tr[0],
                tr[1],
                info.roughness,
                info.ill_posed_fraction,
                info.halvings,
                info.newton_iterations,
                float(np.abs(v[:, 1]).max()),
                float(np.all(np.isfinite(u))),
            )
        )
        if stop is not None and stop(f, info):
            raise _Stop

    t0 = time.perf_counter()
    status, error = "completed", None
    ctx = quiet()
    try:
        flow.run(t_end, callback=cb)
    except _Stop:
        status = "stopped by the benchmark (growth measured)"
    except TransientError as exc:
        status = type(exc).__name__
        error = str(exc)
    finally:
        ctx.__exit__(None, None, None)
    r = np.array(rows) if rows else np.zeros((0, 9))
    out = {
        "status": status,
        "error": error,
        "t_stop": float(flow.t),
        "steps": len(rows),
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "t": r[:, 0],
        "wall_T12_over_P": np.abs(r[:, 1]) / P_wall,
        "wall_T22": r[:, 2],
        "roughness": r[:, 3],
        "ill_posed_fraction": r[:, 4],
        "halvings": r[:, 5].astype(int),
        "newton": r[:, 6].astype(int),
        "max_abs_v2": r[:, 7],
        "solution_finite_after_stop": bool(np.all(np.isfinite(flow.w.x.array))),
        "every_recorded_state_finite": bool(np.all(r[:, 8] == 1.0)) if len(r) else True,
    }
    if flow.has_fabric:
        out["fabric_finite"] = bool(np.all(np.isfinite(flow.fabric.values())))
    if profile:
        y, v1 = _profile(flow)
        out["profile_y"], out["profile_v1"] = y, v1
        out["band_width"] = band_width(y, v1)
    return out


def part_a(quick: bool) -> dict:
    """The "rate" weight from rest: stop mode (step 1) and warn mode (until the solver gives up)."""
    IllPosedError, TimeStepping, TransientError, ShearChannel, build = _imports()
    out = {}
    for ny in (8, 16) if quick else (8, 16, 32):
        cfg = ShearChannel(r_g=0.5, ny=ny, nx=1, start="rest", nu_weight="rate")
        flow = build(cfg, TimeStepping(dt=0.05, t_end=3.0))
        stop = run_case(flow, 3.0)
        flow = build(cfg, TimeStepping(dt=0.05, t_end=3.0, on_ill_posed="warn"))
        margins = []

        def watch(f, info, margins=margins):
            margins.append(_pressure_margin(f))
            return False

        warn = run_case(flow, 3.0, stop=watch)
        warn["pressure_margin_min_1_minus_mu_S22"] = margins
        out[str(ny)] = {"h": 2.0 / ny, "stop_mode": stop, "warn_mode": warn}
    return out


def part_b(quick: bool) -> dict:
    """The "rate" weight from the linear start, on_ill_posed="warn": roughness growth vs h."""
    _, TimeStepping, _, ShearChannel, build = _imports()
    out = {}
    for ny in (8,) if quick else (8, 16, 32):
        cfg = ShearChannel(r_g=0.5, ny=ny, nx=1, start="linear", nu_weight="rate")
        flow = build(cfg, TimeStepping(dt=0.05, t_end=3.0, on_ill_posed="warn"))
        r = run_case(flow, 1.0 if quick else 3.0)
        r["h"] = 2.0 / ny
        r["growth_rate_roughness_strain_0.3_0.8"] = growth_rate(r["t"], r["roughness"], (0.3, 0.8))
        r["growth_rate_roughness_clean"] = _fit_growth(r["t"], r["roughness"], 1e-11)
        reach = np.flatnonzero(np.asarray(r["roughness"]) > 1e-6)
        r["strain_R_above_1e-6"] = float(r["t"][reach[0]]) if reach.size else None
        out[str(ny)] = r
    return out


def part_c(quick: bool) -> dict:
    """The "unit" weight from rest: wall stress and band width vs h, with constant and rate-dependent μ."""
    _, TimeStepping, _, ShearChannel, build = _imports()
    from granular_fem.friction import PowerLawFriction
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw, phi_from_thesis

    strain = 0.5 if quick else 3.0
    out = {}
    meshes = (8, 16) if quick else (8, 16, 32)
    for label in ("r_g=0.5 constant mu", "r_g=0 constant mu", "r_g=0.5 power-law mu(I)"):
        if quick and label != "r_g=0.5 constant mu":
            continue
        rows = {}
        for ny in meshes:
            stepping = TimeStepping(dt=0.05, t_end=strain)
            if label.startswith("r_g=0.5 constant"):
                flow = build(ShearChannel(r_g=0.5, ny=ny, nx=1, start="rest"), stepping)
            elif label.startswith("r_g=0 "):
                flow = build(ShearChannel(r_g=0.0, ny=ny, nx=1, start="rest"), stepping)
            else:  # the power law of tests/test_channel1d.py (d_g = 0.1): rate-dependent, τ_γ̇ > 0
                law = StressLaw.thesis_2d(
                    PowerLawFriction(0.4, 1.0, 1.0), phi_from_thesis(4.01), -0.26, d_g=0.1, delta=1e-3
                )
                flow = channel_flow(law, GrainShape(0.5), ny, 1, stepping, "rest")
            r = run_case(flow, strain, profile=True)
            r["h"] = 2.0 / ny
            rows[str(ny)] = r
        out[label] = rows
    return out


def _growth_stop(limit: float):
    return lambda f, info: info.roughness > limit


def part_d(quick: bool) -> dict:
    """The "unit" weight from the linear start: round-off growth vs nx, ny; seeded spheres; a layered mode."""
    _, TimeStepping, _, ShearChannel, build = _imports()
    out = {"vs_nx": {}, "vs_ny": {}}
    t_end = 1.0 if quick else 5.0
    grid_nx = ((8, 1), (8, 2)) if quick else ((16, 1), (16, 2), (16, 4), (32, 4), (16, 8))
    for ny, nx in grid_nx:
        flow = build(ShearChannel(r_g=0.5, ny=ny, nx=nx, start="linear"), TimeStepping(dt=0.05, t_end=t_end))
        r = run_case(flow, t_end, stop=_growth_stop(1e-2))
        r["ny"], r["nx"] = ny, nx
        r["growth_rate_max_v2"] = _fit_growth(r["t"], r["max_abs_v2"])
        out["vs_nx"][f"{ny}x{nx}"] = r
    if not quick:
        # the scaling with ρ and P_wall tells the mechanism: ∝ P/ρ for a k² (viscous-like) short wave,
        # ∝ sqrt(P/ρ) for the layered softening mode
        out["vs_rho_P"] = {}
        for rho, P in ((4.0, 0.1), (1.0, 0.4)):
            cfg = ShearChannel(r_g=0.5, ny=16, nx=2, start="linear", density=rho, P_wall=P)
            flow = build(cfg, TimeStepping(dt=0.05, t_end=t_end))
            r = run_case(flow, t_end, stop=_growth_stop(1e-2), P_wall=P)
            r["growth_rate_max_v2"] = _fit_growth(r["t"], r["max_abs_v2"])
            out["vs_rho_P"][f"rho{rho:g}_P{P:g}"] = r
        for ny in (8, 16, 32):
            flow = build(
                ShearChannel(r_g=0.5, ny=ny, nx=2, start="linear"), TimeStepping(dt=0.05, t_end=t_end)
            )
            r = run_case(flow, t_end, stop=_growth_stop(1e-2))
            r["growth_rate_max_v2"] = _fit_growth(r["t"], r["max_abs_v2"])
            out["vs_ny"][f"{ny}x2"] = r
        # isotropic constant μ (no fabric): the homogeneous state is exact to round-off, so seed it
        for nx in (2, 4):
            flow = build(
                ShearChannel(r_g=0.0, ny=16, nx=nx, start="linear"), TimeStepping(dt=0.05, t_end=3.0)
            )
            _seed(flow, 1e-8)
            r = run_case(flow, 3.0, stop=_growth_stop(1e-2))
            r["growth_rate_max_v2"] = _fit_growth(r["t"], r["max_abs_v2"])
            out[f"spheres_seeded_16x{nx}"] = r
    # a smooth layered mode: FE (nx = 1) against channel1d and the linearised equations
    m = 4
    ny = 8 if quick else 32
    layered_end = 0.5 if quick else 1.0
    flow = build(
        ShearChannel(r_g=0.5, ny=ny, nx=1, start="linear"), TimeStepping(dt=0.025, t_end=layered_end)
    )
    eps = 1e-6
    _, vmap = _velocity_map(flow)
    vmap = np.asarray(vmap)
    X = _velocity_map(flow)[0].tabulate_dof_coordinates()
    base = flow.w.x.array.copy()
    amps = []

    def layered(f, info):
        v = f.velocity()
        Xv = v.function_space.tabulate_dof_coordinates()
        u = v.x.array.reshape(-1, 2)[:, 0] - (1.0 - Xv[:, 1])
        s = np.sin(m * math.pi * Xv[:, 1] / 2.0)
        amps.append((f.t, float(u @ s / (s @ s)) / eps))
        return False

    flow.w.x.array[vmap[0::2]] = base[vmap[0::2]] + eps * np.sin(m * math.pi * X[:, 1] / 2.0)
    for dst in (flow.w_n, flow.w_nm1):
        dst.x.array[:] = flow.w.x.array
    r = run_case(flow, layered_end, stop=layered)
    a = np.array(amps)
    r["mode"], r["eps"], r["ny"] = m, eps, ny
    r["mode_strain"], r["mode_amp_v"] = a[:, 0], a[:, 1]
    out["layered_mode_fe"] = r
    return out


def _velocity_map(flow):
    from granular_fem import _compat as C

    return C.collapse(flow.W.sub(0))


def _seed(flow, amplitude: float) -> None:
    """Add deterministic pseudo-random noise of the given amplitude to the interior velocity dofs."""
    _, vmap = _velocity_map(flow)
    rng = np.random.default_rng(0)
    flow.w.x.array[vmap] += amplitude * rng.uniform(-1.0, 1.0, len(vmap))
    flow.w.x.scatter_forward()
    for dst in (flow.w_n, flow.w_nm1):
        dst.x.array[:] = flow.w.x.array


def _fit_growth(t, y, low: float = 1e-12, high: float = 1e-4):
    """Growth rate of y over the stretch where it lies between low and high (clean exponential growth)."""
    t, y = np.asarray(t), np.asarray(y)
    keep = (y > low) & (y < high)
    if keep.sum() < 3:
        return None
    return float(np.polyfit(t[keep], np.log(y[keep]), 1)[0])


def figures(res: dict, folder) -> None:
    """stab_rate_weight.png (A, B), stab_unit_rest.png (C), stab_unit_linear.png (D)."""
    pyplot = plt()
    fig, ax = pyplot.subplots(1, 3, figsize=(16, 4.6))
    for ny, r in res["A"].items():
        w = r["warn_mode"]
        ax[0].plot(w["t"], w["roughness"], "o-", ms=3, label=f"ny={ny}: {w['status']} at t={w['t_stop']:.3g}")
        ax[1].plot(w["t"], w["pressure_margin_min_1_minus_mu_S22"], "o-", ms=3, label=f"ny={ny}")
    ax[0].set(
        yscale="log",
        xscale="log",
        xlabel="t",
        ylabel="roughness R",
        title="'rate' weight from rest, on_ill_posed='warn'",
    )
    ax[1].set(
        xscale="log",
        xlabel="t",
        ylabel="min over nodes of 1 - μ S22",
        title="rest start: margin of the confined pressure (0: none exists)",
    )
    for ny, r in res["B"].items():
        ax[2].plot(r["t"], r["roughness"], label=f"ny={ny}: {r['status']} at t={r['t_stop']:.3g}")
    ax[2].axhline(1e-3, color="k", lw=0.5, ls=":")
    ax[2].set(
        yscale="log",
        xlabel="strain",
        ylabel="roughness R",
        title="'rate' weight, linear start (warn): grid-scale growth",
    )
    save_figure(fig, folder / "stab_rate_weight.png", ax)

    labels = list(res["C"])
    fig, ax = pyplot.subplots(2, len(labels), figsize=(5.5 * len(labels), 8), squeeze=False)
    for j, label in enumerate(labels):
        for ny, r in res["C"][label].items():
            ax[0, j].plot(r["t"], r["wall_T12_over_P"], label=f"ny={ny}")
            ax[1, j].plot(
                r["profile_v1"], r["profile_y"], ".-", ms=3, label=f"ny={ny}: band {r['band_width']:.3g}"
            )
        ax[0, j].set(xlabel="strain", ylabel="|wall T12| / P_wall", title=f"'unit' from rest, {label}")
        ax[1, j].set(
            xlabel="v1 at the last step", ylabel="y", title="velocity profile (band = |γ̇| ≥ 0.1 max)"
        )
    save_figure(fig, folder / "stab_unit_rest.png", ax.flat, grid="major")

    fig, ax = pyplot.subplots(1, 2, figsize=(12, 4.6))
    for key, r in {**res["D"]["vs_nx"], **res["D"]["vs_ny"]}.items():
        g = r["growth_rate_max_v2"]
        ax[0].plot(
            r["t"], np.maximum(r["max_abs_v2"], 1e-17), label=f"{key} (ny x nx): {g:.3g}/strain" if g else key
        )
    for key in ("spheres_seeded_16x2", "spheres_seeded_16x4"):
        if key in res["D"]:
            r = res["D"][key]
            ax[0].plot(r["t"], np.maximum(r["max_abs_v2"], 1e-17), "--", label=f"r_g=0 seeded, {key[-4:]}")
    ax[0].set(
        yscale="log",
        xlabel="strain",
        ylabel="max |v2|",
        title="'unit' linear start: growth of x-dependent modes",
    )
    lay = res["D"]["layered_mode_fe"]
    ax[1].plot(lay["mode_strain"], lay["mode_amp_v"], label=f"FE, m={lay['mode']}")
    if "channel1d_mode" in res["D"]:
        c = res["D"]["channel1d_mode"]
        ax[1].plot(c["strain"], c["amp_v"], "--", label="channel1d")
        ax[1].plot(c["strain"], c["linear_amp_v"], ":", label="linearised 1-D equations")
    ax[1].set(
        xlabel="strain", ylabel="velocity mode amplitude / ε", title="layered mode sin(mπy/H), linear start"
    )
    save_figure(fig, folder / "stab_unit_linear.png", ax)


def run(quick: bool) -> dict:
    """Items 9 A-D (the charts are drawn by ``figures`` once the channel1d comparison is added)."""
    return {"A": part_a(quick), "B": part_b(quick), "C": part_c(quick), "D": part_d(quick)}

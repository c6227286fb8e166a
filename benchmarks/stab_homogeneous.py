"""Item 9, second part: is the growth of the homogeneous "unit" channel physical or ill-posed?

The homogeneous state: the 1-D channel (walls ±V, height H, confined at
T22 = -P_wall, constant μ = 0.4, thesis 2-D law with the "unit" weight, r_g = 0.5)
sheared from the linear profile, so that v = γ̇ y (γ̇ = -1) and A(t) follows the
0-D path. Its layered perturbations (δv(y, t) e1, δA(y, t)) obey the linearised
1-D equations (T22 uniform, so p follows A and γ̇ pointwise):

    ρ ∂t δv = ∂y δτ12,   δτ12 = t·δA + κ ∂y δv,   ∂t δA = J δA + b ∂y δv,

with t = ∂τ12/∂A at fixed T22 and γ̇ (the pressure feedback ∂τ12/∂p ∂p/∂A included),
κ = ∂τ12/∂γ̇ at fixed T22 and A, J = ∂RHS/∂A and b = ∂RHS/∂γ̇ of Nadler's equation
(δA = (δA11, δA12), δA22 = -δA11). A mode δv = v̂ sin(ky) e^{σt} (k = mπ/H fits the
no-slip walls) gives the 3x3 eigenproblem

    σ ĝ = -(k²/ρ)(t·Â + κ ĝ),   σ Â = J Â + b ĝ        (ĝ = k v̂),

solved here for σ(k) with coefficients frozen along the 0-D path ("analytic").
Its asymptotics: with H = t·b = dτ12/dγ (the fabric-softening modulus),
σ² ≈ -k² H/ρ, so where the path softens (H < 0) σ ≈ k sqrt(-H/ρ) grows without
bound in k (Hadamard ill-posed; κ ~ δ² caps it only at k ~ sqrt(ρ|H|)/κ), and
where it hardens (H > 0) the roots are waves σ ≈ ±ik sqrt(H/ρ) + t J b/(2H) whose
real part is bounded in k.

The measurement: the independent 1-D method-of-lines code
(``granular_fem.channel1d``, its semi-discrete right-hand side driven here with a
smooth mode added to the linear start), growth of the mode's amplitude against
strain, for several k, ρ and P_wall.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from granular_fem import channel1d as c1
from granular_fem.fabric import advance_fabric, fabric_rhs, isotropic_fabric

try:
    from stab_common import FIGURES, growth_rate, plt, save_figure
except ImportError:
    from .stab_common import FIGURES, growth_rate, plt, save_figure

H_CH, V_WALL, GAMMA_DOT = 2.0, 1.0, -1.0  # the FE scene's channel: H = 2, V = ±1, so ∂v1/∂y = -1
_FD = 1e-6
EPS = 1e-7  # mode amplitude: small enough to stay linear (|δγ̇| < 1e-2 at the largest k)


def channel_law(weight: str = "unit", r_g: float = 0.5):
    """The thesis channel's law (Table 3.2 at r_g = 0.5, constant μ = 0.4, δ = 1e-3, as the FE scene)."""
    return c1.thesis_channel_law(r_g, weight, delta=1e-3)


def base_path(shape, strain_end: float, ds: float = 0.025):
    """0-D fabric path A(γ) of simple shear at ∂v1/∂y = -1 (exact exponential steps)."""
    strain = np.arange(0.0, strain_end + 0.5 * ds, ds)
    L = np.zeros((2, 2))
    L[0, 1] = GAMMA_DOT
    A = isotropic_fabric(2)
    out = [A]
    for _ in strain[1:]:
        A = advance_fabric(A, L, ds / abs(GAMMA_DOT), shape.lam, shape.psi, method="exp")
        out.append(A)
    return strain, np.array(out)


def coefficients(law, shape, A, p_wall: float, gd: float = GAMMA_DOT) -> dict:
    """t, κ, J, b, H of the linearised 1-D equations at one state (central differences)."""

    def tau12(g, a):
        L = np.zeros((1, 2, 2))
        L[0, 0, 1] = g
        AA = np.array([[[a[0], a[1]], [a[1], 1.0 - a[0]]]])
        return float(c1.channel_stress(law, L, AA, p_wall)[1][0])

    def rhs(g, a):
        L = np.zeros((2, 2))
        L[0, 1] = g
        R = fabric_rhs(np.array([[a[0], a[1]], [a[1], 1.0 - a[0]]]), L, shape.lam, shape.psi)
        return np.array([R[0, 0], R[0, 1]])

    a = np.array([A[0, 0], A[0, 1]])
    e = np.eye(2) * _FD
    t = np.array([(tau12(gd, a + e[i]) - tau12(gd, a - e[i])) / (2 * _FD) for i in range(2)])
    h = _FD * abs(gd)
    kappa = (tau12(gd + h, a) - tau12(gd - h, a)) / (2 * h)
    J = np.column_stack([(rhs(gd, a + e[i]) - rhs(gd, a - e[i])) / (2 * _FD) for i in range(2)])
    b = (rhs(gd + h, a) - rhs(gd - h, a)) / (2 * h)
    return {"t": t, "kappa": kappa, "J": J, "b": b, "H": float(t @ b), "tau12": tau12(gd, a)}


def sigma(k: float, c: dict, rho: float) -> complex:
    """The eigenvalue of largest real part of the frozen-coefficient 3x3 problem at wavenumber k."""
    M = np.zeros((3, 3))
    M[0, 0] = -k * k * c["kappa"] / rho
    M[0, 1:] = -k * k * c["t"] / rho
    M[1:, 0] = c["b"]
    M[1:, 1:] = c["J"]
    ev = np.linalg.eigvals(M)
    return complex(ev[np.argmax(ev.real)])


def _windows(strain: np.ndarray, H: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [i, j) of constant sign of H along the path."""
    sign = H < 0
    out, i = [], 0
    for j in range(1, sign.size + 1):
        if j == sign.size or sign[j] != sign[i]:
            out.append((i, j))
            i = j
    return out


def analytic_part(quick: bool) -> dict:
    """σ(k, strain) along the 0-D path to strain 10, for (ρ, P_wall) = (1, 0.1), (4, 0.1), (1, 0.4).

    The path alternates between softening (H < 0) and hardening (H > 0) stretches,
    because the fabric reaches its steady state through a damped oscillation
    (the eigenvalues of J are complex); each stretch is summarised by the largest
    Re σ at k = 10, 100, 1000, 10000.
    """
    law, shape = channel_law("unit")
    strain, path = base_path(shape, 10.0, 0.1 if quick else 0.025)
    ks = np.geomspace(0.5, 1e4, 12 if quick else 41)
    cases = {"rho1_P0.1": (1.0, 0.1), "rho4_P0.1": (4.0, 0.1), "rho1_P0.4": (1.0, 0.4)}
    probe_k = (10.0, 100.0, 1000.0, 10000.0)
    out = {"strain": strain, "k": ks, "cases": {}}
    for name, (rho, P) in cases.items():
        co = [coefficients(law, shape, A, P) for A in path]
        H = np.array([c["H"] for c in co])
        sig = np.array([[sigma(k, c, rho) for k in ks] for c in co])
        probes = np.array([[sigma(k, c, rho).real for k in probe_k] for c in co])
        stretches = []
        for i, j in _windows(strain, H):
            stretches.append(
                {
                    "kind": "softening" if H[i] < 0 else "hardening",
                    "strain": [float(strain[i]), float(strain[j - 1])],
                    "H_extreme": float(H[i:j].min() if H[i] < 0 else H[i:j].max()),
                    "max_real_sigma_at_k": {
                        f"{k:g}": float(probes[i:j, n].max()) for n, k in enumerate(probe_k)
                    },
                }
            )
        first = _windows(strain, H)[0]
        ratio = sig.real[first[0] : first[1], -1] / ks[-1]
        slope = np.sqrt(np.maximum(-H[first[0] : first[1]], 0.0) / rho)
        eigJ = np.linalg.eigvals(co[-1]["J"])
        out["cases"][name] = {
            "rho": rho,
            "P_wall": P,
            "H": H,
            "kappa": np.array([c["kappa"] for c in co]),
            "sigma_real": sig.real,
            "sigma_imag": sig.imag,
            "stretches": stretches,
            "softening_window_strain": stretches[0]["strain"],
            "sigma_over_k_at_kmax_in_first_window_max": float(ratio.max()) if H[0] < 0 else None,
            "sqrt_minus_H_over_rho_max": float(slope.max()) if H[0] < 0 else None,
            "fabric_jacobian_eigenvalues_at_end": [[float(z.real), float(z.imag)] for z in eigJ],
        }
    return out


def _channel(law, shape, N: int, rho: float, P: float, **settings) -> c1.ChannelConfig:
    """channel1d's configuration of the FE scene's channel (H, ±V) on N cells, solved to rtol 1e-9."""
    return c1.ChannelConfig(
        law,
        shape.fabric_model(),
        n_cells=N,
        height=H_CH,
        v_bottom=V_WALL,
        v_top=-V_WALL,
        p_wall=P,
        rho=rho,
        rtol=1e-9,
        atol=1e-15,
        **settings,
    )


def _mode_run(law, shape, m: int, N: int, rho: float, P: float, strain_end: float, eps: float) -> dict:
    """channel1d's semi-discrete equations from the linear start plus eps sin(mπy/H); mode amplitude."""
    cfg = _channel(law, shape, N, rho, P, t_end=strain_end)
    model = c1._Semidiscrete(cfg)  # the other engineer's right-hand side (private API, used as is)
    y = np.linspace(0.0, H_CH, N + 1)
    yc = 0.5 * (y[1:] + y[:-1])
    v_lin = V_WALL - 2 * V_WALL * y / H_CH
    vi = v_lin[1:-1] + eps * np.sin(m * np.pi * y[1:-1] / H_CH)
    y0 = model.pack(vi, np.full(N, 0.5), np.zeros(N))
    t_eval = np.linspace(0.0, strain_end, int(round(strain_end / 0.025)) + 1)
    sol = solve_ivp(
        model,
        (0.0, strain_end),
        y0,
        method="LSODA",
        t_eval=t_eval,
        rtol=1e-9,
        atol=1e-15,
        lband=model.BAND,
        uband=model.BAND,
    )
    if sol.status != 0:
        return {"status": f"integrator failed: {sol.message}"}
    Y = sol.y.T
    dv = Y[:, 2::3] - v_lin[1:-1]
    s_m = np.sin(m * np.pi * y[1:-1] / H_CH)
    c_m = np.cos(m * np.pi * yc / H_CH)
    a_v = 2.0 / N * dv @ s_m
    dA12 = Y[:, 1::3] - Y[:, 1::3].mean(axis=1, keepdims=True)
    a_A = 2.0 / N * dA12 @ c_m
    other = np.abs(dv - a_v[:, None] * s_m).max(axis=1)  # everything but the mode: grown round-off
    assert np.all(np.isfinite(Y))
    return {
        "status": "completed",
        "strain": sol.t,
        "amp_v": np.abs(a_v) / eps,
        "amp_A12": np.abs(a_A) / eps,
        "other_modes": other / eps,
    }


def linear_response(law, shape, k: float, rho: float, P: float, strain_end: float, ds: float = 0.025) -> dict:
    """The linearised 1-D equations for one mode, coefficients along the 0-D path (interpolated).

    Starts from δv = sin(ky) (amplitude 1), δA = 0: (ĝ, Â11, Â12)(0) = (k, 0, 0).
    """
    strain, path = base_path(shape, strain_end, ds)
    co = [coefficients(law, shape, A, P) for A in path]
    Ms = []
    for c in co:
        M = np.zeros((3, 3))
        M[0, 0] = -k * k * c["kappa"] / rho
        M[0, 1:] = -k * k * c["t"] / rho
        M[1:, 0] = c["b"]
        M[1:, 1:] = c["J"]
        Ms.append(M)
    Ms = np.array(Ms)

    def f(s, x):
        i = min(int(s / ds), len(Ms) - 2)
        w = s / ds - i
        return ((1 - w) * Ms[i] + w * Ms[i + 1]) @ x

    sol = solve_ivp(
        f, (0.0, strain[-1]), [k, 0.0, 0.0], t_eval=strain, rtol=1e-10, atol=1e-14, method="DOP853"
    )
    sig = np.array([sigma(k, c, rho).real for c in co])
    return {
        "strain": sol.t,
        "amp_v": np.abs(sol.y[0]) / k,
        "amp_A12": np.abs(sol.y[2]),
        "max_real_sigma": sig,
    }


def channel1d_part(quick: bool, analytic: dict) -> dict:
    """Measured growth of smooth layered modes (channel1d) against the linearised equations."""
    law, shape = channel_law("unit")
    N = 64 if quick else 256
    modes = (2, 8) if quick else (1, 2, 4, 8, 16, 32, 64)
    strain_end = 1.0 if quick else 3.0
    cases = (
        {"rho1_P0.1": (1.0, 0.1)}
        if quick
        else {"rho1_P0.1": (1.0, 0.1), "rho4_P0.1": (4.0, 0.1), "rho1_P0.4": (1.0, 0.4)}
    )
    fit = (0.3, 0.8)  # inside the softening window (strain 0 to 0.85), after the start-up transient
    out = {"n_cells": N, "modes": list(modes), "fit_window": fit, "cases": {}}
    for name, (rho, P) in cases.items():
        rows = {}
        # at P/ρ = 0.4 the grid-scale round-off of 256 cells grows at ~42/strain and swamps an ε = 1e-7 mode
        # by strain 0.8 (the ill-posedness itself, see grid_noise_part); 128 cells keep the mode clean
        n_case = N if P / rho <= 0.1 else N // 2
        h = H_CH / n_case
        for m in modes if name == "rho1_P0.1" else modes[1::2]:
            k = m * math.pi / H_CH
            k_eff = 2.0 / h * math.sin(0.5 * k * h)  # the staggered grid's wavenumber (exact for this mode)
            r = _mode_run(law, shape, m, n_case, rho, P, strain_end, EPS)
            if r["status"] != "completed":
                rows[str(m)] = r
                continue
            lin = linear_response(law, shape, k_eff, rho, P, strain_end)
            win = (lin["strain"] >= fit[0]) & (lin["strain"] <= fit[1])
            rows[str(m)] = {
                "k": k,
                "k_eff": k_eff,
                "strain": r["strain"],
                "amp_v": r["amp_v"],
                "amp_A12": r["amp_A12"],
                "linear_amp_v": np.interp(r["strain"], lin["strain"], lin["amp_v"]),
                "linear_amp_A12": np.interp(r["strain"], lin["strain"], lin["amp_A12"]),
                "growth_measured": growth_rate(r["strain"], r["amp_A12"], fit),
                "growth_linearised": growth_rate(lin["strain"], lin["amp_A12"], fit),
                "mean_max_real_sigma_in_window": float(np.mean(lin["max_real_sigma"][win])),
                # after strain 0.1 (the fabric mode starts from 0)
                "max_relative_difference_A12": float(
                    np.max(
                        np.abs(
                            r["amp_A12"][r["strain"] >= 0.1]
                            / np.interp(r["strain"][r["strain"] >= 0.1], lin["strain"], lin["amp_A12"])
                            - 1
                        )
                    )
                ),
                "max_amp_v": float(r["amp_v"].max()),
                "max_other_modes_over_eps": float(r["other_modes"].max()),
            }
        out["cases"][name] = {"rho": rho, "P_wall": P, "n_cells": n_case, "modes": rows}
    return out


def grid_noise_part(quick: bool) -> dict:
    """Round-off-sized noise (channel1d's own ``perturbation``) on N cells: growth vs N, P_wall, ρ."""
    law, shape = channel_law("unit")
    Ns = (32, 64) if quick else (32, 64, 128, 256)
    cases = (
        {"rho1_P0.1": (1.0, 0.1)}
        if quick
        else {"rho1_P0.1": (1.0, 0.1), "rho4_P0.1": (4.0, 0.1), "rho1_P0.4": (1.0, 0.4)}
    )
    fit = (0.2, 0.7)
    out = {"fit_window": fit, "amplitude": 1e-10, "cases": {}}
    for name, (rho, P) in cases.items():
        rows = {}
        for N in Ns:
            cfg = _channel(law, shape, N, rho, P, t_end=1.0, perturbation=1e-10, n_output=41)
            res = c1.run_channel(cfg)
            dev = np.abs(res.v - (V_WALL - 2 * V_WALL * res.y_nodes / H_CH)).max(axis=1)
            h = H_CH / N
            k_nyq = 2.0 / h  # largest wavenumber of the staggered grid, (2/h) sin(kh/2) at kh = π
            s_grid, path = base_path(shape, 1.0, 0.025)
            sr = np.array([sigma(k_nyq, coefficients(law, shape, A, P), rho).real for A in path])
            win = (s_grid >= fit[0]) & (s_grid <= fit[1])
            rows[str(N)] = {
                "h": h,
                "strain": res.strain,
                "max_deviation": dev,
                # fitted where the noise is still small (linear): below 1e-5
                "growth_measured": growth_rate(res.strain, np.where(dev < 1e-5, dev, np.nan), fit),
                "predicted_growth_at_grid_scale": float(np.mean(sr[win])),
                "k_grid": k_nyq,
                "finite": bool(np.all(np.isfinite(res.v))),
            }
        out["cases"][name] = {"rho": rho, "P_wall": P, "N": rows}
    return out


def short_wave_part(quick: bool) -> dict:
    """All short waves at fixed fabric along the channel's homogeneous path (2-D, oblique waves included).

    The growth rate of a wave of wave vector k in the worst direction is
    σ = -|k|² η_eff m/ρ (m = min_modulus < 0: ill-posed), the modulus of
    ``granular_fem.wellposed.short_wave_stability``.
    """
    from granular_fem.wellposed import short_wave_stability

    out = {}
    for label, (r_g, weight) in {
        "r_g=0.5 unit": (0.5, "unit"),
        "r_g=0.5 rate": (0.5, "rate"),
        "r_g=0 (spheres)": (0.0, "unit"),
    }.items():
        law, shape = channel_law(weight, r_g)
        strain, path = base_path(shape, 5.0, 0.5 if quick else 0.25)
        L = np.zeros((2, 2))
        L[0, 1] = GAMMA_DOT
        rows = []
        for A in path:
            AA = A if law.needs_fabric else None
            p = float(c1.wall_pressure(law, L[None], None if AA is None else AA[None], 0.1)[0])
            r = short_wave_stability(law, L, AA, p, n_directions=180 if quick else 360)
            rows.append(
                (
                    r.min_modulus,
                    math.degrees(math.atan2(r.worst_direction[1], r.worst_direction[0])),
                    r.effective_viscosity,
                    r.min_pressure_denominator,
                    float(r.well_posed),
                )
            )
        a = np.array(rows)
        out[label] = {
            "strain": strain,
            "min_modulus": a[:, 0],
            "worst_direction_deg": a[:, 1],
            "effective_viscosity": a[:, 2],
            "min_pressure_denominator": a[:, 3],
            "well_posed": a[:, 4].astype(bool),
            # σ/|k|² = -η_eff m/ρ (ρ = 1): the coefficient of the k² growth
            "growth_over_k2": -a[:, 2] * a[:, 0],
        }
    return out


def figure(an: dict, ch: dict, path, noise: dict | None = None) -> None:
    """σ(k) at three strains (analytic), and measured vs predicted mode growth (channel1d)."""
    pyplot = plt()
    fig, ax = pyplot.subplots(1, 4, figsize=(21, 4.8))
    base = an["cases"]["rho1_P0.1"]
    s = an["strain"]
    k = an["k"]
    for s0, col in (
        (0.25, "tab:red"),
        (0.6, "tab:orange"),
        (1.25, "tab:blue"),
        (2.0, "tab:green"),
        (7.0, "tab:purple"),
    ):
        i = int(np.argmin(np.abs(s - s0)))
        ax[0].plot(k, np.maximum(base["sigma_real"][i], 1e-4), "-", color=col, label=f"strain {s[i]:.2f}")
    ax[0].plot(k, np.sqrt(max(-base["H"][0], 0)) * k, "k:", lw=0.8, label="k sqrt(-H/ρ) at strain 0")
    ax[0].set(
        xscale="log",
        yscale="log",
        xlabel="wavenumber k (1/m)",
        ylabel="max Re σ (1/s), floored at 1e-4",
        title="frozen-coefficient growth rate of layered modes (ρ=1, P=0.1)",
    )
    ax[0].legend(fontsize=7)
    for case in list(an["cases"].values())[:1]:
        ax[1].plot(s, case["H"] / case["P_wall"], label="H/P_wall (the same for every ρ, P_wall)")
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_yscale("symlog", linthresh=1e-4)
    ax[1].set(
        xlabel="strain",
        ylabel="H / P_wall = (dτ12/dγ)/P_wall",
        title="fabric softening modulus along the path",
    )
    ax[1].legend(fontsize=7)
    rows = ch["cases"]["rho1_P0.1"]["modes"]
    for i, (m, r) in enumerate(rows.items()):
        if "strain" not in r:
            continue
        c = pyplot.cm.viridis(i / max(1, len(rows) - 1))
        ax[2].plot(r["strain"], r["amp_v"], color=c, label=f"m={m} (k={r['k']:.1f})")
        ax[2].plot(r["strain"], r["linear_amp_v"], ":", color=c)
    ax[2].set(
        yscale="log",
        xlabel="strain",
        ylabel="|velocity mode amplitude| / ε",
        title=f"channel1d ({ch['n_cells']} cells, solid) vs linearised 1-D equations (dotted)",
    )
    ax[2].legend(fontsize=7)
    if noise is not None:
        for name, case in noise["cases"].items():
            Ns = sorted(int(n) for n in case["N"])
            meas = [case["N"][str(n)]["growth_measured"] or np.nan for n in Ns]
            pred = [case["N"][str(n)]["predicted_growth_at_grid_scale"] for n in Ns]
            (line,) = ax[3].plot(Ns, meas, "o-", label=f"measured, {name}")
            ax[3].plot(Ns, pred, "x:", color=line.get_color(), label=f"linearised at k = 2/h, {name}")
        ax[3].set(
            xscale="log",
            yscale="log",
            xlabel="cells N",
            ylabel="growth rate per unit strain",
            title=f"round-off noise, strain {noise['fit_window'][0]}-{noise['fit_window'][1]}",
        )
        ax[3].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3, which="both")
    save_figure(fig, path)


def run(quick: bool, figures=FIGURES) -> dict:
    """Analytic dispersion and channel1d measurements; the chart stab_homogeneous_modes.png."""
    an = analytic_part(quick)
    ch = channel1d_part(quick, an)
    noise = grid_noise_part(quick)
    figures.mkdir(parents=True, exist_ok=True)
    figure(an, ch, figures / "stab_homogeneous_modes.png", noise)
    return {"analytic": an, "channel1d": ch, "grid_noise": noise, "short_waves": short_wave_part(quick)}

"""The generated parts of docs/stability.md (tables and verdicts; the prose around them is
docs/templates/stability.md.in, filled by :func:`results_io.fill`; see stab_doc.py)."""

from __future__ import annotations

import numpy as np

try:
    from results_io import fill
except ImportError:  # imported as benchmarks.stab_report
    from .results_io import fill


def _first_line(msg, n: int = 240) -> str:
    if not msg:
        return ""
    msg = str(msg).replace("|", "/").replace("\n", " ")
    return msg if len(msg) <= n else msg[: n - 1] + "…"


def body(res, summary, fig, f, table, ranges_text) -> str:  # noqa: C901 - a report, read top to bottom
    """Fill docs/templates/stability.md.in: the template holds the headings and the fixed
    paragraphs; each ``cut(name)`` below ends the generated lines of the field ``{name}``.
    """
    v = summary["verdicts"]
    s8, s9 = summary["item8"], summary["item9"]
    t = summary.get("timings", {})
    L = []
    add = L.append
    blocks: dict[str, str] = {}

    def span(interval) -> str:
        """A strain interval (a, b) as "a–b"."""
        return f"{f(interval[0])}–{f(interval[1])}"

    def cut(name: str) -> None:
        """The lines added since the last cut become the template field ``name``."""
        blocks[name] = "\n".join(L)
        L.clear()

    blocks["wall_time"] = f(summary.get("wall_time_s"))
    blocks["load_average"] = ", ".join(f(x, 2) for x in summary.get("load_average_start_end", []))
    blocks["parts"] = ", ".join(f"{k} {f(x['wall_time_s'])} s" for k, x in t.items())
    for key, text in v.items():
        add(f"- **{key}**: {text}")
    cut("verdicts")

    # ------------------------------------------------------------------ 8
    m = res["maps"]
    add(f"![C(I)]({fig}/stab_barker.png)\n")
    rows = []
    for e in m["barker"]["laws"].values():
        rows.append([e["label"], ranges_text(e["well_posed_intervals"])])
    add(table(["law", "well-posed (C ≤ 0) for I in"], rows))
    lo, hi = s8["glass_window"]
    add(
        f"\nC(I) = 4ν̂² - 4ν̂ + μ²(1 - ν̂/2)², ν̂ = Iμ'(I)/μ (Barker & Gray 2017 eq. 3.9; "
        "`granular_fem.wellposed.barker_coefficient`). **Verdict:** the glass-bead window is "
        f"{lo:.4f} < I < {hi:.3f}, Barker et al.'s 0.0194 < I < 0.852 "
        f"({'reproduced' if s8['glass_matches'] else 'NOT reproduced'}). The OpenFOAM-muI values without "
        f"regularisation are ill-posed below I = {f(s8['tutorial_intervals'][0][0])} and above "
        f"{f(s8['tutorial_intervals'][0][1])}; the Barker–Gray law is well-posed from I → 0 up to "
        f"{f(s8['barker_gray_intervals'][-1][1])} (its μ_∞ I term makes it ill-posed beyond), with "
        f"I_1^N = {f(s8['I_1N'], 4)}.\n"
    )
    cut("item8_1")  # the fixed text that follows is in the template
    for name in m["maps"]["maps"]:
        fname = name.split("/")[0]
        if name.endswith("/unit"):
            add(f"![map {fname}]({fig}/stab_map_{fname}.png)\n")
    rows = []
    for key, p in s8["per"].items():
        rows.append(
            [
                key,
                f(100 * p["fraction_well_posed_all"], 3) + " %",
                f(100 * p["short_wave_ill_posed_fraction_r_g_gt_0"], 3) + " %",
                f(p["largest_r_g_with_a_short_wave_well_posed_I"]),
                f(100 * p["plane_T22_ill_posed_fraction"], 3) + " %",
                f(100 * p["plane_p_ill_posed_fraction"], 3)
                + " %"
                + (
                    f" (r_g = 0.5: I in {ranges_text(p['plane_p_ill_posed_I_at_r_g_0.5'])})"
                    if p["plane_p_ill_posed_I_at_r_g_0.5"]
                    else ""
                ),
                ranges_text([p["softening_growth_bound_range_at_r_g_0.5"]])
                if p.get("softening_growth_bound_range_at_r_g_0.5")
                else "n/a",
                ranges_text([p["short_wave_min_modulus_range_at_r_g_0.5"]]),
            ]
        )
    add(
        table(
            [
                "μ(I) / ν weight",
                "well-posed, all criteria (whole map)",
                "short waves ill-posed (r_g > 0)",
                "largest r_g with a short-wave well-posed I",
                "plane shear at fixed -T22 ill-posed (r_g > 0)",
                "plane shear at fixed p ill-posed (r_g > 0)",
                "softening growth bound at r_g = 0.5 (1/s)",
                "short-wave min modulus at r_g = 0.5",
            ],
            rows,
        )
    )
    cut("item8_2")  # the fixed text that follows is in the template
    keys = list(s8["per"])
    r_list = list(next(iter(s8["per"].values()))["ranges"])
    rows = [
        [r] + [ranges_text(s8["per"][k]["ranges"][r]["well_posed_all_criteria"]) for k in keys]
        for r in r_list
    ]
    add(table(["r_g"] + keys, rows))
    add(
        f"\n**Verdict:** {v['8_anisotropic']} The short-wave test at r_g = 0 reproduces Barker's windows "
        "(the "
        "first row), so the red is the law's, not the test's. With the thesis's own constant μ = 0.4 (the "
        "channel) "
        "the law is ill-posed everywhere, as isotropic constant μ is (C = μ² > 0): see 9d.\n"
    )

    # ------------------------------------------------------------------ 9
    cut("item8_end")
    me = res["mesh"]
    add(f"![rate weight]({fig}/stab_rate_weight.png)\n")
    rows = []
    for ny, r in me["A"].items():
        s, w = r["stop_mode"], r["warn_mode"]
        marg = w.get("pressure_margin_min_1_minus_mu_S22") or []
        rows.append(
            [
                ny,
                f(r["h"]),
                f"{s['status']} at t = {f(s['t_stop'])}",
                f"{w['status']} at t = {f(w['t_stop'])} after {w['steps']} accepted steps, "
                f"{int(np.sum(w['halvings']))} halvings",
                ", ".join(f(x) for x in w["roughness"]),
                ", ".join(f(x) for x in marg),
                "yes" if (w["solution_finite_after_stop"] and s["solution_finite_after_stop"]) else "NO",
            ]
        )
    add(
        table(
            [
                "ny",
                "h",
                "on_ill_posed='stop'",
                "on_ill_posed='warn'",
                "roughness per accepted step (warn)",
                "min 1 - μS22 per step (warn)",
                "state finite after the stop",
            ],
            rows,
        )
    )
    w = next(iter(me["A"].values()))
    add(
        f"\nMessages (ny = {next(iter(me['A']))}): stop: “{_first_line(w['stop_mode']['error'])}”; warn: "
        f"“{_first_line(w['warn_mode']['error'], 420)}”\n"
    )
    warn_errors = [r["warn_mode"]["error"] or "" for r in me["A"].values()]
    by_growth = sum("grid-scale growth" in e for e in warn_errors)
    named_confinement = sum("confin" in e for e in warn_errors)
    detector = (
        f"In warn mode the roughness test (growth against its running minimum) stopped {by_growth} of "
        f"{len(warn_errors)} runs; "
        if by_growth
        else "None of the warn-mode runs was stopped by the roughness test: R is O(1) from the first "
        "step (the wall velocity jump) and grows only slowly (table), far from 100 times its running "
        "minimum when Newton fails; "
    )
    cause = (
        f"the failure message names the lost confinement in {named_confinement} of {len(warn_errors)} "
        "warn-mode runs (the proximate cause: min 1 - μS22 < 0 above)."
        if named_confinement
        else "the message's 'likely cause' (dτ/dγ̇ < 0) is true but the proximate cause is the lost "
        "confined pressure (min 1 - μS22 < 0 above), which the message does not name."
    )
    add(
        f"\n**Verdict:** {v['9_rate']} {detector}the stop comes from the pointwise criterion in stop mode; "
        + cause
        + "\n"
    )
    cut("item9_1")  # the fixed text that follows is in the template
    rows = []
    for ny, r in me["B"].items():
        rows.append(
            [
                ny,
                f(r["h"]),
                r["status"],
                f(r["t_stop"]),
                f(r.get("growth_rate_roughness_clean")),
                f(r.get("strain_R_above_1e-6")),
                f(summary["series"]["B_max_roughness"][ny]),
                _first_line(r["error"], 160),
            ]
        )
    add(
        table(
            [
                "ny",
                "h",
                "status",
                "stopped at strain",
                "growth of R while 1e-11 < R < 1e-4 (1/strain)",
                "strain where R > 1e-6",
                "max R",
                "message",
            ],
            rows,
        )
    )
    stops = [
        f"ny = {n}: "
        + (
            f"stopped at strain {f(b['t_stop'])}"
            if b["status"] != "completed"
            else f"completed to {f(b['t_stop'])}"
        )
        for n, b in me["B"].items()
    ]
    rates = [b.get("growth_rate_roughness_clean") for b in me["B"].values()]
    rates = [x for x in rates if isinstance(x, (int, float))]
    monotone = len(rates) > 1 and (
        all(a <= b for a, b in zip(rates, rates[1:], strict=False))
        or all(a >= b for a, b in zip(rates, rates[1:], strict=False))
    )
    add(
        "\nRound-off grows at the grid scale (R measures exactly that) and the detector stops the run once "
        "R > 1e-3 and 100 times its smallest value so far: "
        + "; ".join(stops)
        + " (a run that completes has grown too slowly to reach 1e-3, see max R). "
        + (
            "The growth rate is monotone in h."
            if monotone
            else "The growth is not monotone in h: the rate instability at fixed -T22 is confined to part "
            "of the fabric path (strain ≈ 0.3-2.2, `granular_fem.channel1d`'s docstring) and competes with "
            "the 'unit' mechanisms of 9d."
        )
        + "\n"
    )
    cut("item9_2")  # the fixed text that follows is in the template
    add(f"![unit from rest]({fig}/stab_unit_rest.png)\n")
    rows = []
    for label, rr in me["C"].items():
        for ny, r in rr.items():
            rows.append(
                [
                    label,
                    ny,
                    f(r["h"]),
                    r["status"],
                    f(summary["series"]["C_final_wall_T12_over_P"][label][ny], 4),
                    f(r["band_width"]),
                    f(r["band_width"] / r["h"]),
                ]
            )
    add(
        table(
            ["case", "ny", "h", "status", "final |T12|/P_wall", "band width (|γ̇| ≥ 0.1 max)", "band / h"],
            rows,
        )
    )
    add(
        f"\n**Verdict:** {v['9_unit_rest']} With constant μ the law is rate-independent, so from rest the "
        "wall "
        "velocity jump stays in the wall cells (spheres: exactly one cell per wall at every h, and the wall "
        "stress is the yield value μ_s P_wall). With r_g = 0.5 the band covers a few cells, more cells on "
        "finer "
        "meshes but a thinner layer: the fabric softening (strain 0-0.85) concentrates the shear into the "
        "freshly yielding cells and the hardening after it hands the shear on to the next cells, so the band "
        "width is set by the grid, not by a material length; the wall stress follows the wall cells' "
        "fabric and "
        "is only as converged as the table says. The rate-dependent μ(I) shears the whole channel and "
        "converges.\n"
    )
    cut("item9_3")  # the fixed text that follows is in the template
    add(f"![homogeneous modes]({fig}/stab_homogeneous_modes.png)\n")
    an = res["homogeneous"]["analytic"]["cases"]
    cut("item9_4")  # the fixed text that follows is in the template
    rows = []
    for name, c in an.items():
        for st in c["stretches"]:
            if st["strain"][1] - st["strain"][0] <= 0:
                continue
            mk = st["max_real_sigma_at_k"]
            rows.append(
                [name, st["kind"], span(st["strain"]), f(st["H_extreme"])]
                + [f(mk[k]) for k in ("10", "100", "1000", "10000")]
            )
    add(
        table(
            [
                "ρ, P_wall",
                "stretch",
                "strain",
                "extreme H (Pa)",
                "max Re σ, k=10",
                "k=100",
                "k=1000",
                "k=10⁴",
            ],
            rows,
        )
    )
    rows = []
    for name in an:
        for x in summary["interior_stretches"][name]:
            rows.append([name, x["kind"], span(x["strain"])] + [f(v_) for v_ in x["max_real_sigma"]])
    cut("item9_5")  # the fixed text that follows is in the template
    add(table(["ρ, P_wall", "stretch", "strain", "max Re σ, k≈10", "k≈100", "k≈1000", "k≈10⁴"], rows))
    c0 = an["rho1_P0.1"]
    eig = c0["fabric_jacobian_eigenvalues_at_end"][0]
    add(
        f"\nIn the first softening stretch σ/k at k = 10⁴ is "
        f"{f(c0['sigma_over_k_at_kmax_in_first_window_max'])} "
        f"against sqrt(-H/ρ) = {f(c0['sqrt_minus_H_over_rho_max'])}; it scales as sqrt(P_wall/ρ) (ρ = 4: "
        f"{f(an['rho4_P0.1']['sigma_over_k_at_kmax_in_first_window_max'])}, P_wall = 0.4: "
        f"{f(an['rho1_P0.4']['sigma_over_k_at_kmax_in_first_window_max'])}). The fabric reaches its steady "
        "state "
        f"through a damped oscillation (eigenvalues of J at steady state {f(eig[0])} ± {f(abs(eig[1]))}i), "
        "so τ12 "
        "softens again after its overshoot; in the hardening stretches the roots are waves whose growth rate "
        "levels off in k (bounded, independent of ρ and P_wall), in the softening ones it grows ∝ k.\n"
    )
    ch = res["homogeneous"]["channel1d"]
    cells = ", ".join(f"{k}: {c.get('n_cells', ch['n_cells'])}" for k, c in ch["cases"].items())
    add(
        f"**channel1d** ({cells} cells; its semi-discrete right-hand side, LSODA, rtol 1e-9) from "
        "the "
        "linear start plus ε sin(mπy/H), ε = 1e-7, against the linearised equations (same k on the "
        "staggered grid):\n"
    )
    rows = []
    mode_keys = (
        "k",
        "growth_measured",
        "growth_linearised",
        "mean_max_real_sigma_in_window",
        "max_relative_difference_A12",
    )
    for name, case in ch["cases"].items():
        for mm, r in case["modes"].items():
            if "k" not in r:
                rows.append([name, mm, r.get("status"), "", "", "", ""])
                continue
            rows.append([name, mm] + [f(r[k]) for k in mode_keys])
    add(
        table(
            [
                "ρ, P_wall",
                "m",
                "k",
                f"growth of δA12, strain {ch['fit_window'][0]}-{ch['fit_window'][1]} (channel1d)",
                "same, linearised equations",
                "mean max Re σ (frozen)",
                "max rel. diff. channel1d vs linearised",
            ],
            rows,
        )
    )
    nz = res["homogeneous"]["grid_noise"]
    add(
        f"\nRound-off-sized noise (channel1d's `perturbation` = {f(nz['amplitude'])}), growth of max|v - "
        "v_linear| "
        f"over strain {nz['fit_window'][0]}-{nz['fit_window'][1]} where still below 1e-5, against the "
        "linearised "
        "growth rate at the grid's largest wavenumber k = 2/h:\n"
    )
    rows = []
    for name, case in nz["cases"].items():
        for N, r in case["N"].items():
            rows.append(
                [
                    name,
                    N,
                    f(r["h"]),
                    f(r["growth_measured"]),
                    f(r["predicted_growth_at_grid_scale"]),
                    "yes" if r["finite"] else "NO",
                ]
            )
    add(table(["ρ, P_wall", "N", "h", "measured (1/strain)", "linearised at k = 2/h", "finite"], rows))
    sw = res["homogeneous"]["short_waves"]
    cut("item9_6")  # the fixed text that follows is in the template
    rows = []
    for label, e in sw.items():
        st_ = np.asarray(e["strain"])
        for s0 in (0.0, 1.0, 2.5, 5.0):
            i = int(np.argmin(np.abs(st_ - s0)))
            rows.append(
                [
                    label,
                    f(st_[i]),
                    f(e["min_modulus"][i]),
                    f(e["worst_direction_deg"][i]),
                    f(e["growth_over_k2"][i]),
                    f(e["min_pressure_denominator"][i]),
                ]
            )
    add(
        table(
            [
                "law",
                "strain",
                "min modulus m",
                "worst k direction (deg from e1)",
                "σ/|k|² (ρ = 1)",
                "min 1 - k·τ_p·k",
            ],
            rows,
        )
    )
    D = me["D"]
    cut("item9_7")  # the fixed text that follows is in the template
    rows = []
    max_r = summary["series"]["D_max_roughness"]
    for key, r in {**D["vs_nx"], **D["vs_ny"]}.items():
        rows.append([key, f(r["growth_rate_max_v2"]), r["status"], f(r["t_stop"]), f(max_r[key])])
    for key, r in D.get("vs_rho_P", {}).items():
        label = f"16x2, {key.replace('_', ', ')}"
        rows.append([label, f(r["growth_rate_max_v2"]), r["status"], f(r["t_stop"]), f(max_r[key])])
    for key in (k for k in D if k.startswith("spheres")):
        r = D[key]
        rows.append(
            [
                f"r_g = 0, seeded 1e-8, {key.split('_')[-1]}",
                f(r["growth_rate_max_v2"]),
                r["status"],
                f(r["t_stop"]),
                f(max_r[key]),
            ]
        )
    add(
        table(
            ["mesh ny x nx", "growth of max|v2| (1/strain)", "status", "strain reached", "max roughness"],
            rows,
        )
    )
    g1 = D["vs_nx"].get("16x1", {}).get("growth_rate_max_v2")
    add(
        "\ndocs/validation.md's 5.65, 5.58, 4.47 per unit strain on 8, 16, 32 cells (refining ny) are of "
        "the size "
        f"of the nx = 1 rate here ({f(g1)}); refining ny leaves the rate unchanged, refining nx raises it, "
        "and it "
        "grows for spheres too once seeded (constant μ is ill-posed to oblique waves, Barker's C = μ² > 0), "
        "only more slowly (their short-wave modulus is about 7 times smaller, table above).\n"
    )
    add(f"\n![unit linear start]({fig}/stab_unit_linear.png)\n")
    if "D_layered_amp_end" in s9:
        lay = D["layered_mode_fe"]
        fe_end, c1_end, s_end = s9["D_layered_amp_end"]
        add(
            f"A smooth layered mode m = {lay['mode']} (ε = {f(lay['eps'])}) added to the FE linear start "
            "(nx = 1, "
            f"ny = {lay.get('ny')}) follows channel1d and the linearised "
            "equations while the mode is clean (amplitudes within "
            f"{f(100 * s9['D_layered_amp_rel_diff_to_strain_0.5'])} % up to strain 0.5, where the mode has "
            f"changed by {f(100 * s9['D_layered_change_at_0.5'][0])} % in the FE and "
            f"{f(100 * s9['D_layered_change_at_0.5'][1])} % in channel1d), then departs (amplitude "
            f"{f(fe_end, 4)} against {f(c1_end, 4)} at strain "
            f"{f(s_end)}): the interpolation error of the smooth mode seeds the FE's grid-scale modes, "
            "which grow "
            f"faster (roughness up to {f(s9['D_layered_max_roughness'])}); channel1d's sine is an exact "
            "discrete "
            "eigenvector and is not contaminated.\n"
        )
    add(
        f"**Verdict:** {v['9_homogeneous']} The instability of the linear start described in "
        "docs/validation.md is therefore not a physical (bounded-rate) instability of the model: its rate "
        "is set by the mesh (that page says so and refers here).\n"
    )

    # ------------------------------------------------------------------ 10
    cut("item9_end")
    mt = res["methods"]
    add(f"![methods]({fig}/stab_methods.png)\n")
    a = mt["a"]
    cut("item10_1")  # the fixed text that follows is in the template
    rows = []
    for name, s in a["starts"].items():
        rows.append(
            [
                name,
                f(s["largest_accepted_step"]),
                f(s["ratio_to_a_priori_bound"]),
                f(s["refused_step"]),
                ", ".join(f(x) for x in s["plain_euler_eigenvalues"]),
                f(s["plain_euler_trace_minus_1"]),
                _first_line(s["FabricStepError"], 300) or "accepted",
            ]
        )
    add(
        table(
            [
                "start",
                "largest accepted strain step",
                "/ a-priori bound",
                "step tried (1.5x)",
                "plain Euler: eigenvalues of A",
                "tr A - 1",
                "library: FabricStepError",
            ],
            rows,
        )
    )
    add(
        f"\nA-priori PSD-safe step (`psd_safe_timestep`, simple shear, r_g = 0.5): {f(a['psd_safe_step'])}.\n"
    )
    rows = []
    for fct, tr in a["plain_euler_trajectories"].items():
        rows.append(
            [
                fct,
                f(tr["step"]),
                f(np.min(tr["min_eigenvalue"])),
                f(tr["A11"][-1]),
                f(tr["library_refused_at_strain"]),
            ]
        )
    add(
        table(
            [
                "h / largest accepted",
                "h",
                "plain Euler: min eigenvalue over strain 6",
                "A11 at the end",
                "library refuses at strain",
            ],
            rows,
        )
    )
    add(
        f"\n(exact steady A11 = {f(a['exact_steady_A11'], 4)}). In the FE channel (linear start, "
        "`fabric_method='euler'`):\n"
    )
    rows = []
    for dt, r in a["fe_channel"].items():
        rows.append(
            [
                dt,
                f(r["dt_over_largest_accepted_step"]),
                r["status"],
                int(np.sum(r["halvings"])),
                f(min(r["accepted_dt"])),
                f(r["final_A11"], 4),
                f(r["min_eigenvalue_final"]),
                "yes" if r["finite"] else "NO",
                _first_line(r["error"], 160),
            ]
        )
    add(
        table(
            [
                "Δt",
                "/ largest accepted",
                "status",
                "halvings",
                "smallest accepted Δt",
                "final A11",
                "min eigenvalue",
                "finite",
                "message",
            ],
            rows,
        )
    )
    add(f"\n**Verdict:** {v['10_euler']}\n")
    b = mt["b"]
    cut("item10_2")  # the fixed text that follows is in the template
    d = b["direct"]
    cont = b["continuation"]
    add(f"Bagnold flow (`tests/test_steady_bagnold.py`'s set-up, ny = {b['ny']}) from rest at δ = 1e-8.\n")
    add(
        table(
            ["solve", "result"],
            [
                [
                    "Newton alone (`problem.solver.solve()`)",
                    f"{d['status']}: “{_first_line(d.get('error'))}”; "
                    f"solution left at the last iterate: {not d.get('solution_unchanged', True)}, finite: "
                    f"{d.get('solution_finite')}",
                ],
                [
                    "`SteadyFlow.solve()` (δ continuation)",
                    f"δ path {' → '.join(f(x) for x in cont['delta_path'])}, Newton "
                    f"iterations {cont['newton_iterations']}, u(top) = {f(cont['u_top'], 5)} vs "
                    f"{f(cont['u_top_exact'], 5)} "
                    f"(error {f(100 * cont['relative_error_u_top'])} %)",
                ],
                [
                    "continuation starting at 1e-7",
                    f"{b['short_continuation']['status']}: "
                    f"“{_first_line(b['short_continuation'].get('error'), 400)}”",
                ],
            ],
        )
    )
    add(f"\n**Verdict:** {v['10_newton']}\n")
    c = mt["c"]
    cut("item10_3")  # the fixed text that follows is in the template
    add(
        f"ny = {c['ny']}, t_end = {f(c['t_end'])}; reference BDF2 at Δt = "
        f"{f(next(iter(c['cases'].values()))['reference'].get('dt', 0.025))}. 'power_law': μ = 0.4 + I "
        "(d_g = 0.1: well-posed in plane shear, the band spreads); 'constant': the thesis's μ = 0.4. Errors "
        "against the reference interpolated to the run's times (the wall stress after t = 0.4: the impulsive "
        "start makes it ∝ t^-1/2 at first); overshoot = max of the run above the reference's max; "
        "oscillations = "
        "sign changes of the increments (reference: "
        + ", ".join(
            f"{k} {e['reference'].get('oscillations_v1_at_y_0.25')} (v1), "
            f"{e['reference'].get('oscillations_wall_T12_over_P')} (T12)"
            for k, e in c["cases"].items()
        )
        + ").\n"
    )
    rows = []
    for case, e in c["cases"].items():
        for key, r in e["runs"].items():
            scheme, dt = key.split("/")
            rows.append(
                [
                    case,
                    scheme,
                    dt,
                    r["status"],
                    r["total_halvings"],
                    f(r.get("max_error_after_t0.4_wall_T12_over_P")),
                    f(r.get("error_at_end_v1_at_y_0.25")),
                    f(r.get("overshoot_v1_at_y_0.25")),
                    r.get("oscillations_v1_at_y_0.25"),
                    f(r.get("overshoot_wall_T12_over_P")),
                    r.get("oscillations_wall_T12_over_P"),
                    f(np.max(r["newton"]) if len(r["newton"]) else None),
                ]
            )
    add(
        table(
            [
                "case",
                "scheme",
                "Δt",
                "status",
                "halvings",
                "max err |T12|/P (t ≥ 0.4)",
                "err v1(0.25) at end",
                "overshoot v1",
                "osc. v1",
                "overshoot T12",
                "osc. T12",
                "max Newton its",
            ],
            rows,
        )
    )
    extra = []
    ov_ratio = "n/a"
    if "constant" in c["cases"]:
        runs = c["cases"]["constant"]["runs"]
        o1 = max(r.get("overshoot_v1_at_y_0.25", 0.0) for k, r in runs.items() if k.startswith("bdf1"))
        o2 = max(r.get("overshoot_v1_at_y_0.25", 0.0) for k, r in runs.items() if k.startswith("bdf2"))
        ov_ratio = f"{o2 / o1:.1f} times" if o1 > 0 else "more"
    for case, e in c["cases"].items():
        dts = sorted({float(k.split("/")[1]) for k in e["runs"]})
        for sch in ("bdf1", "bdf2"):
            errs = [e["runs"][f"{sch}/{dt:g}"].get("error_at_end_v1_at_y_0.25") for dt in dts[:3]]
            if len(dts) >= 3 and all(x and x > 0 for x in errs):
                order = np.polyfit(np.log(dts[:3]), np.log(errs), 1)[0]
                extra.append(
                    f"{case} {sch.upper()}: observed order {order:.2f} (Δt = {f(dts[0])}–{f(dts[2])})"
                )
    add(
        f"\n**Verdict:** {v['10_bdf'].rstrip('.')}. Accuracy of the velocity probe: "
        + "; ".join(extra)
        + ". BDF2 does not "
        "oscillate where BDF1 does not (the sign-change counts equal the reference's), but it damps less: "
        "with "
        f"constant μ at the largest steps its probe overshoots the reference {ov_ratio} as much as BDF1's. "
        "For "
        "Δt ≥ 0.4 the first output (one BDF1 step from rest) carries most of the wall-stress error. Halvings "
        "come only from Newton failures in the degenerate constant-μ case; every run recovers and "
        "completes.\n"
    )
    cut("item10_4")  # the fixed text that follows is in the template
    add(
        f"{v['10_nan']} Every FE run above records `every_recorded_state_finite` and "
        "`solution_finite_after_stop` in `results/raw/stability_mesh.json`.\n"
    )

    cut("item10_end")
    return fill("stability.md.in", **blocks)

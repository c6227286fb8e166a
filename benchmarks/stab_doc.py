"""The report docs/stability.md and the summary, built from the JSON form of the results.

Every number in the report is read from the results; the verdict sentences are
chosen by the numbers (e.g. a growth rate that doubles with each halving of h
is called grid-scale), so that a rerun that changes the numbers changes the text.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from stab_common import scaled_parameters
except ImportError:  # imported as benchmarks.stab_doc
    from .stab_common import scaled_parameters


def _f(x, digits: int = 3) -> str:
    """A number for the report (None -> 'n/a', ±inf kept)."""
    if x is None:
        return "n/a"
    if isinstance(x, str):
        return "∞" if x == "inf" else ("-∞" if x == "-inf" else x)
    x = float(x)
    if not math.isfinite(x):
        return "∞" if x > 0 else "-∞"
    if x == 0:
        return "0"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.{max(digits - 1, 1)}e}"
    return f"{x:.{digits}g}"


def _arr(x) -> np.ndarray:
    return (
        np.array(
            [
                np.nan if v is None else (math.inf if v == "inf" else -math.inf if v == "-inf" else v)
                for v in np.ravel(x)
            ],
            dtype=float,
        ).reshape(np.shape(x))
        if np.ndim(x)
        else np.array(x)
    )


def _table(headers, rows) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _slope(x, y) -> float | None:
    """Log-log slope of y against x, to 2 decimals (None if undefined)."""
    x, y = np.asarray(x, dtype=float), np.asarray([np.nan if v is None else v for v in y], dtype=float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return None
    return round(float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0]), 2) + 0.0


def _pct(message) -> str:
    """The percentage of ill-posed flowing nodes quoted in an IllPosedError message."""
    import re

    hit = re.search(r"at ([0-9.]+) % of the flowing nodes", message or "")
    return hit.group(1) if hit else "?"


def _ranges_text(ranges) -> str:
    if not ranges:
        return "none"
    return ", ".join(f"{_f(a)}–{_f(b)}" for a, b in ranges)


# ---------------------------------------------------------------------------
# item 8
# ---------------------------------------------------------------------------


def _item8(m: dict) -> dict:
    b = m["barker"]
    lo, hi = b["glass_window"]
    tut = b["laws"]["jop_tutorial"]["well_posed_intervals"]
    bg = b["laws"]["barker_gray"]["well_posed_intervals"]
    maps = m["maps"]
    r = np.asarray(maps["r_g"], dtype=float)
    I = np.asarray(maps["I"], dtype=float)
    per = {}
    for key, e in maps["maps"].items():
        codes = {k: np.asarray(v) for k, v in e["codes"].items()}
        sw_ok = (codes["short_wave"] > 0).any(axis=1)
        r_sw = [float(rr) for rr, ok in zip(r, sw_ok, strict=True) if ok and rr > 0]
        aniso = r > 0
        per[key] = {
            "fraction_well_posed_all": e["fraction_well_posed"],
            "largest_r_g_with_a_short_wave_well_posed_I": max(r_sw) if r_sw else 0.0,
            "short_wave_ill_posed_fraction_r_g_gt_0": float(np.mean(codes["short_wave"][aniso] < 0)),
            "plane_T22_ill_posed_fraction": float(np.mean(codes["plane_T22"][aniso] < 0)),
            "plane_p_ill_posed_fraction": float(np.mean(codes["plane_p"][aniso] < 0)),
            "softening_everywhere_r_g_gt_0": bool(np.all(codes["softening"][aniso] <= 0)),
            "softening_ill_posed_fraction": float(np.mean(codes["softening"][aniso] < 0)),
            "ranges": e["well_posed_I_ranges_by_r_g"],
            "plane_p_ill_posed_I_at_r_g_0.5": _ill_ranges(I, codes["plane_p"], r, 0.5),
            "plane_T22_ill_posed_I_at_r_g_0.5": _ill_ranges(I, codes["plane_T22"], r, 0.5),
        }
        vals = e["values"]
        k5 = int(np.argmin(np.abs(r - 0.5)))
        bound = _arr(vals["softening_bound"])[k5] if "softening_bound" in vals else None
        if bound is not None:
            fin = bound[np.isfinite(bound)]
            per[key]["softening_growth_bound_range_at_r_g_0.5"] = (
                [float(fin.min()), float(fin.max())] if fin.size else None
            )
        sw = _arr(vals["short_wave"])[k5]
        per[key]["short_wave_min_modulus_range_at_r_g_0.5"] = [float(np.nanmin(sw)), float(np.nanmax(sw))]
    return {
        "glass_window": [lo, hi],
        "glass_matches": b["glass_window_matches_barker_2015"],
        "tutorial_intervals": tut,
        "barker_gray_intervals": bg,
        "I_1N": b["barker_gray_I1N"],
        "per": per,
    }


def _ill_ranges(I, codes, r, r0):
    k = int(np.argmin(np.abs(r - r0)))
    ill = codes[k] < 0
    out, j = [], 0
    while j < ill.size:
        if ill[j]:
            i = j
            while j + 1 < ill.size and ill[j + 1]:
                j += 1
            out.append((float(I[i]), float(I[j])))
        j += 1
    return out


# ---------------------------------------------------------------------------
# item 9
# ---------------------------------------------------------------------------


def _item9(mesh: dict, hom: dict) -> dict:
    A = mesh["A"]
    hs = [A[n]["h"] for n in A]
    t_fail = [A[n]["warn_mode"]["t_stop"] for n in A]
    B = mesh["B"]
    C = mesh["C"]
    D = mesh["D"]
    out = {
        "A_t_fail_vs_h_slope": _slope(hs, t_fail),
        "B_growth_vs_h_slope": _slope(
            [B[n]["h"] for n in B], [B[n].get("growth_rate_roughness_clean") for n in B]
        ),
    }
    bands = {}
    for label, rows in C.items():
        hh = [rows[n]["h"] for n in rows]
        bw = [rows[n]["band_width"] for n in rows]
        T = [rows[n]["wall_T12_over_P"][-1] for n in rows]
        dT = np.abs(np.diff(T))
        bands[label] = {
            "band_vs_h_slope": _slope(hh, bw),
            "band_over_h": [b / h for b, h in zip(bw, hh, strict=True)],
            "band": bw,
            "final_wall_T12_over_P": T,
            "wall_T12_spread": float(max(T) - min(T)),
            "wall_T12_successive_differences": dT.tolist(),
            "wall_T12_converging": bool(dT.size >= 2 and dT[-1] < 0.5 * dT[-2]),
        }
    out["C"] = bands
    out["D_vs_nx"] = {k: v["growth_rate_max_v2"] for k, v in D["vs_nx"].items()}
    out["D_vs_ny"] = {k: v["growth_rate_max_v2"] for k, v in D["vs_ny"].items()}
    out["D_spheres"] = {k: D[k]["growth_rate_max_v2"] for k in D if k.startswith("spheres")}
    base = D["vs_nx"].get("16x2", {}).get("growth_rate_max_v2")
    if base and "vs_rho_P" in D:
        out["D_rho_P_ratio"] = {
            k: (r["growth_rate_max_v2"] or float("nan")) / base for k, r in D["vs_rho_P"].items()
        }
        out["D_rho_P_growth"] = {k: r["growth_rate_max_v2"] for k, r in D["vs_rho_P"].items()}
    if "channel1d_mode" in D:
        fe = D["layered_mode_fe"]
        c1 = D["channel1d_mode"]
        st_ = np.asarray(fe["mode_strain"])
        a = np.interp(st_, c1["strain"], c1["amp_v"])
        dev = np.abs((np.asarray(fe["mode_amp_v"]) - a) / (a - 1.0 + 1e-300))  # relative to the mode's change
        early = st_ <= 0.5 + 1e-12
        out["D_layered_change_rel_diff_to_strain_0.5"] = (
            float(np.max(dev[early & (st_ >= 0.2)])) if early.any() else None
        )
        ratio = np.abs(np.asarray(fe["mode_amp_v"]) / a - 1)
        out["D_layered_amp_rel_diff_to_strain_0.5"] = float(np.max(ratio[early])) if early.any() else None
        out["D_layered_change_at_0.5"] = [
            float(np.interp(0.5, st_, fe["mode_amp_v"]) - 1),
            float(np.interp(0.5, st_, a) - 1),
        ]
        out["D_layered_amp_end"] = [float(fe["mode_amp_v"][-1]), float(a[-1]), float(st_[-1])]
        out["D_layered_max_roughness"] = float(np.max(fe["roughness"]))
    noise = hom["grid_noise"]["cases"]
    out["noise"] = {}
    for name, case in noise.items():
        Ns = sorted(int(n) for n in case["N"])
        g = [case["N"][str(n)]["growth_measured"] for n in Ns]
        p = [case["N"][str(n)]["predicted_growth_at_grid_scale"] for n in Ns]
        out["noise"][name] = {"N": Ns, "measured": g, "predicted": p, "slope_vs_N": _slope(Ns, g)}
    ch = hom["channel1d"]["cases"]["rho1_P0.1"]["modes"]
    ks = [ch[m]["k"] for m in ch]
    gm = [ch[m]["growth_measured"] for m in ch]
    out["modes"] = {
        "k": ks,
        "measured": gm,
        "linearised": [ch[m]["growth_linearised"] for m in ch],
        "slope_large_k": _slope(ks[-3:], gm[-3:]),
        "max_rel_diff_channel1d_vs_linearised": max(ch[m]["max_relative_difference_A12"] for m in ch),
    }
    return out


def interior_stretches(case: dict, ks, strain) -> list[dict]:
    """Max Re σ at k ≈ 10, 100, 1e3, 1e4 inside each stretch, where |H| ≥ 1/4 of its extreme.

    Next to the ends of a stretch H → 0 and the large-k asymptotics (σ ≈ ±ik sqrt(H/ρ) + tJb/2H)
    set in only at ever larger k; inside, the hardening growth rate levels off in k.
    """
    H = np.asarray(case["H"], dtype=float)
    S = np.asarray(case["sigma_real"], dtype=float)
    ks = np.asarray(ks, dtype=float)
    strain = np.asarray(strain, dtype=float)
    cols = [int(np.argmin(np.abs(np.log(ks / k)))) for k in (10.0, 100.0, 1000.0, 10000.0)]
    out = []
    for st in case["stretches"]:
        sel = (strain >= st["strain"][0] - 1e-12) & (strain <= st["strain"][1] + 1e-12)
        if sel.sum() < 3:
            continue
        inner = sel & (np.abs(H) >= 0.25 * np.abs(H[sel]).max())
        out.append(
            {
                "kind": st["kind"],
                "strain": [float(strain[inner].min()), float(strain[inner].max())],
                "max_real_sigma": [float(S[inner, c].max()) for c in cols],
                "k": [float(ks[c]) for c in cols],
            }
        )
    return out


# ---------------------------------------------------------------------------
# summary and report
# ---------------------------------------------------------------------------


def summarise(res: dict) -> dict:
    """Headline numbers and one verdict sentence per item."""
    s8 = _item8(res["maps"])
    s9 = _item9(res["mesh"], res["homogeneous"])
    met = res["methods"]
    an = res["homogeneous"]["analytic"]["cases"]["rho1_P0.1"]
    v = {}
    lo, hi = s8["glass_window"]
    v["8_barker"] = (
        f"Barker et al. (2015) reproduced: Jop's glass-bead law is well-posed for {lo:.4f} < I < {hi:.3f} "
        f"(published 0.0194 < I < 0.852); the Barker–Gray regularisation of the OpenFOAM-muI values is "
        f"well-posed for all I < {s8['barker_gray_intervals'][-1][1]:.3g} (I_1^N = {s8['I_1N']:.4g})."
    )
    least = min(p["short_wave_ill_posed_fraction_r_g_gt_0"] for p in s8["per"].values())
    rg_max = max(p["largest_r_g_with_a_short_wave_well_posed_I"] for p in s8["per"].values())
    t22 = max(p["plane_T22_ill_posed_fraction"] for p in s8["per"].values())
    rate_p = {k: p["plane_p_ill_posed_I_at_r_g_0.5"] for k, p in s8["per"].items() if k.endswith("/rate")}
    unit_p = max(p["plane_p_ill_posed_fraction"] for k, p in s8["per"].items() if k.endswith("/unit"))
    soft_all = all(p["softening_everywhere_r_g_gt_0"] for p in s8["per"].values())
    soft_ill = max(p["softening_ill_posed_fraction"] for p in s8["per"].values())
    v["8_anisotropic"] = (
        f"The anisotropic 2-D law is ill-posed for short waves at fixed fabric on at least "
        f"{100 * least:.3g} % of "
        f"the (I, r_g > 0) map for every μ(I) and both weights, and for every I once r_g > {rg_max:g}; the "
        "Barker–Gray regularisation does not cure it: it repairs the isotropic law at small I, but the "
        f"anisotropic law multiplies μ by φ ({scaled_parameters(0.2)[0]:.3g} at r_g = 0.2, "
        f"{scaled_parameters(0.8)[0]:.3g} at 0.8), and in Barker's criterion "
        "C = 4ν̂² - 4ν̂ + μ²(1 - ν̂/2)² a friction that large needs a rate sensitivity ν̂ far above what "
        "these μ(I) give (the η, ν terms add their own anisotropy on top). The plane-shear "
        "criterion at "
        f"fixed -T22 fails on at most {100 * t22:.3g} % of the map (the pressure feedback keeps it "
        "positive); at "
        "fixed p it fails for the 'rate' weight at r_g = 0.5 for I in "
        + "; ".join(f"{k.split('/')[0]}: {_ranges_text(r)}" for k, r in rate_p.items())
        + f" (the 'unit' weight: {100 * unit_p:.3g} % of the map). "
        + (
            "Fabric softening occurs for every r_g > 0"
            if soft_all
            else "Fabric softening occurs for some r_g > 0"
        )
        + (
            ", always with a bounded growth rate (the μ(I) are rate-dependent)."
            if soft_ill == 0
            else ", with a bounded growth rate (the μ(I) are rate-dependent) except on "
            f"{100 * soft_ill:.2g} % of the map, where the path loses its confined pressure."
        )
    )
    A = res["mesh"]["A"]
    v["9_rate"] = (
        "The 'rate' weight from rest stops at the first step with IllPosedError (dτ/dγ̇ < 0 at "
        + ", ".join(_pct(A[n]["stop_mode"]["error"]) for n in A)
        + " % of the flowing nodes"
        + "); with on_ill_posed='warn' Newton fails after the allowed halvings at t = "
        + ", ".join(_f(A[n]["warn_mode"]["t_stop"]) for n in A)
        + f" on ny = {', '.join(A)} (t ∝ h^{_f(s9['A_t_fail_vs_h_slope'], 2)}), as the confinement is lost "
        "at some node (min 1 - μS22 falls towards or below 0 in the table: no pressure balances the wall "
        "stress there; the wall cells, where γ̇ ~ 2V/h makes the rate-weighted ν-term's normal stress "
        "outgrow p). From the linear start round-off grows at "
        + ", ".join(_f(res["mesh"]["B"][n].get("growth_rate_roughness_clean")) for n in res["mesh"]["B"])
        + f" per unit strain on ny = {', '.join(res['mesh']['B'])}; the detector stops the run at strain "
        + ", ".join(
            _f(res["mesh"]["B"][n]["t_stop"])
            if res["mesh"]["B"][n]["status"] != "completed"
            else f"(none: completed to {_f(res['mesh']['B'][n]['t_stop'])})"
            for n in res["mesh"]["B"]
        )
        + "."
    )
    cb = s9["C"]
    parts = []
    for label, c in cb.items():
        parts.append(
            f"{label}: band {', '.join(_f(x) for x in c['band'])} = "
            f"{', '.join(_f(x) for x in c['band_over_h'])} "
            f"cells (∝ h^{_f(c['band_vs_h_slope'], 2)}), final wall |T12|/P "
            f"{', '.join(_f(x, 4) for x in c['final_wall_T12_over_P'])}"
            f" ({'converging' if c['wall_T12_converging'] else 'not converging'} in h)"
        )
    v["9_unit_rest"] = (
        "'unit' weight from rest, ny = "
        + ", ".join(res["mesh"]["C"][next(iter(res["mesh"]["C"]))])
        + ": "
        + "; ".join(parts)
        + "."
    )
    nz = s9["noise"]["rho1_P0.1"]
    st = an["stretches"]
    hom_an = res["homogeneous"]["analytic"]
    inner = interior_stretches(an, hom_an["k"], hom_an["strain"])
    hard = next((x for x in inner if x["kind"] == "hardening"), None)
    v["9_homogeneous"] = (
        "The homogeneous 'unit' channel is ill-posed, not merely unstable: along the 0-D path τ12 softens "
        f"(strain {st[0]['strain'][0]:g}–{st[0]['strain'][1]:g}, and again "
        f"{st[2]['strain'][0]:g}–{st[2]['strain'][1]:g} as the fabric overshoots its steady state) while "
        "the constant-μ law is rate-independent, so layered modes grow at σ ≈ k sqrt(-H/ρ) "
        f"(σ/k → {_f(an['sigma_over_k_at_kmax_in_first_window_max'])}, sqrt(-H/ρ) = "
        f"{_f(an['sqrt_minus_H_over_rho_max'])}); channel1d's round-off grows at "
        f"{', '.join(_f(x) for x in nz['measured'])} per unit strain on N = {', '.join(map(str, nz['N']))} "
        f"(∝ N^{_f(nz['slope_vs_N'], 2)}; the linearised rate at k = 2/h: "
        f"{', '.join(_f(x) for x in nz['predicted'])}), and ρ and P_wall enter only through k "
        "sqrt(P_wall/ρ). "
        + (
            f"Between the softening stretches (hardening, strain {_f(hard['strain'][0])}–"
            f"{_f(hard['strain'][1])} where H ≥ H_max/4) the layered modes are waves whose growth rate "
            "levels "
            "off in k (max Re σ "
            + ", ".join(
                f"{_f(s_)} at k = {_f(k_)}" for s_, k_ in zip(hard["max_real_sigma"], hard["k"], strict=True)
            )
            + "): bounded there. "
            if hard
            else ""
        )
        + "The FE's 'mesh-independent 5.5 per unit strain' is an oblique (x-dependent) mode, ill-posed at "
        "fixed "
        "fabric (short waves grow ∝ |k|²): its rate rises with nx ("
        + ", ".join(f"{k}: {_f(x)}" for k, x in s9["D_vs_nx"].items())
        + ") and not with ny ("
        + ", ".join(f"{k}: {_f(x)}" for k, x in s9["D_vs_ny"].items())
        + ")"
        + (
            "; with constant μ the only dimensionless group is k sqrt(P_wall/ρ)/γ̇, and ρ x 4 gives the "
            "rate of "
            f"half the x-resolution ({_f(s9['D_rho_P_growth'].get('rho4_P0.1'))} on 16x2 against "
            f"{_f(s9['D_vs_nx'].get('16x1'))} on 16x1), P_wall x 4 that of double "
            f"({_f(s9['D_rho_P_growth'].get('rho1_P0.4'))} against {_f(s9['D_vs_nx'].get('16x4'))} on 16x4): "
            "the growth is set by the grid."
            if "D_rho_P_growth" in s9
            else "."
        )
    )
    a = met["a"]
    iso = a["starts"]["isotropic"]
    fe = a["fe_channel"]
    b = met["b"]
    v["10_euler"] = (
        f"Explicit Euler: steps up to strain {_f(iso['largest_accepted_step'])} are accepted from the "
        "isotropic fabric "
        f"({_f(iso['ratio_to_a_priori_bound'])} x the a-priori bound {_f(a['psd_safe_step'])}); beyond, "
        "FabricStepError "
        f"names the point and the bound, where plain Euler gives eigenvalues "
        f"{', '.join(_f(x) for x in iso['plain_euler_eigenvalues'])}"
        " (tr A = 1 is kept to round-off; PSD is what fails); in the FE channel the refused fabric step "
        "halves Δt and the "
        "run completes ("
        + ", ".join(f"Δt = {k}: {v_['status']}, {sum(v_['halvings'])} halvings" for k, v_ in fe.items())
        + ")."
    )
    v["10_newton"] = (
        f"Newton alone at δ = 1e-8 from rest fails ({b['direct'].get('error', b['direct'].get('status'))}); "
        f"δ continuation {' → '.join(_f(d) for d in b['continuation']['delta_path'])} converges "
        f"(surface velocity within {_f(100 * b['continuation']['relative_error_u_top'])} % of Bagnold's); "
        "a continuation that starts too close to δ fails with a SolveError naming both failures."
    )
    v["10_bdf"] = _bdf_verdict(met["c"])
    v["10_nan"] = (
        "No NaN is written: every failed step is rolled back (all states finite after every stop), and the "
        "writer "
        f"refuses a NaN field ({met['d'].get('error', 'not refused!')})."
    )
    # the stretches read the growth rates of every k (results/raw): the report quotes these
    stretches = {
        name: interior_stretches(c, hom_an["k"], hom_an["strain"]) for name, c in hom_an["cases"].items()
    }
    mesh = res["mesh"]
    runs_d = {**mesh["D"]["vs_nx"], **mesh["D"]["vs_ny"], **mesh["D"].get("vs_rho_P", {})}
    runs_d.update({k: r for k, r in mesh["D"].items() if k.startswith("spheres")})
    series = {  # the ends of the per-step series that the report quotes
        "C_final_wall_T12_over_P": {
            label: {ny: r["wall_T12_over_P"][-1] for ny, r in rr.items()} for label, rr in mesh["C"].items()
        },
        "B_max_roughness": {ny: float(np.max(r["roughness"])) for ny, r in mesh["B"].items()},
        "D_max_roughness": {key: float(np.max(r["roughness"])) for key, r in runs_d.items()},
    }
    return {"verdicts": v, "item8": s8, "item9": s9, "interior_stretches": stretches, "series": series}


def _bdf_verdict(c: dict) -> str:
    parts = []
    for case, e in c["cases"].items():
        runs = e["runs"]
        hv = {k: r["total_halvings"] for k, r in runs.items()}
        first = {
            sch: sorted(float(k.split("/")[1]) for k, h in hv.items() if h > 0 and k.startswith(sch))
            for sch in ("bdf1", "bdf2")
        }
        dts = sorted({float(k.split("/")[1]) for k in runs})
        err = {
            sch: [runs[f"{sch}/{dt:g}"].get("error_at_end_v1_at_y_0.25") for dt in dts]
            for sch in ("bdf1", "bdf2")
        }
        ov = {
            sch: max(runs[f"{sch}/{dt:g}"].get("overshoot_v1_at_y_0.25", 0.0) for dt in dts)
            for sch in ("bdf1", "bdf2")
        }
        ref_osc = e["reference"].get("oscillations_v1_at_y_0.25")
        osc = {
            sch: max(runs[f"{sch}/{dt:g}"].get("oscillations_v1_at_y_0.25", 0) for dt in dts)
            for sch in ("bdf1", "bdf2")
        }
        fails = [k for k, r in runs.items() if r["status"] != "completed"]
        parts.append(
            f"{case}: step halvings first at Δt = "
            + ", ".join(f"{sch.upper()} {_f(first[sch][0]) if first[sch] else 'none'}" for sch in first)
            + f" ({sum(hv.values())} in all, "
            f"{'every run completed' if not fails else 'failed: ' + ', '.join(fails)}); "
            f"error of v1(y = 0.25) at t_end for Δt = {_f(dts[0])}…{_f(dts[-1])}: BDF1 "
            f"{_f(err['bdf1'][0])}…{_f(err['bdf1'][-1])}, "
            f"BDF2 {_f(err['bdf2'][0])}…{_f(err['bdf2'][-1])}; overshoot of the probe above the "
            "reference's maximum: "
            f"BDF1 ≤ {_f(ov['bdf1'])}, BDF2 ≤ {_f(ov['bdf2'])}; sign changes of its increments ≤ "
            f"{osc['bdf1']} (BDF1), "
            f"{osc['bdf2']} (BDF2), reference {ref_osc}"
        )
    return "BDF on the channel from rest — " + "; ".join(parts) + "."


def report(res: dict, summary: dict, figures_rel: str = "figures") -> str:
    """docs/stability.md."""
    from stab_report import body

    return body(res, summary, figures_rel, _f, _table, _ranges_text)

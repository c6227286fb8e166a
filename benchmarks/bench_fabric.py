"""Item 1: work-precision of the fabric integrators (euler, ssprk3, rk4, exp) against scipy.

The problem: n points, each with its own frozen velocity gradient (simple
shear of unit rate plus 10 % noise, as at FE quadrature points;
``fabric_throughput.gradients``), integrated from the isotropic fabric to t = 4
(strain about 4) in S equal substeps. The error is max |A - A_ref| over the
points and components; the reference is the exponential update in one step,
exact for a frozen L up to round-off (checked against scipy's DOP853 at
rtol = atol = 1e-13 on a subset). Cost: CPU time of this single-threaded
process per point (median of repeats), the component fast path
``advance_fabric_components``. The peer: scipy ``solve_ivp`` (RK45 and DOP853)
integrating one point at a time, as fiberoripy does. The largest stable step
of each method comes from ``fabric_throughput.largest_strain_steps`` (simple
shear from isotropy to strain 40).
"""

from __future__ import annotations

import math

import numpy as np
from bench_common import chart, g, median_time, say, table, target_row

NAME = "wp_fabric"
T_END = 4.0
N_ERR = 500  # the error is measured on the first N_ERR points, the same set at every step size


def _scipy_point(A0, Lp, d, rtol, method):
    from fabric_throughput import SHAPE
    from scipy.integrate import solve_ivp

    from granular_fem.fabric import fabric_rhs

    def f(t, y):
        return fabric_rhs(y.reshape(d, d), Lp, SHAPE.lam, SHAPE.psi).ravel()

    sol = solve_ivp(f, (0.0, T_END), A0.ravel(), method=method, rtol=rtol, atol=rtol)
    return sol.y[:, -1].reshape(d, d)


def run(quick: bool = False) -> dict:
    from fabric_throughput import SHAPE, gradients, largest_strain_steps, step_rows

    from granular_fem.fabric import (
        FABRIC_METHODS,
        FabricStepError,
        advance_fabric,
        advance_fabric_components,
        isotropic_fabric,
        pack_fabric,
        unpack_fabric,
    )

    n_max = 10_000 if quick else 100_000
    work_cap = 3e5 if quick else 2e6  # point-stages per timed call
    n_min = 500
    repeats = 3
    max_k = 9 if quick else 12
    n_scipy = 5 if quick else 10
    scipy_repeats = 2 if quick else 3
    rtols = (1e-3, 1e-6, 1e-9) if quick else (1e-3, 1e-5, 1e-7, 1e-9, 1e-11)
    stages = {"euler": 1, "ssprk3": 3, "rk4": 4, "exp": 3}
    lam, psi = SHAPE.lam, SHAPE.psi
    data: dict = {"t_end": T_END, "shape": {"r_g": SHAPE.r_g, "lam": lam, "psi": psi}, "dims": {}}
    panels = []
    for d in (2, 3):
        say(f"  fabric d = {d}")
        L = gradients(n_max, d)
        A0 = isotropic_fabric(d)
        ref = pack_fabric(advance_fabric(A0, L, T_END, lam, psi, method="exp"))
        # the reference against an independent integrator on a subset
        sub = min(n_scipy, 10)
        dop = np.array([_scipy_point(A0, L[p], d, 1e-13, "DOP853") for p in range(sub)])
        ref_check = float(np.abs(unpack_fabric(ref[:, :sub], d) - dop).max())
        D = 0.5 * (L + np.swapaxes(L, 1, 2))
        strain_rate = float(np.median(np.sqrt(2.0) * np.linalg.norm(D, axis=(1, 2))))
        curves, rows = [], {}
        for method in FABRIC_METHODS:
            pts = []
            for k in range(0, max_k + 1):
                S = 2**k
                n = int(min(n_max, max(n_min, work_cap / (S * stages[method]))))
                a0 = pack_fabric(isotropic_fabric(d, n))
                work = a0.copy()
                Ln = L[:n]

                def call(work=work, a0=a0, Ln=Ln, method=method, S=S):
                    np.copyto(work, a0)
                    advance_fabric_components(work, Ln, T_END, lam, psi, method, S)

                try:
                    tm = median_time(call, repeats)
                except FabricStepError:
                    pts.append({"substeps": S, "strain_step": strain_rate * T_END / S, "refused": True})
                    continue
                err = float(np.abs(work[:, :N_ERR] - ref[:, :N_ERR]).max())
                tc = median_time(lambda work=work, a0=a0: np.copyto(work, a0), repeats)
                pts.append(
                    {
                        "substeps": S,
                        "strain_step": strain_rate * T_END / S,
                        "refused": False,
                        "points": n,
                        "error": err,
                        "cpu_s_per_point": max(tm["cpu"] - tc["cpu"], 1e-12) / n,
                        "wall_s_per_point": max(tm["wall"] - tc["wall"], 1e-12) / n,
                    }
                )
                if method == "exp" and k >= 4:
                    break  # exact at every step size: more substeps only cost
                if err < 1e-14 and method != "exp":
                    break
            rows[method] = pts
            ok = [p for p in pts if not p["refused"]]
            curves.append(
                {
                    "x": [max(p["error"], 1e-16) for p in ok],
                    "y": [p["cpu_s_per_point"] for p in ok],
                    "label": method,
                }
            )
        # scipy per point
        scipy_rows = []
        for method in ("RK45", "DOP853"):
            for rtol in rtols:
                sols, t = None, None

                def solve_all(method=method, rtol=rtol, A0=A0, L=L, d=d):
                    return np.array([_scipy_point(A0, L[p], d, rtol, method) for p in range(n_scipy)])

                tm = median_time(solve_all, scipy_repeats)
                sols, t = tm["value"], tm["cpu"]
                err = float(np.abs(sols - unpack_fabric(ref[:, :n_scipy], d)).max())
                scipy_rows.append(
                    {
                        "method": method,
                        "rtol_atol": rtol,
                        "points": n_scipy,
                        "error": err,
                        "cpu_s_per_point": t / n_scipy,
                        "wall_s_per_point": tm["wall"] / n_scipy,
                    }
                )
            sr = [r for r in scipy_rows if r["method"] == method]
            curves.append(
                {
                    "x": [max(r["error"], 1e-16) for r in sr],
                    "y": [r["cpu_s_per_point"] for r in sr],
                    "label": f"scipy {method} (per point)",
                    "style": "--",
                    "marker": "s",
                }
            )
        # speed-up at matched accuracy: for each scipy point, the cheapest of ours at least as accurate
        matched = []
        for r in scipy_rows:
            best = None
            for method, pts in rows.items():
                for p in pts:
                    if (
                        not p["refused"]
                        and p["error"] <= r["error"]
                        and (best is None or p["cpu_s_per_point"] < best[1])
                    ):
                        best = (method, p["cpu_s_per_point"], p["substeps"])
            if best:
                matched.append(
                    {
                        "scipy": f"{r['method']} rtol {r['rtol_atol']:.0e}",
                        "scipy_error": r["error"],
                        "ours": f"{best[0]} S={best[2]}",
                        "speedup": r["cpu_s_per_point"] / best[1],
                    }
                )
        data["dims"][d] = {
            "reference_vs_dop853": ref_check,
            "median_strain_rate": strain_rate,
            "ours": rows,
            "scipy": scipy_rows,
            "speedup_at_matched_accuracy": matched,
        }
        panels.append(
            {
                "curves": curves,
                "xlabel": f"max |A - A_exact| at strain {T_END:g}",
                "ylabel": "CPU time per point [s]",
                "title": f"{d}-D, {n_max:,} points with own L (ours), one at a time (scipy)",
            }
        )
    say("  fabric: largest stable steps")
    steps = largest_strain_steps(0.1 if quick else 0.02)
    data["largest_stable_steps"] = steps
    fig = chart(NAME, panels, title="Fabric integrators: work against precision (down-left is better)")

    # ---- the document section
    md = [
        "## 1. Fabric integrators: error against CPU time",
        "",
        f"Nadler's equation at up to {n_max:,} points (fewer for the smallest steps, at least {n_min:,}), "
        "each with its own frozen velocity gradient "
        f"(unit simple shear + 10 % noise, r_g = {SHAPE.r_g}), isotropic start to strain ≈ {T_END:g}, "
        f"in S = 1, 2, 4, ... equal substeps. Error: max |A - A_exact| over the first {N_ERR:,} points "
        "(the same points at every step size) and the components; "
        "A_exact is the exponential update in one step (exact for frozen L; it agrees with scipy's "
        f"DOP853 at 1e-13 to {g(data['dims'][2]['reference_vs_dop853'])} (2-D) and "
        f"{g(data['dims'][3]['reference_vs_dop853'])} (3-D)). Cost: CPU time per point of this "
        "one-threaded process (median of repeats); scipy `solve_ivp` integrates one point at a time. "
        "Each marker is one step size (exp at S = 1 is the reference itself, drawn at 1e-16); "
        "a method's curve ends where its steps are refused "
        "(leaving the PSD cone) or its error reaches round-off.",
        "",
        f"![fabric work-precision]({fig})",
        "",
    ]
    for d in (2, 3):
        rowsd = data["dims"][d]["ours"]
        tab = []
        for method, pts in rowsd.items():
            ok = [p for p in pts if not p["refused"]]
            refused = [p["strain_step"] for p in pts if p["refused"]]
            for target_err in (1e-4, 1e-8):
                hit = [p for p in ok if p["error"] <= target_err]
                best = min(hit, key=lambda p: p["cpu_s_per_point"]) if hit else None
                tab.append(
                    [
                        method,
                        g(target_err, 1),
                        f"{best['substeps']}" if best else "not reached",
                        g(best["strain_step"]) if best else "-",
                        g(best["error"]) if best else "-",
                        g(best["cpu_s_per_point"]) if best else "-",
                        g(min(refused)) if refused else "none",
                    ]
                )
        md += [
            f"**{d}-D**: the cheapest step size of each method that reaches an error of 1e-4 and of 1e-8:",
            "",
            table(
                [
                    "method",
                    "error ≤",
                    "substeps S",
                    "strain step",
                    "error",
                    "CPU s/point",
                    "refused at strain step ≥",
                ],
                tab,
            ),
            "",
        ]
        m = data["dims"][d]["speedup_at_matched_accuracy"]
        if m:
            md += [
                f"{d}-D, scipy per point against the cheapest of ours that is at least as accurate:",
                "",
                table(
                    ["scipy", "scipy error", "ours", "speed-up (CPU)"],
                    [[r["scipy"], r["scipy_error"], r["ours"], r["speedup"]] for r in m],
                ),
                "",
            ]
    md += [
        "Largest strain step each method accepts (simple shear, isotropic start to strain 40, steps "
        f"growing by √2 from {steps[0]['strain_steps_tried']}; `fabric_throughput.largest_strain_steps`), "
        "and the a-priori PSD-safe step:",
        "",
        table(
            [
                "method",
                "dim",
                "largest accepted strain step",
                "steady-state error there",
                "a-priori PSD-safe step",
            ],
            step_rows(steps),
        ),
        "",
    ]

    # conclusion, from the numbers
    def cheapest(d, method, err):
        pts = [p for p in data["dims"][d]["ours"][method] if not p["refused"] and p["error"] <= err]
        return min((p["cpu_s_per_point"] for p in pts), default=math.inf)

    c2 = {m: cheapest(2, m, 1e-8) for m in FABRIC_METHODS}
    best2 = min(c2, key=c2.get)
    sp = [r["speedup"] for d in (2, 3) for r in data["dims"][d]["speedup_at_matched_accuracy"]]
    exp_big = next(r for r in steps if r["integrator"] == "exp" and r["dim"] == 2)[
        "largest_accepted_strain_step"
    ]
    md += [
        f"**Conclusion.** At an error of 1e-8 the cheapest integrator in 2-D is **{best2}** "
        f"({g(c2[best2])} s/point; "
        + ", ".join(f"{m} {g(c2[m]) if math.isfinite(c2[m]) else 'not reached'}" for m in FABRIC_METHODS)
        + "), exp is exact at any step (accepted up to strain steps of "
        f"{g(exp_big)}) while the explicit methods are refused beyond strain steps of about 0.5-2, "
        f"and every scipy point is {g(min(sp) if sp else math.nan)}-{g(max(sp) if sp else math.nan)}× "
        "slower per point than the cheapest of ours at equal or better accuracy.",
        "",
    ]
    targets = [
        target_row(
            "fabric: largest stable step per method",
            "reported",
            "; ".join(
                f"{r['integrator']} {r['dim']}-D: {g(r['largest_accepted_strain_step'])}" for r in steps
            ),
            None,
        )
    ]
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}

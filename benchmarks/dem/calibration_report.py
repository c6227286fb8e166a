"""docs/calibration.md and its charts, written from the DEM data (granular_fem/data/dem_yade_clumps3d*.csv).

    .venv/bin/python benchmarks/dem/calibration_report.py        # writes docs/calibration.md, docs/figures/
    .venv/bin/python benchmarks/dem/calibration_report.py --print    # the numbers only

Every number of the page comes from here (nothing typed by hand):

1. μ(I) = μ_s + μ_1 I^α per shape Q and friction μ_p (granular_fem.calibration.fit_mu_of_I,
   weighted by the DEM standard errors): α fixed at Nagy et al.'s 0.4 (and μ_s for
   α = 0.25 and 1 as the systematic error of that choice), α free where a shape has
   four or more inertial numbers;
2. the fabric: DEM A11, A12, alignment angle θ and order parameter S against the steady
   fabric of Nadler et al.'s λ(r_g), ψ(r_g), and λ, ψ refitted per shape
   (fit_fabric_parameters, all I of a shape together, weighted by the standard errors);
3. the calibration of the thesis's 3-D law φ(r_g), η(r_g) by the calibration scene
   (granular_fem.scenes.calibration_box.calibrate: cost 2.34, μ(I) fitted to the spheres,
   steady Nadler fabric; and, as a variant, the DEM's own fabric), with standard errors
   from the fit's linearised covariance (DEM standard errors propagated) and from a
   parametric bootstrap over the DEM standard errors (every state redrawn, μ(I) of the
   spheres refitted: this includes the spheres' error, which the per-shape covariance does not);
4. the structural N1 deficit: the law gives T11 = T22, the DEM N1/P > 0;
5. the fabric transient: A11 along the DEM's I* = 0.1 stay from the isotropic start
   (dem_yade_clumps3d_transients.csv) against Nadler's equation integrated from A = 1/3
   with Nadler's and the refitted λ, ψ, and the strain scales of the two relaxations;
6. the shear reversal: A12 and μ across the DEM's reversals (dem_yade_clumps3d_reversal.csv)
   against Nadler's equation from the DEM's fabric at the reversal, and the strain at which
   A12 changes sign.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(REPO))

from granular_fem.calibration import (  # noqa: E402
    DATA_DIR,
    DemState,
    fit_fabric_parameters,
    fit_mu_of_I,
    fit_relaxation,
    load_dem_csv,
)
from granular_fem.calibration.n1_laws import compare_n1_laws, default_law, law_totals  # noqa: E402
from granular_fem.fabric import fabric_rhs, steady_fabric  # noqa: E402
from granular_fem.plots import save_figure  # noqa: E402
from granular_fem.scenes import calibration_box as cb  # noqa: E402
from granular_fem.shape import GrainShape  # noqa: E402
from granular_fem.stress import ETA_MIN, eta_min_at_fabric  # noqa: E402

MAIN = DATA_DIR / "dem_yade_clumps3d.csv"
STATS = DATA_DIR / "dem_yade_clumps3d_stats.csv"
TRANSIENTS = DATA_DIR / "dem_yade_clumps3d_transients.csv"
REVERSALS = DATA_DIR / "dem_yade_clumps3d_reversal.csv"
RELAX_START = 1.0  # the exponential fits of the transients start at this strain (as analysis.relaxation)
DOC = REPO / "docs" / "calibration.md"
TEMPLATES = HERE / "templates"
FIG_DIR = REPO / "docs" / "figures"
ALPHA = 0.4  # Nagy et al. 2017
ALPHAS_SYSTEMATIC = (0.25, 1.0)
N_BOOT = 200
SEED = 11


# ----------------------------------------------------------------------------- data


def stats_rows(path: Path = STATS) -> list[dict]:
    """The stats table as dicts of floats (empty cells NaN)."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    rows = []
    for r in csv.DictReader(lines):
        rows.append({k: (float(v) if v != "" else math.nan) for k, v in r.items()})
    return rows


def group(states: list[DemState]) -> dict[tuple[float, float], list[DemState]]:
    """{(mu_p, Q): states sorted by I}."""
    out: dict[tuple[float, float], list[DemState]] = {}
    for s in states:
        out.setdefault((s.mu_p, s.aspect_ratio), []).append(s)
    return {k: sorted(v, key=lambda s: s.I) for k, v in sorted(out.items())}


def theta_S(A: np.ndarray) -> tuple[float, float]:
    """Alignment angle (deg) in the shear plane and order parameter (3 λ1 - 1)/2."""
    th = 0.5 * math.degrees(math.atan2(2 * A[0, 1], A[0, 0] - A[1, 1]))
    return th, 1.5 * float(np.linalg.eigvalsh(A)[-1]) - 0.5


def simple_shear_fabric(lam: float, psi: float) -> np.ndarray:
    L = np.zeros((3, 3))
    L[0, 1] = 1.0
    return steady_fabric(L, lam, psi)


# ----------------------------------------------------------------------------- fits


def mu_fits(groups: dict) -> dict:
    """Per (mu_p, Q): the α = 0.4 fit, μ_s at the systematic α, and the free-α fit (≥ 4 I)."""
    out = {}
    for key, ss in groups.items():
        I = np.array([s.I for s in ss])
        mu = np.array([s.T12 for s in ss])
        se = np.array([s.stderr("T12") for s in ss])
        if len(ss) < 2:
            continue
        fixed = fit_mu_of_I(I, mu, se, ALPHA)
        syst = {a: fit_mu_of_I(I, mu, se, a) for a in ALPHAS_SYSTEMATIC}
        free = fit_mu_of_I(I, mu, se, None) if len(set(I.tolist())) >= 4 else None
        out[key] = {"fixed": fixed, "systematic": syst, "free": free, "n": len(ss)}
    return out


def fabric_fits(groups: dict) -> dict:
    """Per (mu_p, Q > 1): the refit of λ, ψ and Nadler's prediction with its χ²."""
    out = {}
    for (mu_p, Q), ss in groups.items():
        if Q == 1.0:
            continue
        fit = fit_fabric_parameters(ss)
        shape = GrainShape.from_aspect_ratio(Q)
        A_n = simple_shear_fabric(shape.lam, shape.psi)
        chi2_n = sum(
            ((A_n[i, j] - s.A[i, j]) / s.stderr(c)) ** 2
            for s in ss
            for c, (i, j) in (("A11", (0, 0)), ("A12", (0, 1)), ("A22", (1, 1)))
        )
        out[(mu_p, Q)] = {
            "fit": fit,
            "nadler": shape,
            "A_nadler": A_n,
            "chi2_nadler": chi2_n,
            "n": 3 * len(ss),
        }
    return out


def calibrations(states: list[DemState], mu_p: float, measured: bool):
    """(friction, {r_g: ShapeFit}) of the calibration scene for one friction."""
    # the thesis-law fit (sections 3-6); section 7 compares the laws itself
    config = cb.CalibrationBox(mu_p=mu_p, use_measured_fabric=measured, law="thesis")
    rows = [s for s in states if s.mu_p == mu_p]
    if not measured:
        rows = [replace(s, A=None) for s in rows]
    return cb.calibrate(config, rows)


def bootstrap(states: list[DemState], mu_p: float, measured: bool, n: int = N_BOOT, seed: int = SEED):
    """Parametric bootstrap: T11, T12, T33 of every state redrawn from N(value, se²); μ(I) and φ, η refitted.

    Returns {r_g: (n_ok, 2) array of (φ, η)} and the (n_ok, 2) array of (μ_s, μ_1).
    """
    rng = np.random.default_rng(seed)
    rows = [s for s in states if s.mu_p == mu_p]
    draws: dict[float, list] = {}
    mus = []
    for _ in range(n):
        new = [
            replace(
                s,
                T11=s.T11 + s.stderr("T11") * rng.normal(),
                T12=s.T12 + s.stderr("T12") * rng.normal(),
                T33=s.T33 + s.stderr("T33") * rng.normal(),
            )
            for s in rows
        ]
        try:
            fr, _, shapes = calibrations(new, mu_p, measured)
        except ValueError:
            continue
        mus.append((fr.mu_s, fr.mu_1))
        for r_g, sf in shapes.items():
            draws.setdefault(r_g, []).append((sf.law.phi, sf.law.eta))
    return {k: np.array(v) for k, v in draws.items()}, np.array(mus)


def n1_deficit(shapes: dict) -> dict:
    """Per r_g: the T11 part of the cost (2.34) (parameter-independent), its share, and N1/P in SEs."""
    out = {}
    for r_g, sf in shapes.items():
        f = sf.fit
        b_w = f.weights[1]
        t11 = float(b_w * np.nansum(f.residuals[:, 0] ** 2))
        n1 = np.array([s.T11 - s.T22 for s in sf.states])
        se = np.array([s.stderr("T11") for s in sf.states])
        out[r_g] = {
            "cost": f.cost,
            "cost_T11": t11,
            "share": t11 / f.cost if f.cost > 0 else math.nan,
            "N1": n1,
            "N1_se": se,
            "z": n1 / se,
            "model_N1": np.array([T[0, 0] - T[1, 1] for T in sf.model]),
        }
    return out


# ----------------------------------------------------------------------------- charts


def charts(groups, mufits, fabfits, cal, fig_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    Qs = sorted({Q for (_, Q) in groups})
    colours = dict(zip(Qs, plt.cm.viridis(np.linspace(0.0, 0.9, len(Qs))), strict=True))
    # μ(I)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    Ig = np.logspace(-3.3, -0.9, 100)
    for ax, mu_p in zip(axes, (0.0, 0.5), strict=True):
        for (mp, Q), ss in groups.items():
            if mp != mu_p:
                continue
            c = colours[Q]
            ax.errorbar(
                [s.I for s in ss], [s.T12 for s in ss], [s.stderr("T12") for s in ss], fmt="o", color=c, ms=4
            )
            f = mufits.get((mp, Q))
            if f:
                ax.plot(
                    Ig, f["fixed"](Ig), "-", color=c, lw=1, label=f"Q = {Q:g}: μ_s = {f['fixed'].mu_s:.3f}"
                )
                if f["free"] is not None:
                    ax.plot(Ig, f["free"](Ig), "--", color=c, lw=0.8)
        ax.set_xscale("log")
        ax.set(
            xlabel="I",
            ylabel="μ = T12/|T22|",
            title=f"μ_p = {mu_p:g}: DEM ± SE, fit μ_s + μ_1 I^{ALPHA} (—), α free (--)",
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    paths.append(save_figure(fig, fig_dir / "calibration_mu_I.png"))
    # fabric against Q
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    Qd = np.linspace(1.2, 5.2, 40)
    nad = [
        simple_shear_fabric(GrainShape.from_aspect_ratio(q).lam, GrainShape.from_aspect_ratio(q).psi)
        for q in Qd
    ]
    panels = (
        ("A11", lambda A: A[0, 0]),
        ("A12", lambda A: A[0, 1]),
        ("θ (deg)", lambda A: theta_S(A)[0]),
        ("S", lambda A: theta_S(A)[1]),
    )
    st = stats_rows()
    for ax, (name, fn) in zip(axes.ravel(), panels, strict=True):
        ax.plot(Qd, [fn(A) for A in nad], "k-", lw=1.2, label="Nadler λ(r_g), ψ(r_g)")
        for mu_p, mk in ((0.0, "o"), (0.5, "s")):
            for (mp, Q), ss in groups.items():
                if mp != mu_p or Q == 1.0:
                    continue
                for s in ss:
                    shade = 0.25 + 0.75 * (math.log10(s.I) + 2.6) / 1.6
                    col = plt.cm.coolwarm(min(max(shade, 0.0), 1.0)) if mu_p == 0.0 else plt.cm.PiYG(0.1)
                    if name.startswith("A"):
                        comp = "A11" if name == "A11" else "A12"
                        y, e = fn(s.A), s.stderr(comp)
                    else:
                        row = next(
                            r
                            for r in st
                            if r["aspect_ratio"] == Q and r["mu_p"] == mu_p and abs(r["I"] - s.I) < 1e-4
                        )
                        q = "theta_deg" if name.startswith("θ") else "S"
                        y, e = row[q], row[f"{q}_se"]
                    x = Q + (0.06 if mu_p else -0.06)
                    ax.errorbar(x, y, e, fmt=mk, color=col, ms=4, mfc="none" if mu_p else col)
                ff = fabfits[(mp, Q)]["fit"]
                ax.plot(
                    Q + (0.12 if mu_p else -0.12), fn(ff.model[0]), "x", color="C3" if mu_p else "C2", ms=8
                )
        ax.set(xlabel="Q = l/d", ylabel=name)
        ax.grid(alpha=0.3)
    axes[0, 0].plot([], [], "o", color="grey", label="DEM μ_p = 0 (blue → red: I = 0.003 → 0.1)")
    axes[0, 0].plot([], [], "s", color=plt.cm.PiYG(0.1), mfc="none", label="DEM μ_p = 0.5")
    axes[0, 0].plot([], [], "x", color="C2", label="refit λ, ψ (μ_p = 0)")
    axes[0, 0].plot([], [], "x", color="C3", label="refit λ, ψ (μ_p = 0.5)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("steady fabric of simple shear: DEM, Nadler et al. 2018, refit per shape")
    paths.append(save_figure(fig, fig_dir / "calibration_fabric.png"))
    # λ, ψ against r_g
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    rg = np.linspace(0.0, 0.72, 60)
    axes[0].plot(rg, [GrainShape(r).lam for r in rg], "k-", label="Nadler: (2/π) atan(5.5 r_g)")
    axes[1].plot(rg, [GrainShape(r).psi for r in rg], "k-", label="Nadler: 0.85 exp(-4 r_g²)")
    for (mp, Q), v in fabfits.items():
        r = (Q - 1) / (Q + 1) + (0.006 if mp else -0.006)
        f = v["fit"]
        for ax, val, se in ((axes[0], f.lam, f.stderr[0]), (axes[1], f.psi, f.stderr[1])):
            ax.errorbar(
                r, val, se, fmt="s" if mp else "o", color="C3" if mp else "C2", mfc="none" if mp else None
            )
    for ax, name in zip(axes, ("λ", "ψ"), strict=True):
        ax.plot([], [], "o", color="C2", label="refit to DEM, μ_p = 0")
        ax.plot([], [], "s", color="C3", mfc="none", label="refit to DEM, μ_p = 0.5")
        ax.set(xlabel="r_g", ylabel=name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    paths.append(save_figure(fig, fig_dir / "calibration_lambda_psi.png"))
    # φ, η and the stresses
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    for mu_p, mk, col in ((0.0, "o", "C0"), (0.5, "s", "C1")):
        if (mu_p, False) not in cal:
            continue
        _, shapes, boot, _ = cal[(mu_p, False)]
        r = np.array(sorted(shapes))
        phi = [shapes[x].law.phi for x in r]
        eta = [shapes[x].law.eta for x in r]
        bse = [boot[x].std(0, ddof=1) if x in boot else (math.nan, math.nan) for x in r]
        axes[0, 0].errorbar(r, phi, [b[0] for b in bse], fmt=mk + "-", color=col, label=f"φ, μ_p = {mu_p:g}")
        axes[0, 1].errorbar(r, eta, [b[1] for b in bse], fmt=mk + "-", color=col, label=f"η, μ_p = {mu_p:g}")
        free = [x for x in r if shapes[x].identifiable]
        axes[0, 1].plot(
            free,
            [shapes[x].unconstrained.eta for x in free],
            mk + ":",
            color=col,
            mfc="none",
            label=f"η unconstrained, μ_p = {mu_p:g}",
        )
        for ax, comp, (i, j) in ((axes[1, 0], "T12", (0, 1)), (axes[1, 1], "T11", (0, 0))):
            for k, x in enumerate(r):
                sf = shapes[x]
                ax.errorbar(
                    [x] * len(sf.states),
                    [getattr(s, comp) for s in sf.states],
                    [s.stderr(comp) for s in sf.states],
                    fmt=mk,
                    color=col,
                    ms=3,
                    mfc="none",
                    label=f"DEM, μ_p = {mu_p:g}" if k == 0 else None,
                )
                ax.plot(
                    [x] * len(sf.states),
                    sf.model[:, i, j],
                    "_",
                    color=col,
                    ms=12,
                    mew=2,
                    label=f"law, μ_p = {mu_p:g}" if k == 0 else None,
                )
    axes[0, 1].axhline(ETA_MIN[3], color="k", ls="--", lw=0.8, label="η = -3/4 (exact dissipation bound)")
    axes[0, 1].axhline(-0.5, color="0.5", ls=":", lw=0.8, label="η = -1/2 (the thesis's, not exact)")
    axes[0, 0].set(xlabel="r_g", ylabel="φ (library, = φ_thesis/√2)", title="fitted φ (± bootstrap SE)")
    axes[0, 1].set(xlabel="r_g", ylabel="η", title="fitted η (± bootstrap SE)")
    axes[1, 0].set(xlabel="r_g", ylabel="T12/|T22|", title="T12: DEM (o, ± SE) and law (—), every I")
    axes[1, 1].set(xlabel="r_g", ylabel="T11/|T22|", title="T11: the law gives T11 = T22 = -1 (N1 = 0)")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    paths.append(save_figure(fig, fig_dir / "calibration_phi_eta.png"))
    return paths


# ----------------------------------------------------------------------------- the page


def _pm(v, e, nd=3):
    if e is None or not math.isfinite(e):
        return f"{v:.{nd}f}"
    return f"{v:.{nd}f} ± {e:.{nd}f}"


def build(n_boot: int = N_BOOT) -> dict:
    states = load_dem_csv(MAIN)
    groups = group(states)
    mufits = mu_fits(groups)
    fabfits = fabric_fits(groups)
    cal = {}
    for mu_p in sorted({s.mu_p for s in states}):
        for measured in (False, True):
            try:
                fr, fitted, shapes = calibrations(states, mu_p, measured)
            except ValueError as err:
                cal[(mu_p, measured)] = err
                continue
            boot, mus = bootstrap(states, mu_p, measured, n_boot) if not measured else ({}, np.zeros((0, 2)))
            cal[(mu_p, measured)] = (fr, shapes, boot, mus)
    cal_ok = {k: v for k, v in cal.items() if not isinstance(v, Exception)}
    return {
        "states": states,
        "groups": groups,
        "mu": mufits,
        "fabric": fabfits,
        "cal": cal,
        "cal_ok": cal_ok,
        "n_boot": n_boot,
    }


def markdown(res: dict, figs: list[Path]) -> str:
    states, groups, mufits, fabfits = res["states"], res["groups"], res["mu"], res["fabric"]
    cal = res["cal_ok"]
    head = MAIN.read_text().splitlines()
    written = next((ln for ln in head if ln.startswith("# written")), "# written ?")[2:]
    out = [
        "# Calibration of the thesis's 3-D law to the project's DEM data",
        "",
        "Generated by `benchmarks/dem/calibration_report.py` from `granular_fem/data/dem_yade_clumps3d.csv`",
        f"({len(states)} steady states, {written}; how they were made: `docs/dem.md`). Do not edit by hand:",
        'rerun the script. "±" is one standard error: the DEM\'s block-average errors, propagated.',
        "Those errors assume stationary windows; `docs/dem.md` lists the windows that were still drifting,",
        "where the errors are too small.",
        "",
        "Figures: " + ", ".join(f"[`{p.name}`](figures/{p.name})" for p in figs),
        "",
        "## 1. μ(I) = μ_s + μ_1 I^α per shape",
        "",
        "Weighted least squares on μ = T12/|T22| with the "
        "DEM standard errors (`fit_mu_of_I`). α is fixed at "
        f"{ALPHA} (Nagy et al. 2017) because a shape has only 2–4 inertial numbers: with 3 points, fitting α "
        "too leaves no degree of freedom and α is barely constrained. The column μ_s(α = 0.25 / 1) is the "
        "same fit at another fixed α: the spread is the systematic error of the extrapolation to I → 0, "
        "usually larger than the statistical one. Where a shape has ≥ 4 inertial numbers α is also fitted "
        "(last columns). The error of I is neglected (0.2–2 %).",
        "",
        "The column 'steady' counts the states whose window passed the stationarity test of docs/dem.md.",
        "",
        "| μ_p | Q | r_g | I range | n | steady | μ_s | μ_1 | "
        "χ²/dof | μ_s(α = 0.25 / 1) | α free: μ_s | μ_1 | α |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    st_rows = stats_rows()
    for (mu_p, Q), f in mufits.items():
        fx, fr = f["fixed"], f["free"]
        se = fx.stderr
        syst = " / ".join(f"{f['systematic'][a].mu_s:.3f}" for a in ALPHAS_SYSTEMATIC)
        chi = f"{fx.chi2 / fx.dof:.2f}" if fx.dof > 0 else "– (dof 0)"
        I = fx.I
        free = (
            f"{_pm(fr.mu_s, fr.stderr[0])} | {_pm(fr.mu_1, fr.stderr[1])} | {_pm(fr.alpha, fr.stderr[2], 2)}"
            if fr is not None
            else "– | – | –"
        )
        out.append(
            f"| {mu_p:g} | {Q:g} | {(Q - 1) / (Q + 1):.3f} | {I.min():.4f}–{I.max():.3f} | {f['n']} | "
            f"{sum(int(r['stationary']) for r in st_rows if r['aspect_ratio'] == Q and r['mu_p'] == mu_p)} | "
            f"{_pm(fx.mu_s, se[0])} | {_pm(fx.mu_1, se[1])} | {chi} | {syst} | {free} |"
        )
    # ---- fabric
    out += [
        "",
        "## 2. Fabric: DEM against Nadler et al.'s λ(r_g), ψ(r_g), and a refit",
        "",
        "The steady fabric of Nadler's equation in simple shear depends on the flow direction only "
        "(not on I). Per shape and friction, λ and ψ are refitted to A11, A12, A22 of all its inertial "
        "numbers together (`fit_fabric_parameters`, weighted by the standard errors; the model has "
        "A13 = A23 = 0, the DEM's small A13, A23 are not fitted). χ²/dof ≫ 1 means the model cannot "
        "match the data within their errors, partly because the DEM fabric changes with I, which the "
        "rate-independent model cannot follow. Nadler's correlations were fitted with friction 0.5.",
        "",
        "| μ_p | Q | r_g | λ Nadler | ψ Nadler | χ²/n Nadler | λ refit | ψ refit | χ²/dof refit | "
        "A11 DEM (I range) | A11 Nadler | A11 refit | θ DEM (deg) "
        "| θ Nadler | θ refit | S DEM | S Nadler | S refit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    st = stats_rows()
    verdict_rows = []
    for (mu_p, Q), v in fabfits.items():
        f, sh, An = v["fit"], v["nadler"], v["A_nadler"]
        rows = [r for r in st if r["aspect_ratio"] == Q and r["mu_p"] == mu_p]
        a11 = [s.A[0, 0] for s in groups[(mu_p, Q)]]
        th = [r["theta_deg"] for r in rows]
        S = [r["S"] for r in rows]
        thn, Sn = theta_S(An)
        thf, Sf = theta_S(f.model[0])
        out.append(
            f"| {mu_p:g} | {Q:g} | {sh.r_g:.3f} | {sh.lam:.3f} | "
            f"{sh.psi:.3f} | {v['chi2_nadler'] / v['n']:.0f} | "
            f"{f'{f.lam:.3f} (bound)' if f.at_bound else _pm(f.lam, f.stderr[0])} "
            f"| {_pm(f.psi, f.stderr[1])} | "
            f"{f.chi2 / f.dof if f.dof > 0 else math.nan:.1f} | "
            f"{min(a11):.3f}–{max(a11):.3f} | {An[0, 0]:.3f} | "
            f"{f.model[0][0, 0]:.3f} | {min(th):.1f}–{max(th):.1f} | {thn:.1f} | {thf:.1f} | "
            f"{min(S):.2f}–{max(S):.2f} | {Sn:.2f} | {Sf:.2f} |"
        )
        verdict_rows.append((mu_p, Q, sh, f, v, thn, Sn, th, S))
    out += ["", _fabric_verdict(verdict_rows), ""]
    # ---- calibration
    out += [
        "## 3. φ(r_g), η(r_g) of the thesis's 3-D law (cost 2.34)",
        "",
        "The calibration scene's thesis-law fit (`granular_fem.scenes.calibration_box.calibrate`; "
        "`demos/calibrate_3d.py` reports it beside its default law, section 7): "
        "τ = c p μ(I) φ [N + η (N A + A N − (2/3)(N:A) 1)], "
        "ν = 0, c = √2 (library φ = φ_thesis/√2), cost C = 3 ΔT12² + ΔT11² + ΔT33² over the inertial numbers "
        "of a shape, each term divided by the datum's variance (the DEM standard errors; the reported "
        "cost is the unweighted (2.34)), **constrained to the exact dissipation bound η ≥ −3/4** (section "
        "'The exact dissipation bound' below; the free fit is in the last columns and in that section). "
        "μ(I) = μ_s + μ_1 I^0.4 is fitted to the spheres (r_g = 0), so φ, η "
        "describe what shape adds. The fabric is Nadler's steady fabric (the thesis's procedure, and what "
        "the FE box computes). SE (lin.) propagates the DEM errors of that shape through the fit's Jacobian; "
        f"SE (boot.) is the spread of a parametric bootstrap ({res['n_boot']} redraws of every state "
        "within its standard error, μ(I) refitted each time, so it includes the spheres' error); "
        "where η sits on the bound both describe the constrained fit, not a confidence interval of η. "
        "For spheres only φ(1 + 2η/3) is identifiable (isotropic fabric); it is reported as φ with η = 0; "
        "since μ(I) is fitted to the spheres, their φ is 1 up to the misfit of μ(I) (exactly 1 with two "
        "inertial numbers).",
        "",
    ]
    for mu_p in sorted({k[0] for k in res["cal"]}):
        c = res["cal"].get((mu_p, False))
        if isinstance(c, Exception) or c is None:
            out += [f"μ_p = {mu_p:g}: not calibrated: {c}", ""]
            continue
        fr, shapes, boot, mus = c
        ms_se = mus.std(0, ddof=1) if len(mus) > 2 else (math.nan, math.nan)
        out += [
            f"**μ_p = {mu_p:g}**: μ(I) of the spheres: μ_s = {_pm(fr.mu_s, ms_se[0])}, "
            f"μ_1 = {_pm(fr.mu_1, ms_se[1])}, α = {fr.alpha:g} (bootstrap SE).",
            "",
            "| r_g | Q | φ | SE lin. | SE boot. | η | SE lin. | "
            "SE boot. | corr(φ, η) | cost (2.34) | of it T11 | "
            "max rel. err. T12 | max rel. err. T33 | φ, η with the DEM fabric | "
            "free φ | free η | free cost |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        meas = res["cal"].get((mu_p, True))
        deficit = n1_deficit(shapes)
        for r_g, sf in shapes.items():
            lin = sf.stderr
            b = boot.get(r_g)
            bse = b.std(0, ddof=1) if b is not None and len(b) > 2 else (math.nan, math.nan)
            C = sf.fit.covariance
            corr = (
                C[0, 1] / math.sqrt(C[0, 0] * C[1, 1])
                if sf.identifiable and C[0, 0] * C[1, 1] > 0
                else math.nan
            )
            rel = sf.fit.relative_errors
            dm = deficit[r_g]
            mf = ""
            if not isinstance(meas, Exception) and meas is not None and r_g in meas[1]:
                m = meas[1][r_g]
                mf = f"{m.law.phi:.3f}, {m.law.eta:+.3f}"
            out.append(
                f"| {r_g:.3f} | {GrainShape(r_g).aspect_ratio:.3g} | "
                f"{sf.law.phi:.3f} | {lin[0]:.3f} | {bse[0]:.3f} | "
                f"{sf.law.eta:+.3f} | {lin[1]:.3f} | {bse[1]:.3f} | "
                f"{'–' if math.isnan(corr) else f'{corr:+.2f}'} | "
                f"{sf.fit.cost:.4f} | {100 * dm['share']:.0f} % | "
                f"{100 * np.nanmax(rel[:, 1]):.1f} % | {100 * np.nanmax(rel[:, 2]):.1f} % | {mf} | "
                + (
                    f"{sf.unconstrained.phi:.3f} | {sf.unconstrained.eta:+.3f} | "
                    f"{sf.unconstrained.cost:.4f} |"
                    if sf.identifiable
                    else "– | – | – |"
                )
            )
        below = [r for r, sf in shapes.items() if sf.identifiable and sf.unconstrained.eta < ETA_MIN[3]]
        out += [
            "",
            (
                "The free fit has η < −3/4 (outside the exact bound) for r_g = "
                + ", ".join(f"{r:.3f}" for r in below)
                + "; there the constrained η is −3/4."
                if below
                else "The free fit has η ≥ −3/4 for every shape: the constraint is inactive."
            ),
            "",
        ]
    out += [bound_markdown(cal), ""]
    # ---- N1
    out += [
        "## 4. Where the thesis's 3-D law cannot fit: N1",
        "",
        "In simple shear the law gives T11 = T22 for every fabric (MODEL.md section 7): its N1/P is 0 "
        "whatever φ, η are (column 'law N1/P', computed). The T11 term of the cost, β Σ (N1/P)², is "
        "therefore a floor that no φ, η can lower: 'of it T11' above is its share of the fitted cost. "
        "Here per state: the DEM's N1/P, and how many standard errors it is from the law's 0.",
        "",
        "| μ_p | Q | I | N1/P DEM | law N1/P | N1/(P SE) | T11 DEM | T11 law |",
        "|---|---|---|---|---|---|---|---|",
    ]
    worst = (0.0, None)
    for mu_p in sorted({k[0] for k in cal}):
        fr, shapes, _, _ = cal[(mu_p, False)]
        deficit = n1_deficit(shapes)
        for r_g, sf in shapes.items():
            dm = deficit[r_g]
            for s, n1, se, z, mn, T in zip(
                sf.states, dm["N1"], dm["N1_se"], dm["z"], dm["model_N1"], sf.model, strict=True
            ):
                out.append(
                    f"| {mu_p:g} | {GrainShape(r_g).aspect_ratio:.3g} "
                    f"| {s.I:.4f} | {_pm(n1, se)} | {mn:.1e} | "
                    f"{z:+.1f} | {s.T11:.3f} | {T[0, 0]:.3f} |"
                )
                if n1 > worst[0]:
                    worst = (n1, (mu_p, r_g, s.I))
    shares = [
        n1_deficit(cal[k][1])[r]["share"]
        for k in cal
        if not k[1]
        for r in cal[k][1]
        if cal[k][1][r].identifiable
    ]
    out += [
        "",
        f"The largest N1/P is {worst[0]:.3f} (μ_p = {worst[1][0]:g}, "
        f"r_g = {worst[1][1]:.3f}, I = {worst[1][2]:.4f}). "
        "For the elongated shapes the T11 floor is "
        f"{100 * min(shares):.0f}–{100 * max(shares):.0f} % of the fitted "
        "cost (2.34): the law fits T12 and T33 with its two parameters per shape (μ(I) from the "
        "spheres) and misses T11 by N1/P entirely, the thesis's 'T11 deficit'. Its relative error in T11 is "
        "N1/P / |T11|, up to "
        f"{100 * worst[0] / (1 - worst[0]):.0f} %, against the "
        "thesis's 9.7 % for Nagy's data. A law with N1 ≠ 0 needs "
        "another term of the representation (2.18), e.g. a rate-independent A^dev term (MODEL.md section 7).",
        "",
    ]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- the exact bound


def bound_markdown(cal: dict) -> str:
    """The section on the exact dissipation bound: its derivation (template) and the fits against it."""
    rows = [
        "| μ_p | r_g | S_e (steady fabric) | η_min at that fabric | free η | "
        "constrained η | free cost (2.34) | constrained cost | cost increase | free C_σ | constrained C_σ |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    worst: dict[float, tuple] = {}
    below_fabric = []
    for mu_p in sorted({k[0] for k in cal}):
        _, shapes, _, _ = cal[(mu_p, False)]
        for r_g, sf in shapes.items():
            if not sf.identifiable:
                continue
            A = sf.fit.fabric[0]
            dev = A - np.eye(3) / 3
            S_e = math.sqrt(1.5) * float(np.linalg.norm(dev))
            e_fab = float(eta_min_at_fabric(A))
            free, con = sf.unconstrained, sf.fit
            inc = con.cost / free.cost - 1.0
            if inc > worst.get(mu_p, (-1.0,))[0]:
                worst[mu_p] = (inc, r_g, free.cost, con.cost)
            if free.eta < e_fab:
                below_fabric.append((mu_p, r_g, free.eta, e_fab))
            rows.append(
                f"| {mu_p:g} | {r_g:.3f} | {S_e:.3f} | {e_fab:+.3f} | {free.eta:+.3f} | {con.eta:+.3f} | "
                f"{free.cost:.4f} | {con.cost:.4f} | {100 * inc:.1f} % | {free.objective:.0f} | "
                f"{con.objective:.0f} |"
            )
    verdict = (
        "Constraining η to the exact bound raises the cost (2.34) by at most "
        + "; ".join(
            f"{100 * w[0]:.1f} % for μ_p = {m:g} (r_g = {w[1]:.3f}: {w[2]:.4f} → {w[3]:.4f})"
            for m, w in worst.items()
        )
        + ". "
    ) + (
        "The free η is below the bound even at the shape's own steady fabric (the law then "
        "dissipates negatively for some flows at the very fabric the box computes) for "
        + ", ".join(f"μ_p = {m:g}, r_g = {r:.3f} (η = {e:+.3f} < {b:+.3f})" for m, r, e, b in below_fabric)
        + "."
        if below_fabric
        else "Every free η is above the bound at the shape's own steady fabric."
    )
    return _filled("calibration_bound.md", bound_table="\n".join(rows), bound_verdict=verdict)


def _filled(template: str, **values: str) -> str:
    """A section's prose from templates/, its {placeholders} replaced, without the final newline."""
    text = (TEMPLATES / template).read_text()
    for name, value in values.items():
        text = text.replace("{" + name + "}", value)
    return text.rstrip("\n")


# ----------------------------------------------------------------------------- transient


def load_transients(path: Path = TRANSIENTS) -> dict[tuple[float, float], dict[str, np.ndarray]]:
    """{(mu_p, Q): {"strain", "A11", ..., "mu"}} from the transients file (empty if absent)."""
    if not path.exists():
        return {}
    with path.open() as fh:
        rows = list(csv.DictReader(ln for ln in fh if not ln.startswith("#")))
    out: dict = {}
    for r in rows:
        k = (float(r["mu_p"]), float(r["aspect_ratio"]))
        d = out.setdefault(k, {c: [] for c in r if c not in ("mu_p", "aspect_ratio", "r_g")})
        for c in d:
            d[c].append(float(r[c]))
    return {k: {c: np.array(v) for c, v in d.items()} for k, d in out.items()}


def model_transient(
    lam: float, psi: float, strain: np.ndarray, A0: np.ndarray | None = None, sign: float = 1.0
) -> np.ndarray:
    """A(γ) of Nadler's equation in simple shear v = sign γ̇ x2 e1 (γ̇ = 1) from A0 (default 1/3): (n, 3, 3)."""
    from scipy.integrate import solve_ivp

    L = np.zeros((3, 3))
    L[0, 1] = sign
    sol = solve_ivp(
        lambda t, a: fabric_rhs(a.reshape(3, 3), L, lam, psi).ravel(),
        (0.0, float(strain.max())),
        (np.eye(3) / 3.0 if A0 is None else np.asarray(A0, dtype=float)).ravel(),
        t_eval=strain,
        rtol=1e-10,
        atol=1e-12,
        method="DOP853",
    )
    if not sol.success:
        raise RuntimeError(f"model_transient: {sol.message}")
    return sol.y.T.reshape(-1, 3, 3)


def transients(fabfits: dict) -> dict:
    """Per (mu_p, Q) with a DEM transient: the DEM series, both model series and their strain scales."""
    out = {}
    for k, d in load_transients().items():
        if k not in fabfits:
            continue
        f, shape = fabfits[k]["fit"], fabfits[k]["nadler"]
        x = d["strain"]
        refit = model_transient(f.lam, f.psi, x)[:, 0, 0]
        nadler = model_transient(shape.lam, shape.psi, x)[:, 0, 0]
        row = {"strain": x, "dem": d["A11"], "refit": refit, "nadler": nadler, "lam_psi": (f.lam, f.psi)}
        for name, y in (("dem", d["A11"]), ("refit", refit), ("nadler", nadler)):
            fit = fit_relaxation(x, y, RELAX_START)
            row[f"{name}_fit"] = fit if fit.resolved else None
        out[k] = row
    return out


TRANSIENT_TITLE = (
    "From the isotropic start: DEM (dots); Nadler's equation from A = 1/3 with the refit λ, ψ (line) "
    "and Nadler's (dotted)"
)
REVERSAL_TITLE = (
    "Shear reversal: DEM (dots); Nadler's equation from the DEM's A at the reversal with the refit "
    "λ, ψ (line) and Nadler's (dotted)"
)


def _series_chart_setup(series: dict):
    """pyplot (Agg) and one colour per aspect ratio Q of a {(mu_p, Q): ...} dict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Qs = sorted({Q for (_, Q) in series})
    return plt, dict(zip(Qs, plt.cm.viridis(np.linspace(0.1, 0.9, len(Qs))), strict=True))


def _dem_against_models(ax, x_dem, dem, x_model, refit, nadler, colour, Q) -> None:
    """DEM dots, Nadler's equation with the refit λ, ψ (line) and with Nadler's (dotted)."""
    ax.plot(x_dem, dem, "o", ms=2.5, color=colour, label=f"Q = {Q:g} DEM")
    ax.plot(x_model, refit, "-", lw=1.2, color=colour)
    ax.plot(x_model, nadler, ":", lw=1.0, color=colour)


def transient_chart(tr: dict, fig_dir: Path) -> Path:
    plt, colours = _series_chart_setup(tr)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    for ax, mu_p in zip(axes, (0.0, 0.5), strict=True):
        for (mp, Q), r in sorted(tr.items()):
            if mp != mu_p:
                continue
            _dem_against_models(
                ax, r["strain"], r["dem"], r["strain"], r["refit"], r["nadler"], colours[Q], Q
            )
        ax.set(
            xlabel="shear strain γ from the start of the shear (I* = 0.1)",
            ylabel="A11",
            title=f"μ_p = {mu_p:g}",
        )
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(TRANSIENT_TITLE, fontsize=9)
    return save_figure(fig, fig_dir / "calibration_fabric_transient.png")


def transient_markdown(tr: dict, fig: Path | None) -> str:
    out = [_filled("calibration_transient.md", relax_start=f"{RELAX_START:g}")]

    def g(fit):
        return "not resolved" if fit is None else f"{fit.gamma_r:.2f}"

    ratios = {}
    for (mu_p, Q), r in sorted(tr.items()):
        ratio = "–"
        if r["dem_fit"] is not None and r["refit_fit"] is not None:
            ratios[(mu_p, Q)] = r["dem_fit"].gamma_r / r["refit_fit"].gamma_r
            ratio = f"{ratios[(mu_p, Q)]:.1f}"
        dem_g = (
            "not resolved"
            if r["dem_fit"] is None
            else f"{r['dem_fit'].gamma_r:.2f} ± {r['dem_fit'].gamma_r_se:.2f}"
        )
        out.append(
            f"| {mu_p:g} | {Q:g} | {r['lam_psi'][0]:.3f}, {r['lam_psi'][1]:.3f} | {r['strain'][-1]:.1f} | "
            f"{r['dem'][-1]:.3f} | {r['refit'][-1]:.3f} | {dem_g} | {g(r['refit_fit'])} | "
            f"{g(r['nadler_fit'])} | {ratio} |"
        )
    if fig is not None:
        out += ["", f"![DEM fabric transient against Nadler's equation](figures/{fig.name})"]
    if ratios:
        v = np.array(list(ratios.values()))
        out += [
            "",
            f"γ_r(DEM)/γ_r(refit model) = {v.min():.1f}–{v.max():.1f} over {len(v)} series (median "
            f"{np.median(v):.1f}). The γ_r of a DEM series depends on how long it was sheared (a "
            "relaxation not yet ended fits longer); `docs/dem.md` lists the strain of each stay. The "
            "±  of γ_r DEM is the fit's covariance on correlated bins (optimistic).",
        ]
    return "\n".join(out) + "\n"


def zero_crossing(x: np.ndarray, y: np.ndarray) -> float:
    """First x > 0 where y (positive before) reaches 0, linear between points; NaN if it does not."""
    idx = np.nonzero((x > 0) & (y <= 0))[0]
    if not idx.size:
        return float("nan")
    k = idx[0]
    if k == 0:
        return float(x[0])
    return float(x[k - 1] + (x[k] - x[k - 1]) * y[k - 1] / (y[k - 1] - y[k]))


def reversals(fabfits: dict) -> dict:
    """Per (mu_p, Q) reversed in the DEM: its series, and the model from the DEM's A at the reversal."""
    out = {}
    for k, d in load_transients(REVERSALS).items():
        if k not in fabfits:
            continue
        x = d["strain"]
        before = (x < 0) & (x > -0.5)  # the last half strain unit before the reversal
        A0 = np.array([[d[f"A{min(i, j)}{max(i, j)}"][before].mean() for j in (1, 2, 3)] for i in (1, 2, 3)])
        A0 /= np.trace(A0)
        after = x > 0
        xs = np.concatenate([[0.0], x[after]])
        f, shape = fabfits[k]["fit"], fabfits[k]["nadler"]
        row = {"strain": x, "dem_A12": d["A12"], "dem_mu": d["mu"], "A0": A0, "model_strain": xs}
        for name, (lam, psi) in (("refit", (f.lam, f.psi)), ("nadler", (shape.lam, shape.psi))):
            A = model_transient(lam, psi, xs, A0=A0, sign=-1.0)
            row[f"{name}_A12"] = A[:, 0, 1]
            row[f"{name}_gamma0"] = zero_crossing(xs, A[:, 0, 1])
        row["dem_gamma0"] = zero_crossing(x, d["A12"])
        row["dem_mu_before"] = float(d["mu"][before].mean())
        row["dem_mu_after"] = float(d["mu"][x > x.max() - 1.0].mean())
        row["dem_mu_min"] = float(np.min(np.abs(d["mu"][after])))
        out[k] = row
    return out


def reversal_chart(rv: dict, fig_dir: Path) -> Path:
    plt, colours = _series_chart_setup(rv)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for col, mu_p in enumerate((0.0, 0.5)):
        for (mp, Q), r in sorted(rv.items()):
            if mp != mu_p:
                continue
            c = colours[Q]
            _dem_against_models(
                axes[0, col],
                r["strain"],
                r["dem_A12"],
                r["model_strain"],
                r["refit_A12"],
                r["nadler_A12"],
                c,
                Q,
            )
            axes[1, col].plot(r["strain"], r["dem_mu"], "o-", ms=2.5, lw=0.6, color=c, label=f"Q = {Q:g}")
        axes[0, col].axhline(0.0, color="0.6", lw=0.6)
        axes[1, col].axhline(0.0, color="0.6", lw=0.6)
        axes[0, col].set(ylabel="A12", title=f"μ_p = {mu_p:g}")
        axes[1, col].set(xlabel="shear strain from the reversal (I* = 0.1)", ylabel="μ = T12/|T22| (DEM)")
        axes[0, col].legend(fontsize=7)
        axes[1, col].legend(fontsize=7)
    fig.suptitle(REVERSAL_TITLE, fontsize=9)
    return save_figure(fig, fig_dir / "calibration_reversal.png")


def reversal_markdown(rv: dict, fig: Path | None) -> str:
    out = [_filled("calibration_reversal.md")]
    for (mu_p, Q), r in sorted(rv.items()):
        end = float(r["strain"].max())
        g0 = " | ".join(
            f"{r[k]:.2f}" if math.isfinite(r[k]) else f"> {end:.1f}"
            for k in ("dem_gamma0", "refit_gamma0", "nadler_gamma0")
        )
        out.append(
            f"| {mu_p:g} | {Q:g} | {g0} | "
            f"{r['dem_mu_before']:.3f} | {r['dem_mu_min']:.3f} | {r['dem_mu_after']:.3f} |"
        )
    if fig is not None:
        out += ["", f"![DEM shear reversal against Nadler's equation](figures/{fig.name})"]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- transient fit (section 8)

TF_REVERSAL_STRAIN = 11.0  # the 0-D reversal: shear from the isotropic fabric to this strain (the DEM stay's)
TF_AFTER = 15.0  # then this strain reversed
TF_CHANNEL_T = (6.0, 12.0)  # the 1-D channel: walls reversed at t = 6, end t = 12 (strain 2t)
TF_XLABEL = "shear strain γ from the isotropic start (I* = 0.1)"
TF_TITLE = (
    "From the isotropic start: DEM (dots); fitted to steady states and transient together, "
    "(λ, ψ, k) (line) and (λ, ψ) (dotted)"
)


def _gamma95(lam: float, psi: float, k: float = 1.0) -> float:
    """Strain to 95 % of A11's change from 1/3 to its steady value under k RHS_Nadler (Nadler's / k)."""
    from granular_fem.calibration.transient_fit import strain_to_fraction

    grid = np.arange(0.01, 40.0, 0.01)
    a11 = model_transient(lam, psi, grid)[:, 0, 0]
    return strain_to_fraction(grid, a11, 1.0 / 3.0, simple_shear_fabric(lam, psi)[0, 0]) / k


def _after_reversal(strain: np.ndarray, r: np.ndarray, s_rev: float) -> dict:
    """r before the reversal, its extremes after it (and where), the strain to within 1 % of the end."""
    before, after = strain < s_rev - 1e-9, strain > s_rev + 1e-9
    s, ra = strain[after] - s_rev, r[after]
    far = np.nonzero(np.abs(ra - ra[-1]) > 0.01 * abs(ra[-1]))[0]
    return {
        "before": float(r[before][-1]),
        "min": float(ra.min()),
        "dip": float(r[before][-1] - ra.min()),
        "at": float(s[int(np.argmin(ra))]),
        "max": float(ra.max()),
        "max_at": float(s[int(np.argmax(ra))]),
        "recover": float(s[far[-1] + 1]) if far.size and far[-1] + 1 < s.size else float(s[0]),
        "end": float(ra[-1]),
    }


def _reversal_0d(law, fabric) -> dict:
    """The 0-D reversal at I ≈ 0.1 under T22 = -1 from the isotropic fabric (granular_fem.homogeneous)."""
    from granular_fem.homogeneous import HomogeneousConfig, ShearReversal, run_homogeneous

    gd = 0.1 * math.sqrt(1.0 / law.rho_s) / law.d_g
    cfg = HomogeneousConfig(
        law,
        fabric,
        ShearReversal(gd, reversal_strain=TF_REVERSAL_STRAIN, dim=3),
        t_end=(TF_REVERSAL_STRAIN + TF_AFTER) / gd,
        dt=0.01 / gd,
        wall_pressure=1.0,
    )
    out = run_homogeneous(cfg)
    return _after_reversal(out.strain, np.abs(out.T[:, 0, 1]), TF_REVERSAL_STRAIN)


def _reversal_channel(fabric, mode: str = "field", n_cells: int = 40) -> dict:
    """The 1-D channel (thesis Table 3.2 law, r_g = 0.5) reversed (granular_fem.channel1d)."""
    from granular_fem.channel1d import ChannelConfig, run_channel, thesis_channel_law

    law, _ = thesis_channel_law(0.5, "unit")
    t_rev, t_end = TF_CHANNEL_T
    cfg = ChannelConfig(
        law,
        fabric,
        t_end=t_end,
        t_reversal=t_rev,
        reversal_mode=mode,
        n_cells=n_cells,
        n_output=1201,
    )
    res = run_channel(cfg)
    row = _after_reversal(res.strain, res.wall_stress_ratio, float(np.interp(t_rev, res.t, res.strain)))
    row["start_min"], row["start_at"] = res.minimum_wall_stress()
    return row


def transient_fit_markdown(res: dict, fig_dir: Path | None) -> str:
    """Section 8: λ, ψ (and k) fitted to the steady fabrics and the start-up transients; what k changes."""
    from granular_fem.calibration.transient_fit import (
        fit_transient_parameters,
        load_dem_transients,
        transient_fabric,
    )
    from granular_fem.calibration.transient_fit import strain_to_fraction as _strain_to_fraction
    from granular_fem.fabric import RateFactorFabric

    groups, fabfits, series = res["groups"], res["fabric"], load_transients()
    fits, sig, ratios, steady_from = {}, [], [], set()
    for key, tr in load_dem_transients().items():
        if key not in groups or key not in fabfits:
            continue
        ss = groups[key]
        fits[key] = {
            "two": fit_transient_parameters(ss, [tr], rate_factor=False),
            "three": fit_transient_parameters(ss, [tr], rate_factor=True),
            "tr": tr,
            "state": min(ss, key=lambda s: abs(s.I - 0.1)),
        }
        d = series[key]
        late = d["strain"] >= tr.strain[-1] + 1e-9
        sig += list(tr.sigma)
        st = fits[key]["state"]
        ratios += [
            tr.sigma[n] / math.sqrt(late.sum()) / st.stderr(c) for n, c in enumerate(("A11", "A12", "A22"))
        ]
        steady_from.add(float(d["strain"][late][0] - 0.125))
    fit_rows, tau_rows, dAIC = [], [], []
    for (mu_p, Q), f in sorted(fits.items()):
        two, three = f["two"], f["three"]
        e2, e3 = two.stderr, three.stderr
        dAIC.append(three.aic - two.aic)
        fit_rows.append(
            f"| {mu_p:g} | {Q:g} | {two.n_data} | {_pm(two.lam, e2[0])} | {_pm(two.psi, e2[1])} | "
            f"{two.chi2:.0f} | {two.chi2 / two.dof:.1f} | {two.aic:.0f} | {two.bic:.0f} | "
            f"{_pm(three.lam, e3[0])} | {_pm(three.psi, e3[1])} | {_pm(three.k, e3[2])} | "
            f"{three.chi2:.0f} ({three.chi2_steady:.0f} + {three.chi2_transient:.0f}) | "
            f"{three.chi2 / three.dof:.1f} | {three.aic:.0f} | {three.bic:.0f} | "
            f"{three.aic - two.aic:+.0f} | {three.bic - two.bic:+.0f} |"
        )
        d, shape, refit = series[(mu_p, Q)], fabfits[(mu_p, Q)]["nadler"], fabfits[(mu_p, Q)]["fit"]
        g_dem = _strain_to_fraction(d["strain"], d["A11"], 1.0 / 3.0, float(f["state"].A[0, 0]))
        g = [
            _gamma95(shape.lam, shape.psi),
            _gamma95(refit.lam, refit.psi),
            _gamma95(two.lam, two.psi),
            _gamma95(three.lam, three.psi, three.k),
        ]
        f["gamma95"] = (g_dem, *g)
        tau_rows.append(
            f"| {mu_p:g} | {Q:g} | {g_dem:.2f} | "
            + " | ".join(f"{v:.2f}" for v in g)
            + f" | {g_dem / g[3]:.2f} |"
        )
    ks = {k: f["three"].k for k, f in fits.items()}
    slow = sorted(k for k, v in ks.items() if v < 1.0)
    fast = sorted(set(ks) - set(slow))
    dBIC = [f["three"].bic - f["two"].bic for f in fits.values()]
    dlam = max(abs(f["three"].lam - f["two"].lam) for f in fits.values())
    dpsi = max(abs(f["three"].psi - f["two"].psi) / f["two"].psi for f in fits.values())
    c3 = [f["three"].chi2 / f["three"].dof for f in fits.values()]
    fit_verdict = (
        f"The rate factor pays by AIC for {sum(a < -2 for a in dAIC)} of {len(dAIC)} series "
        f"(ΔAIC {max(dAIC):+.0f} to {min(dAIC):+.0f}) and by BIC for {sum(b < -2 for b in dBIC)}. "
        f"k < 1 (the DEM slower than the equation with the same steady state) for {len(slow)} series, k = "
        f"{min(ks[k] for k in slow):.2f}–{max(ks[k] for k in slow):.2f}; k > 1 for "
        + (", ".join(f"μ_p = {m:g}, Q = {q:g} (k = {ks[(m, q)]:.2f})" for m, q in fast) or "none")
        + f". Adding k moves λ by at most {dlam:.3f} and ψ by at most {100 * dpsi:.0f} %. With k, χ²/dof is "
        f"{min(c3):.1f}–{max(c3):.1f}: the DEM's transient differs from the equation's in shape as well as "
        "in speed, and the steady part alone is already χ²/dof ≫ 1 (section 2)."
    )
    rv_rows, g0, g0_q = [], [], []
    for (mu_p, Q), r in sorted(reversals(fabfits).items()):
        if (mu_p, Q) not in fits:
            continue
        m = fits[(mu_p, Q)]["three"].model()
        A = transient_fabric(m, r["model_strain"], r["A0"], -1.0)
        end = float(r["strain"].max())
        cells = [r["dem_gamma0"], r["refit_gamma0"], zero_crossing(r["model_strain"], A[:, 0, 1])]
        g0.append(tuple(v if math.isfinite(v) else end for v in cells))  # not reached: the run's end
        g0_q.append(Q)
        rv_rows.append(
            f"| {mu_p:g} | {Q:g} | "
            + " | ".join(f"{v:.2f}" if math.isfinite(v) else f"> {end:.1f}" for v in cells)
            + " |"
        )
    zero_d = [
        "| μ_p | Q | r before: Nadler / refit / fit (λ, ψ, k) | greatest r after | its strain "
        "| least r after | its strain | recover |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (mu_p, Q), f in sorted(fits.items()):
        if (mu_p, False) not in res["cal_ok"]:
            continue
        shapes = res["cal_ok"][(mu_p, False)][1]
        r_g = min(shapes, key=lambda x: abs(x - (Q - 1) / (Q + 1)))
        shape, refit = fabfits[(mu_p, Q)]["nadler"], fabfits[(mu_p, Q)]["fit"]
        models = (
            RateFactorFabric(shape.lam, shape.psi),
            RateFactorFabric(refit.lam, refit.psi),
            f["three"].model(),
        )
        rr = [_reversal_0d(shapes[r_g].law, m) for m in models]
        f["zero_d"] = rr
        cols = (("before", 3), ("max", 3), ("max_at", 2), ("min", 3), ("at", 2), ("recover", 2))
        zero_d.append(
            f"| {mu_p:g} | {Q:g} | "
            + " | ".join(" / ".join(f"{x[c]:.{nd}f}" for x in rr) for c, nd in cols)
            + " |"
        )
    channel = [
        "| fabric model (channel, 2-D) | λ, ψ, k | reversal, cells | start-up: least r (strain) | r before "
        "| least r after (strain) | greatest r after (strain) | recover |",
        "|---|---|---|---|---|---|---|---|",
    ]
    shape05 = GrainShape(0.5)
    ch_models = [("Nadler λ(0.5), ψ(0.5)", RateFactorFabric(shape05.lam, shape05.psi))]
    ch_models += [
        (f"fit μ_p = {mu_p:g}, Q = 3", fits[(mu_p, 3.0)]["three"].model())
        for mu_p in (0.0, 0.5)
        if (mu_p, 3.0) in fits
    ]
    ch, walls = [], []
    runs = [(name, m, "field", 40) for name, m in ch_models] + [
        (name, m, "walls", 40) for name, m in ch_models
    ]
    runs.append((ch_models[0][0], ch_models[0][1], "walls", 20))
    for name, m, mode, n in runs:
        x = _reversal_channel(m, mode, n)
        (ch if mode == "field" else walls).append((name, m, x))
        channel.append(
            f"| {name} | {m.lam:.3f}, {m.psi:.3f}, {m.k:.3f} | {mode}, {n} | {x['start_min']:.3f} "
            f"({x['start_at']:.2f}) | {x['before']:.3f} | {x['min']:.3f} ({x['at']:.2f}) | "
            f"{x['max']:.3f} ({x['max_at']:.2f}) | {x['recover']:.2f} |"
        )
    z = [f["zero_d"] for f in fits.values() if "zero_d" in f]
    early = sum(d < g for d, _, g in g0)
    early_refit = sum(d < r for d, r, _ in g0)
    closer = sum(abs(d - g) < abs(d - r) for d, r, g in g0)
    late_q = ", ".join(f"{q:g}" for q in sorted({q for (d, r, _), q in zip(g0, g0_q, strict=True) if d > r}))
    dip_f = [x["before"] - x["min"] for _, _, x in ch]
    early_q = ", ".join(f"{q:g}" for q in sorted({q for (d, _, g), q in zip(g0, g0_q, strict=True) if d < g}))

    def span(values, nd=2):
        return f"{min(values):.{nd}f}–{max(values):.{nd}f}"

    def ratio(values):
        return f"{min(values):.2f}–{max(values):.2f} (median {np.median(values):.2f})"

    zk = [f["three"].k for f in fits.values() if "zero_d" in f]
    starts = " to ".join(f"{x['start_at']:.2f}" for _, _, x in ch)
    dip_w = [x["before"] - x["min"] for _, _, x in walls[:-1]]
    ddip = max(abs(v - dip_w[0]) for v in dip_w)

    reversal_verdict = (
        f"**Verdict.** The DEM's A12 changes sign before the steady refit's in {early_refit} and before the "
        f"fitted model's in {early} of {len(g0)} reversals (the DEM turns later for Q = {late_q}); "
        f"the fitted γ₀ is the closer to the DEM's in {closer} of {len(g0)}. The k < 1 fitted to the "
        "start-up delays the model's turn, so one rate factor cannot make the equation align as slowly "
        f"as the DEM from the isotropic start and also turn as early as the DEM's Q = {early_q} grains "
        "do after a reversal. In the 0-D model r jumps at the reversal (with A12 still of the old shear's "
        "sign, the η-term's normal stress τ22 ∝ η N12 A12 changes sign, and with it the confined pressure "
        "p and |T12|), peaks and relaxes back while the grains turn through the flow direction. Against "
        "the steady refit (k = 1), "
        "the fitted (λ, ψ, k) puts the peak at "
        f"{ratio([x[2]['max_at'] / x[1]['max_at'] for x in z])} times the strain and lets r settle within "
        f"1 % after {ratio([x[2]['recover'] / x[1]['recover'] for x in z])} times the strain (shapes with "
        f"k < 1: {ratio([x[2]['recover'] / x[1]['recover'] for x, q in zip(z, zk, strict=True) if q < 1])}); "
        "the peak's height above r before is "
        f"{span([x[2]['max'] - x[2]['before'] for x in z], 3)} against "
        f"{span([x[1]['max'] - x[1]['before'] for x in z], 3)}. In the channel (r_g = 0.5, 2-D, the "
        "whole velocity field reversed, so the flow stays homogeneous) the fitted models against Nadler's "
        "λ(0.5), ψ(0.5): r jumps to "
        + ", ".join(f"{x['max']:.3f}" for _, _, x in ch)
        + ", then dips below r before by "
        + ", ".join(f"{x['before'] - x['min']:.3f} (at {x['at']:.2f})" for _, _, x in ch)
        + " and recovers within 1 % after "
        + ", ".join(f"{x['recover']:.2f}" for _, _, x in ch)
        + f" ({'; '.join(n for n, _, _ in ch)}): the dip changes by at most "
        f"{max(abs(v - dip_f[0]) for v in dip_f):.3f} and lasts about "
        f"{min(x['recover'] for _, _, x in ch[1:]) / ch[0][2]['recover']:.1f}–"
        f"{max(x['recover'] for _, _, x in ch[1:]) / ch[0][2]['recover']:.1f} times as long (k < 1 and "
        "the fits' smaller ψ together); the start-up's least r moves from strain "
        f"{starts}. "
        "Reversed by its walls instead, the channel's wall cells take the new shear first and the "
        "interior keeps the old one for a while: the dip right after the reversal is then a wall layer "
        "one cell thick (least r at strain "
        f"{walls[-1][2]['at']:.2f} with 20 cells, {walls[0][2]['at']:.2f} with 40, Nadler's fabric), "
        "a grid effect, not a property of the fabric model (the fitted models change that dip by at most "
        f"{ddip:.3f})."
    )
    text = _filled(
        "calibration_transient_fit.md",
        steady_from=", ".join(f"{v:g}" for v in sorted(steady_from)),
        sigma_range=f"{min(sig):.4f}–{max(sig):.4f}",
        bin_ratio=f"{min(ratios):.2f}–{max(ratios):.2f} (median {np.median(ratios):.2f})",
        fit_table="\n".join(fit_rows),
        fit_verdict=fit_verdict,
        tau_table="\n".join(tau_rows),
        reversal_table="\n".join(rv_rows),
        rev_strain=f"{TF_REVERSAL_STRAIN:g}",
        rev_after=f"{TF_AFTER:g}",
        ch_strain=f"{2 * TF_CHANNEL_T[0]:g}",
        zero_d_table="\n".join(zero_d),
        channel_table="\n".join(channel),
        reversal_verdict=reversal_verdict,
    )
    out = [text]
    if fig_dir is not None:
        plt, colours = _series_chart_setup(fits)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
        for (mp, Q), f in sorted(fits.items()):
            d = series[(mp, Q)]
            x = np.linspace(0.01, float(d["strain"].max()), 300)
            a3 = transient_fabric(f["three"].model(), x)[:, 0, 0]
            a2 = model_transient(f["two"].lam, f["two"].psi, x)[:, 0, 0]
            _dem_against_models(axes[int(mp > 0.0)], d["strain"], d["A11"], x, a3, a2, colours[Q], Q)
        for ax, mu_p in zip(axes, (0.0, 0.5), strict=True):
            ax.set(xlabel=TF_XLABEL, ylabel="A11", title=f"μ_p = {mu_p:g}")
            ax.legend(fontsize=7, loc="lower right")
        fig.suptitle(TF_TITLE, fontsize=9)
        path = save_figure(fig, fig_dir / "calibration_transient_fit.png")
        out += ["", f"![DEM fabric transient against the fitted equations](figures/{path.name})"]
    return "\n".join(out) + "\n"


def _fabric_verdict(rows) -> str:
    """A verdict on Nadler's correlations, from the numbers of the fabric table."""
    lines = ["**Are Nadler's correlations right for these grains?** (from the table above)"]
    for mu_p in sorted({r[0] for r in rows}):
        sel = [r for r in rows if r[0] == mu_p]
        chi = [v["chi2_nadler"] / v["n"] for _, _, _, _, v, *_ in sel]
        dth = [thn - np.mean(th) for *_, thn, Sn, th, S in sel]
        dS = [Sn - np.mean(S) for *_, thn, Sn, th, S in sel]
        bound = sum(f.at_bound for _, _, _, f, *_ in sel)
        lam_ok = sum((not f.at_bound) and abs(f.lam - sh.lam) < 2 * f.stderr[0] for _, _, sh, f, *_ in sel)
        psi_ok = sum(abs(f.psi - sh.psi) < 2 * f.stderr[1] for _, _, sh, f, *_ in sel)
        ratio = [f.psi / sh.psi for _, _, sh, f, *_ in sel]
        refit = [f.chi2 / f.dof for _, _, _, f, *_ in sel if f.dof > 0]
        n = len(sel)
        lines.append(
            f"- μ_p = {mu_p:g} ({n} shapes): Nadler's λ(r_g), "
            f"ψ(r_g) give χ²/n = {min(chi):.0f}–{max(chi):.0f} "
            "against the DEM fabric "
            f"({'consistent' if max(chi) < 4 else 'not consistent'} with it within the "
            f"errors); the predicted alignment angle differs by {min(dth):+.1f}° to {max(dth):+.1f}° "
            f"({'smaller' if max(dth) < 0 else 'larger' if min(dth) > 0 else 'mixed'} "
            "than the DEM's) and the "
            f"order parameter by {min(dS):+.2f} to {max(dS):+.2f}. "
            "The refit puts λ within 2 SE of Nadler's for "
            f"{lam_ok} of {n} shapes"
            + (f" and at the bound λ = 1 for {bound}" if bound else "")
            + f"; ψ within 2 SE for {psi_ok} of {n}, ψ_refit/ψ_Nadler = {min(ratio):.2f}–{max(ratio):.2f}. "
            f"Even the refit leaves χ²/dof = {min(refit):.1f}–{max(refit):.1f}."
            if refit
            else ""
        )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- laws with N1

N1_LABELS = {"thesis": "thesis (ν = 0)", "nu": "ν A^dev", "work_free": "work-free", "potential": "potential"}


def n1_laws_markdown(cal: dict) -> str:
    """Section 7: the thesis, ν, work-free and potential laws fitted per shape, their criteria and default."""
    yes = {True: "yes", False: "no", None: "–"}
    table = [
        "| μ_p | r_g | law | fitted | φ | η | ν | cost (2.34) | C_σ | χ²/dof | AIC | BIC | N1 in 2σ | "
        "admissible | monotone (states) | well-posed (states) | well-posed (reachable) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    totals_rows = [
        "| μ_p | law | fitted | Σ C_σ | k | n | AIC | BIC | ΔAIC vs thesis | N1 in 2σ | admissible | "
        "well-posed (states) | reachable |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    verdicts = []
    for mu_p in sorted({k[0] for k in cal}):
        friction, shapes, _, _ = cal[(mu_p, False)]
        results = compare_n1_laws([s for sf in shapes.values() for s in sf.states], friction)
        for r_g in sorted({r for fits in results.values() for r in fits}):
            for (name, constraint), fits in results.items():
                f, law = fits[r_g], f"| {mu_p:g} | {r_g:.3f} | {N1_LABELS[name]} | {constraint} |"
                if f is None:  # no well-posed fit: said in the totals
                    continue
                ok, total = f.reachable if f.reachable is not None else (0, 0)
                table.append(
                    f"{law} {f.phi:.3f} | {f.eta:+.3f} | {f.nu:+.3f} | {f.cost:.4f} | {f.objective:.1f} | "
                    f"{f.reduced_chi2:.1f} | {f.aic:.1f} | {f.bic:.1f} | {f.n1_within}/{len(f.states)} | "
                    f"{yes[f.admissible]} | {yes[f.monotone_states]} | {yes[f.well_posed_states]} | "
                    f"{yes[f.well_posed_reachable]} ({ok}/{total}) |"
                )
        totals = law_totals(results)
        thesis = totals[("thesis", "admissible")]
        for (name, constraint), t in totals.items():
            if not t.complete:
                missing = sum(f is None for f in results[(name, constraint)].values())
                totals_rows.append(
                    f"| {mu_p:g} | {N1_LABELS[name]} | {constraint} |"
                    + " – |" * 8
                    + f" no well-posed fit for {missing} of {len(results[(name, constraint)])} shapes | – |"
                )
                continue
            totals_rows.append(
                f"| {mu_p:g} | {N1_LABELS[name]} | {constraint} | {t.objective:.1f} | {t.k} | {t.n_data} | "
                f"{t.aic:.1f} | {t.bic:.1f} | {t.aic - thesis.aic:+.1f} | {t.n1_within}/{t.n_states} | "
                f"{yes[t.admissible]} | {yes[t.well_posed_states and t.complete]} | "
                f"{t.reachable[0]}/{t.reachable[1]} |"
            )
        best = default_law(totals)
        chosen = totals[best]
        ranked = [
            f"{N1_LABELS[t.variant[0]]} ({t.variant[1]}): Σ C_σ {thesis.objective:.0f} → "
            f"{t.objective:.0f} for {t.k - thesis.k} more parameters (ΔAIC {t.aic - thesis.aic:+.0f}, "
            f"N1 in 2σ at {t.n1_within} of {t.n_states} states, "
            + ("well-posed at every calibration state" if t.well_posed_states else "ill-posed at some")
            + ")"
            for t in totals.values()
            if t.variant[0] != "thesis" and t.complete
        ]
        if best == ("thesis", "admissible"):
            head = (
                f"**μ_p = {mu_p:g}: the default stays the thesis law**: no admissible N1 law that is "
                "well-posed at every calibration state beats it by AIC"
                + (
                    ""
                    if thesis.well_posed_states
                    else " (the thesis law itself is ill-posed at some of them)"
                )
                + ". "
            )
        else:
            head = (
                f"**μ_p = {mu_p:g}: default {N1_LABELS[best[0]]} ({best[1]})**, AIC {chosen.aic:.0f} "
                f"against the thesis law's {thesis.aic:.0f}; well-posed along the reachable fabrics in "
                f"{chosen.reachable[0]} of {chosen.reachable[1]} checks (the thesis law: "
                f"{thesis.reachable[0]} of {thesis.reachable[1]}). "
            )
        verdicts.append(head + "What ν buys: " + "; ".join(ranked) + ".")
    return (
        _filled(
            "calibration_n1_laws.md",
            n1_table="\n".join(table),
            n1_totals="\n".join(totals_rows),
            n1_verdict="\n\n".join(verdicts),
        )
        + "\n"
    )


# ----------------------------------------------------------------------------- 2-D calibration (section 9)


def calibration_2d_markdown() -> str:
    """Section 9: the 2-D law fitted to the 2-D DEM data (tables from calibration_report_2d.section)."""
    from calibration_report_2d import MARK, section

    from granular_fem.calibration_2d import load_dem_2d

    tables, _ = section(load_dem_2d())
    head = (TEMPLATES / "calibration_2d_head.md").read_text()
    tail = (TEMPLATES / "calibration_2d_tail.md").read_text()
    return head.rstrip("\n") + f"\n\n<!-- {MARK}:begin -->\n" + tables + f"\n<!-- {MARK}:end -->\n\n" + tail


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--print", action="store_true", help="print the page, write nothing")
    ap.add_argument("--n-boot", type=int, default=N_BOOT)
    args = ap.parse_args(argv)
    res = build(args.n_boot)
    figs = [
        FIG_DIR / n
        for n in (
            "calibration_mu_I.png",
            "calibration_fabric.png",
            "calibration_lambda_psi.png",
            "calibration_phi_eta.png",
        )
    ]
    tr = transients(res["fabric"])
    tr_fig = FIG_DIR / "calibration_fabric_transient.png" if tr else None
    if not args.print:
        cal_for_chart = {k: v for k, v in res["cal_ok"].items()}
        figs = charts(res["groups"], res["mu"], res["fabric"], cal_for_chart, FIG_DIR)
        if tr:
            tr_fig = transient_chart(tr, FIG_DIR)
    rv = reversals(res["fabric"])
    rv_fig = FIG_DIR / "calibration_reversal.png" if rv else None
    if rv and not args.print:
        rv_fig = reversal_chart(rv, FIG_DIR)
    text = (
        markdown(res, figs)
        + ("\n" + transient_markdown(tr, tr_fig) if tr else "")
        + ("\n" + reversal_markdown(rv, rv_fig) if rv else "")
        + "\n"
        + n1_laws_markdown(res["cal_ok"])
        + ("\n" + transient_fit_markdown(res, None if args.print else FIG_DIR))
        + "\n"
        + calibration_2d_markdown()
    )
    if args.print:
        print(text)
    else:
        DOC.write_text(text)
        print("wrote", DOC, "and", ", ".join(p.name for p in figs))
    return 0


if __name__ == "__main__":
    sys.exit(main())

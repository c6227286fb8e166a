"""The 2-D calibration section of docs/calibration.md, written from granular_fem/data/dem_yade_clumps2d.csv.

    .venv/bin/python benchmarks/dem/calibration_report_2d.py           # rewrites the section (markers)
    .venv/bin/python benchmarks/dem/calibration_report_2d.py --print   # prints it and the parameter sets

Every number comes from granular_fem.calibration_2d (nothing typed by hand): μ(I) of the
disks per interparticle friction, φ and η (ν = η) of the thesis's 2-D law per rod shape at
Nadler's steady fabric and at the DEM's fabric, constrained to the exact 2-D dissipation
region and unconstrained, the per-state residuals in standard errors, and the comparison
with Trulsson's DEM point (thesis Table 3.1) of the thesis's Table 3.2 law and of ours.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
DOC = REPO / "docs" / "calibration.md"
MARK = "calibration2d"


def _pm(v: float, e: float, nd: int = 3) -> str:
    return f"{v:.{nd}f} ± {e:.{nd}f}" if math.isfinite(e) else f"{v:.{nd}f}"


def section(states) -> tuple[str, dict]:
    """The Markdown of the section and the parameter sets {mu_p: {"friction", "shapes"}}."""
    from granular_fem.calibration_2d import calibrate_2d, canonical, products, trulsson_comparison
    from granular_fem.friction import ConstantFriction
    from granular_fem.parameters import THESIS_ETA, THESIS_MU_S, THESIS_PHI_LIBRARY
    from granular_fem.stress import StressLaw

    frictions = sorted({s.mu_p for s in states})
    cals = {
        (mu_p, m): calibrate_2d(states, mu_p, measured_fabric=m) for mu_p in frictions for m in (False, True)
    }
    out = [
        "μ(I) of the disks (r_g = 0, α = 0.4 fixed, weighted by the block errors):",
        "",
        "| μ_p | μ_s | μ_1 | χ²/dof | states |",
        "|---|---|---|---|---|",
    ]
    for mu_p in frictions:
        f = cals[(mu_p, False)].mu_fit
        se = np.sqrt(np.diag(f.covariance))
        out.append(
            f"| {mu_p:g} | {_pm(f.mu_s, se[0])} | {_pm(f.mu_1, se[1])} | "
            f"{f.chi2 / f.dof if f.dof > 0 else float('nan'):.2f} | {len(f.I)} |"
        )
    out += [
        "",
        "The 2-D law per shape, cost (2.34) without T33, weighted by the block errors. The data fix "
        "φ(1+η) and φν only (`granular_fem.calibration_2d`); the calibrated set is the point η = 0 of "
        "that line, φ = φ(1+η), ν = φν/φ(1+η), fitted inside the exact 2-D dissipation region "
        "1 + η ≥ |ν|/√2 (at η = 0: |ν| ≤ √2). φ in library units (φ_thesis = √2 φ). ± from the "
        "fit's linearised covariance (DEM errors propagated; optimistic where χ²/dof ≫ 1). "
        '"ν = η" is the thesis\'s form (eq. 3.11) fitted the same way (η ≥ −(2 − √2) = −0.586 for '
        "dissipation; the fit's box is η ≤ 5).",
        "",
        "| μ_p | fabric | r_g | φ(1+η) | φν | φ (η = 0) | ν (η = 0) | cost | χ²/dof | constraint active "
        "| ν = η: φ, η | ν = η: cost | ν = η: χ²/dof |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (mu_p, m), cal in cals.items():
        for r_g, fit in cal.fits.items():
            p1, p2, C = products(fit)
            phi, _, nu = canonical(fit)
            g = np.array([-p2 / p1**2, 1.0 / p1])
            nu_se = float(np.sqrt(g @ C @ g))
            th = cal.thesis_form[r_g]
            active = not math.isclose(fit.cost, cal.unconstrained[r_g].cost, rel_tol=1e-6, abs_tol=1e-12)
            out.append(
                f"| {mu_p:g} | {'DEM' if m else 'Nadler'} | {r_g:g} | {_pm(p1, math.sqrt(C[0, 0]))} | "
                f"{_pm(p2, math.sqrt(C[1, 1]))} | {phi:.3f} | {_pm(nu, nu_se)} | {fit.cost:.4f} | "
                f"{fit.reduced_chi2:.1f} | {'yes' if active else 'no'} | {th.phi:.3f}, {th.eta:.3f}"
                f"{' (at bound)' if th.at_bound else ''} | {th.cost:.4f} | {th.reduced_chi2:.1f} |"
            )
    out += [
        "",
        "Per state (Nadler's fabric, the calibrated law): model − DEM of μ = T12/|T22| and of "
        "N1/P = T11 + 1, "
        "and the same in block standard errors (z).",
        "",
        "| μ_p | r_g | I | μ DEM | μ model | z(μ) | N1/P DEM | N1/P model | z(N1) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for mu_p in frictions:
        cal = cals[(mu_p, False)]
        for r_g, fit in cal.fits.items():
            group = [s for s in states if s.mu_p == mu_p and float(s.r_g) == r_g]  # the fit's order
            for s, T in zip(group, fit.model, strict=True):
                z12 = (T[0, 1] - s.T12) / s.stderr("T12")
                z11 = (T[0, 0] - s.T11) / s.stderr("T11")
                out.append(
                    f"| {mu_p:g} | {r_g:g} | {s.I:.4f} | {s.T12:.3f} | {T[0, 1]:.3f} | {z12:+.1f} | "
                    f"{s.T11 + 1:+.3f} | {T[0, 0] + 1:+.3f} | {z11:+.1f} |"
                )
    thesis = StressLaw.thesis_2d(ConstantFriction(THESIS_MU_S), THESIS_PHI_LIBRARY, THESIS_ETA)
    rows = [("thesis Table 3.2 (φ = 2.836, η = ν = −0.26, μ = 0.4)", trulsson_comparison(thesis))]
    for mu_p in frictions:
        cal = cals[(mu_p, False)]
        if 0.5 in cal.fits:
            law = cal.law(0.5)
            I_low = min(s.I for s in states if s.mu_p == mu_p and s.r_g == 0.5)
            for I in (None, I_low):
                at = f"μ = μ_s = {cal.friction.mu_s:.3f}" if I is None else f"at I = {I:.3f}"
                rows.append((f"this calibration, μ_p = {mu_p:g} ({at})", trulsson_comparison(law, I=I)))
    for mu_p in (0.4, 0.5):
        dem = [s for s in states if s.r_g == 0.5 and s.mu_p == mu_p]
        if dem:
            low = min(dem, key=lambda s: s.I)
            name = f"this DEM, Q = 3, μ_p = {mu_p:g}, I = {low.I:.3f} (no law)"
            rows.append((name, {"T11": low.T11, "T12": low.T12, "T11_dem": -1.14, "T12_dem": -0.49}))
    out += [
        "",
        "At Trulsson's point (2-D ellipses, Q = 3, μ_p = 0.4, quasi-static; thesis Table 3.1: "
        "T11/|T22| = −1.14, |T12|/|T22| = 0.49), each law in simple shear at Nadler's steady fabric for "
        "r_g = 0.5, normalised by its own |T22|, quasi-static (μ = μ_s, the state's own regime, an "
        "extrapolation of the disks' μ(I)) and at the lowest DEM inertial number of r_g = 0.5; last "
        "rows: our DEM states themselves.",
        "",
        "| law | \\|T12\\|/\\|T22\\| | T11/\\|T22\\| | Trulsson \\|T12\\| | Trulsson T11 |",
        "|---|---|---|---|---|",
    ]
    for name, c in rows:
        out.append(
            f"| {name} | {abs(c['T12']):.3f} | {c['T11']:.3f} | {abs(c['T12_dem']):.2f} | "
            f"{c['T11_dem']:.2f} |"
        )
    params = {
        mu_p: {
            "friction": (
                cals[(mu_p, False)].friction.mu_s,
                cals[(mu_p, False)].friction.mu_1,
                cals[(mu_p, False)].friction.alpha,
            ),
            "shapes": cals[(mu_p, False)].parameters(),
        }
        for mu_p in frictions
    }
    return "\n".join(out), params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--print", action="store_true", help="print the section and the parameter sets only")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    from granular_fem.calibration_2d import load_dem_2d

    text, params = section(load_dem_2d())
    if args.print:
        print(text)
        for mu_p, p in params.items():
            print(f"mu_p = {mu_p:g}: friction (mu_s, mu_1, alpha) = {p['friction']!r}")
            print(f"  (phi, eta, nu) = {p['shapes']!r}")
        return 0
    doc = DOC.read_text()
    a, b = f"<!-- {MARK}:begin -->\n", f"<!-- {MARK}:end -->"
    if a not in doc or b not in doc:
        raise SystemExit(f"{DOC} has no {a.strip()} ... {b} markers")
    head, rest = doc.split(a, 1)
    DOC.write_text(head + a + text + "\n" + b + rest.split(b, 1)[1])
    print("wrote", DOC)
    return 0


if __name__ == "__main__":
    sys.exit(main())

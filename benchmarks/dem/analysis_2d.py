"""Steady-state averages of the 2-D Yade shear runs (run_cases_2d.py) and their CSV files.

    python3 benchmarks/dem/analysis_2d.py               # writes granular_fem/data/dem_yade_clumps2d*.csv
    python3 benchmarks/dem/analysis_2d.py --print       # print only
    python3 benchmarks/dem/analysis_2d.py --update-doc  # also the 2-D tables of docs/dem.md

The averages, standard errors and stationarity tests are analysis.py's (steady_state:
5 blocks of equal strain, mean ± std/sqrt(5) of the block values, a line through the block
values of mu, phi and A11 against strain, "stationary" when |slope| < t_95 slope_se for mu
and A11). shear_cell_2d.py writes its stresses already per length (2-D) and its solid
fraction as an area fraction, so those functions apply unchanged; what is 2-D here:

* the calibration CSV has dim = 2, no T33 and no A33, A13, A23 (granular_fem.calibration's
  schema for d = 2); A is renormalised to A11 + A22 = 1;
* the order parameter is the 2-D one, S = 2 lambda_1 - 1 (lambda_1 the larger eigenvalue of
  the in-plane A; analysis.py's S is the 3-D (3 lambda_1 - 1)/2);
* two checks of the planar constraint and of the torque balance per case: the largest
  |A33| (0 if the grains stay in the plane) and the window mean of (T12 - T21)/P (0 in a
  steady state without couple stresses).
"""

from __future__ import annotations

import argparse
import csv
import datetime
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import analysis  # noqa: E402
import run_cases  # noqa: E402
import run_cases_2d  # noqa: E402

DATA_DIR = analysis.DATA_DIR
DOC = analysis.DOC
CSV_NAME = "dem_yade_clumps2d.csv"
STATS_NAME = "dem_yade_clumps2d_stats.csv"
SCHEMA_2D = ("dim", "r_g", "aspect_ratio", "mu_p", "I", "T11", "T12", "T22", "A11", "A12", "A22")
SE_2D = ("I", "T11", "T12", "A11", "A12", "A22")
QUANTITIES_2D = ["I", "mu", "N1_over_P", "T11", "T12", "phi", "P", "A11", "A12", "A22", "theta_deg", "S2"]


def planar_checks(r: dict) -> None:
    """Add S2 (2-D order parameter), max |A33| and the stress asymmetry (T12 - T21)/P of the window."""
    d = Path(r["meta"]["case"]["out_dir"])
    s = analysis.load_samples(d / "samples.csv")
    keep = s["strain"] > r["meta"]["strain_window"][0] + 1e-9
    P = -(s["S22"] + s["K22"])[keep].mean()
    r["asym"] = float(((s["S12"] - s["S21"])[keep]).mean() / P)
    if "A_eig1" in r:
        r["S2"] = (2.0 * r["A_eig1"][0] - 1.0, 2.0 * r["A_eig1"][1])
        r["A33_max"] = float(np.nanmax(np.abs(s["A33"][keep])))
    else:
        r["A33_max"] = 0.0


def load_results(run_dir: Path) -> list[dict]:
    results = analysis.load_states(run_dir, run_cases_2d.production_cases(), run_cases.key)
    for r in results:
        planar_checks(r)
    return sorted(
        results, key=lambda r: (r["meta"]["case"]["mu_p"], r["meta"]["case"]["Q"], -r["meta"]["case"]["I"])
    )


def header(results: list[dict]) -> list[str]:
    c0, d0 = results[0]["meta"]["case"], results[0]["meta"]["done"]
    windows = "; ".join(
        f"Q={r['meta']['case']['Q']:g} mu_p={r['meta']['case']['mu_p']:g} I*={r['meta']['case']['I']:g}: "
        f"ladder strain {analysis.window_label(r, '-')}"
        for r in results
    )
    return [
        "# DEM reference data for the 2-D calibration, produced for granular_fem (not from a paper).",
        f"# Yade {d0['yade']} (Debian package yade), script benchmarks/dem/shear_cell_2d.py driven by "
        "benchmarks/dem/run_cases_2d.py, averaged by benchmarks/dem/analysis_2d.py (docs/dem.md, 2-D data)",
        "# 2-D simple shear v = gdot x2 e1 of a monolayer: grains = rigid clumps of spheres on one axis "
        f"in the x-y plane, blockedDOFs zXY, periodic cell of thickness {d0['thickness']:g} d; constant "
        "normal stress -T22 = P held by a controller on velGrad[1,1]; no gravity",
        f"# grains: tip-to-tip length Q d, centre spacing <= d/{1 / c0['spacing_max']:.0f}, Q = 1 single "
        f"spheres (disks); sizes scaled by a factor uniform in [{1 - c0['polydispersity']:g}, "
        f"{1 + c0['polydispersity']:g}]; mass and moment of inertia of 2-D laminae (area density 1); "
        "r_g = (Q-1)/(Q+1)",
        f"# N = {c0['n_clumps']} grains, seed {c0['seed']}; ladder per (Q, mu_p): I* = 0.1 from a random "
        "dilute packing, each lower I* continued from the final state above",
        f"# contact: Hertz-Mindlin, E* = {c0['E_star']:g} P/d, poisson {c0['poisson']:g}, restitution "
        f"{c0['e_n']:g}, Coulomb friction mu_p; dt = 0.1 of the binary contact time",
        "# 2-D stress = force per length (Yade's Love-Weber stress times the cell thickness, plus the "
        "kinetic stress over the cell area), normalised by |T22| (T22 = -1); I = gdot d_a sqrt(rho_2/P), "
        "d_a the area-equivalent diameter of the mean grain, rho_2 the mass per area; phi = area fraction",
        f"# steady state: samples every {c0['sample_strain']:g} strain past the transient, "
        f"{analysis.N_BLOCKS} blocks; *_se = standard error of the block means; trends and CPU in "
        f"{STATS_NAME}",
        f"# strain windows averaged: {windows}",
        f"# written {datetime.date.today().isoformat()}",
    ]


def _schema_row(r: dict) -> list:
    """One row of the calibration CSV: dim = 2, T/|T22|, A renormalised to A11 + A22 = 1, errors."""
    fmt, c = analysis._fmt, r["meta"]["case"]
    tr = r["A11"][0] + r["A22"][0] if c["Q"] > 1.0 else float("nan")
    fabric = [f"{r[a][0] / tr:.9f}" if c["Q"] > 1.0 else "" for a in ("A11", "A12", "A22")]
    values = [
        fmt(v) for v in ((c["Q"] - 1) / (c["Q"] + 1), c["Q"], c["mu_p"], r["I"][0], r["T11"][0], r["T12"][0])
    ]
    return [2, *values, "-1", *fabric, *(fmt(r[q][1]) if q in r else "" for q in SE_2D)]


def write_tables(results: list[dict], data_dir: Path = DATA_DIR) -> tuple[Path, Path]:
    """The calibration CSV (dim = 2 schema of granular_fem.calibration) and the stats CSV."""
    head = header(results)
    fmt = analysis._fmt
    main_path, stats_path = data_dir / CSV_NAME, data_dir / STATS_NAME
    with main_path.open("w", newline="") as fh:
        fh.write("\n".join(head) + "\n")
        first = [*SCHEMA_2D, *(f"{q}_se" for q in SE_2D)]
        csv.writer(fh, lineterminator="\n").writerows([first, *(_schema_row(r) for r in results)])
    meta = ["aspect_ratio", "r_g", "mu_p", "I_target", "n_grains", "n_members", "ladder_strain_from"]
    meta += ["ladder_strain_to", "n_samples", "cpu_s", "A33_max", "asym_T12_T21"]
    trends = [c for c in analysis.TREND_COLS]
    cols = meta + [f"{q}{sfx}" for q in QUANTITIES_2D for sfx in ("", "_se")] + trends + ["stationary"]
    note = (
        "# NOT in the calibration schema: means and standard errors (_se); slope_q = d/d(strain) of a line "
        "through the 5 block values, slope_q_se its standard error, drift_q = slope_q * window; stationary = "
        "|slope| < 3.18 slope_se for mu and A11; S2 = 2 lambda_1 - 1; A33_max = largest |A33| in the window "
        "(0: grains in the plane); asym_T12_T21 = window mean of (T12 - T21)/P"
    )
    with stats_path.open("w", newline="") as fh:
        fh.write("\n".join([*head[:8], note]) + "\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in results:
            c, d = r["meta"]["case"], r["meta"]["done"]
            off = r["meta"].get("ladder_offset", 0.0)
            g0, g1 = r["meta"]["strain_window"]
            row = [fmt(c["Q"]), fmt((c["Q"] - 1) / (c["Q"] + 1)), fmt(c["mu_p"]), fmt(c["I"])]
            row += [d["n_grains"], d["n_members"], fmt(off + g0), fmt(off + g1), r["meta"]["n_samples"]]
            row += [fmt(d["cpu_s"]), fmt(r["A33_max"]), fmt(r["asym"])]
            for q in QUANTITIES_2D:
                row += [fmt(r[q][0]), fmt(r[q][1])] if q in r else ["", ""]
            row += [fmt(r[q]) if q in r else "" for q in trends] + [int(r["stationary"])]
            w.writerow(row)
    return main_path, stats_path


def _pm(r: dict, q: str, nd: int = 3) -> str:
    return "–" if q not in r else f"{r[q][0]:.{nd}f} ± {r[q][1]:.{nd}f}"


def markdown(results: list[dict]) -> str:
    """The 2-D tables of docs/dem.md (value ± standard error): friction, then I* downwards, then Q."""
    pm = _pm
    rows = sorted(
        results, key=lambda r: tuple(s * r["meta"]["case"][k] for s, k in ((1, "mu_p"), (-1, "I"), (1, "Q")))
    )
    out = [
        "| μ_p | I* | Q | r_g | I | μ = T12/P | N1/P | φ (area) | window | dμ/dγ | dA11/dγ "
        "| steady | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["meta"]["case"]
        trend = " | ".join(
            f"{r[k]:+.3f} ± {r[k + '_se']:.3f}" if k in r else "–" for k in ("slope_mu", "slope_A11")
        )
        out.append(
            f"| {c['mu_p']:g} | {c['I']:g} | {c['Q']:g} | {(c['Q'] - 1) / (c['Q'] + 1):.1f} | "
            f"{pm(r, 'I', 4)} | "
            f"{pm(r, 'mu')} | {pm(r, 'N1_over_P')} | {pm(r, 'phi')} | {analysis.window_label(r)} | {trend} | "
            f"{'yes' if r['stationary'] else '**no**'} | {r['meta']['done']['cpu_s']:.0f} |"
        )
    fabric_head = "| μ_p | I* | Q | A11 | A12 | θ (deg) | S = 2λ1 − 1 | max \\|A33\\| | (T12 − T21)/P |"
    out.extend(["", fabric_head, "|" + "---|" * 9])
    for r in rows:
        c = r["meta"]["case"]
        fab = " | ".join(pm(r, q, nd) for q, nd in (("A11", 3), ("A12", 3), ("theta_deg", 1), ("S2", 3)))
        out.append(
            f"| {c['mu_p']:g} | {c['I']:g} | {c['Q']:g} | {fab if c['Q'] > 1 else '– | – | – | –'} | "
            f"{r['A33_max']:.0e} | {r['asym']:+.4f} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, default=run_cases_2d.RUN_DIR)
    ap.add_argument("--data-dir", type=Path, default=DATA_DIR)
    ap.add_argument("--print", action="store_true", help="print the Markdown tables only")
    ap.add_argument("--update-doc", action="store_true", help="rewrite the 2-D tables of docs/dem.md too")
    args = ap.parse_args(argv)
    results = load_results(args.run_dir)
    if not results:
        print("no finished case")
        return 1
    print(markdown(results))
    if args.print:
        return 0
    for p in write_tables(results, args.data_dir):
        print("wrote", p)
    if args.update_doc:
        DOC.write_text(analysis._replace_between(DOC.read_text(), "tables2d", markdown(results)))
        print("wrote", DOC)
    print(f"{len(results)} states, CPU {sum(r['meta']['done']['cpu_s'] for r in results):.0f} s")
    return 0 if all(math.isfinite(r["mu"][0]) for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())

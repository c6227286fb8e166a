"""Steady-state averages of the Yade shear runs and the DEM CSV files of granular_fem/data.

    python3 benchmarks/dem/analysis.py            # tables of the finished cases, written to granular_fem/data
    python3 benchmarks/dem/analysis.py --print    # print only

Per case, the samples of shear_cell.py past the transient are cut into consecutive
blocks of equal strain; every quantity is computed per block (ratios of the block
means) and reported as the mean over blocks with the standard error
std(block values, ddof=1)/sqrt(n_blocks). The stress is the contact (Love-Weber,
clump-centre branch vectors) plus the kinetic stress, compression negative.

Quantities (P = |T22|):  mu = T12/P, N1/P = (T11 - T22)/P, N2/P = (T22 - T33)/P,
phi (solid fraction, the union volume of each clump's spheres), I = gdot d_v sqrt(rho/P)
(d_v the volume-equivalent diameter), A = <p p> over the grains (p the clump's long
axis), its eigenvalues, the alignment angle theta = atan2(2 A12, A11 - A22)/2 of its
principal axis with the flow direction in the shear plane, and the order parameter
S = (3 lambda_1 - 1)/2 (largest eigenvalue of the nematic tensor (3 A - 1)/2).

Stationarity: the block values of mu, phi and A11 are fitted by a straight line
against strain; slope_q is its slope per unit strain, slope_q_se the slope's
standard error (from the scatter about the line, n_blocks - 2 degrees of
freedom) and drift_q = slope_q * window. A window counts as stationary when
|slope| < t slope_se for mu and A11, t the two-sided 95 % quantile of Student's t
with n_blocks - 2 degrees of freedom (3.18 for 5 blocks): no drift detectable; the
standard errors assume stationarity, so a detectable drift means they
understate the error.

Where one state (Q, mu_p, I) was reached by several cases (run_cases.LADDER's comment:
the generation-1 rungs, the stays at I* = 0.1, the generation-2 ladder), the tables keep
the window reached after the most strain (latest_states).

    python3 benchmarks/dem/analysis.py --update-doc   # also rewrites the tables of docs/dem.md
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
DATA_DIR = REPO / "granular_fem" / "data"
DOC = REPO / "docs" / "dem.md"
CSV_NAME = "dem_yade_clumps3d.csv"
STATS_NAME = "dem_yade_clumps3d_stats.csv"
TRANSIENTS_NAME = "dem_yade_clumps3d_transients.csv"
TRANSIENT_BIN = 0.25  # strain per row of the transients file
REVERSAL_NAME = "dem_yade_clumps3d_reversal.csv"
REVERSAL_BIN = 0.1  # strain per row of the reversal file
REVERSAL_BEFORE = 1.0  # strain of the stay before the reversal kept in the file
N_BLOCKS = 5
LADDER_TOP = 0.1  # the I* of the first rung and its stays (run_cases.LADDER[0])

# the calibration's schema (granular_fem.calibration, numpy and scipy only: no dolfinx)
sys.path.insert(0, str(REPO))
from granular_fem.calibration import DEM_CSV_COLUMNS as SCHEMA_COLS  # noqa: E402
from granular_fem.calibration import DEM_SE_COLUMNS as SE_COLS  # noqa: E402
from granular_fem.calibration import FABRIC_COLUMNS, fit_relaxation  # noqa: E402

QUANTITIES = [
    "I",
    "mu",
    "N1_over_P",
    "N2_over_P",
    "T11",
    "T12",
    "T33",
    "phi",
    "P",
    *FABRIC_COLUMNS,
    "A_eig1",
    "A_eig2",
    "A_eig3",
    "theta_deg",
    "S",
]


def load_samples(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a samples.csv written by shear_cell.py."""
    with open(path) as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    return {h: body[:, k] for k, h in enumerate(head)}


def _tensor(s: dict, prefix: str) -> np.ndarray:
    return np.stack([np.stack([s[f"{prefix}{i}{j}"] for j in (1, 2, 3)], -1) for i in (1, 2, 3)], -2)


def derived(T: np.ndarray, A: np.ndarray, phi: float, gdot: float, d_v: float, grains: bool) -> dict:
    """Every reported quantity from a (block-)mean stress T, fabric A and solid fraction."""
    P = -T[1, 1]
    out = {
        "P": P,
        "I": gdot * d_v / math.sqrt(P),
        "mu": T[0, 1] / P,
        "N1_over_P": (T[0, 0] - T[1, 1]) / P,
        "N2_over_P": (T[1, 1] - T[2, 2]) / P,
        "T11": T[0, 0] / P,
        "T12": T[0, 1] / P,
        "T33": T[2, 2] / P,
        "phi": phi,
    }
    if grains:
        A = 0.5 * (A + A.T)
        w = np.sort(np.linalg.eigvalsh(A))[::-1]
        out.update({f"A{i + 1}{j + 1}": A[i, j] for i, j in ((0, 0), (0, 1), (1, 1), (2, 2), (0, 2), (1, 2))})
        out.update(
            {
                "A_eig1": w[0],
                "A_eig2": w[1],
                "A_eig3": w[2],
                "theta_deg": 0.5 * math.degrees(math.atan2(2 * A[0, 1], A[0, 0] - A[1, 1])),
                "S": 1.5 * w[0] - 0.5,
            }
        )
    return out


def steady_state(case_dir: str | Path, n_blocks: int = N_BLOCKS) -> dict:
    """Block-averaged steady state of one finished case: {name: (mean, stderr)} plus metadata."""
    case_dir = Path(case_dir)
    case = json.loads((case_dir / "case.json").read_text())
    done = json.loads((case_dir / "done.json").read_text())
    s = load_samples(case_dir / "samples.csv")
    g0 = case["strain_transient"]
    keep = s["strain"] > g0 + 1e-9
    g1 = float(s["strain"][keep].max())
    T = _tensor(s, "S") + _tensor(s, "K")
    A = _tensor(s, "A")
    grains = case["Q"] > 1.0
    edges = np.linspace(g0, g1, n_blocks + 1)
    blocks = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = keep & (s["strain"] > a + 1e-9) & (s["strain"] <= b + 1e-9)
        blocks.append(
            derived(T[m].mean(0), A[m].mean(0), float(s["phi"][m].mean()), done["gdot"], done["d_v"], grains)
        )
    res = {}
    for q in blocks[0]:
        v = np.array([bl[q] for bl in blocks])
        res[q] = (float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))))
    # trend: a straight line through the block values against the block centres; the block
    # errors assume a stationary window, a slope significantly different from 0 says the state
    # was still evolving (see the module docstring)
    centres = 0.5 * (edges[:-1] + edges[1:])
    for q in ("mu", "phi", "A11"):
        if q in res:
            res.update(_trend(centres, np.array([bl[q] for bl in blocks]), q))
    t_crit = T_CRIT_95.get(n_blocks - 2, 2.0)
    res["stationary"] = all(
        abs(res[f"slope_{q}"]) < t_crit * res[f"slope_{q}_se"] for q in ("mu", "A11") if f"slope_{q}" in res
    )
    res["meta"] = {
        "case": case,
        "done": done,
        "strain_window": (g0, g1),
        "n_samples": int(keep.sum()),
        "n_blocks": n_blocks,
    }
    return res


# two-sided 95 % quantiles of Student's t for 1..8 degrees of freedom
T_CRIT_95 = {1: 12.71, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306}


def _trend(x: np.ndarray, y: np.ndarray, q: str) -> dict:
    """Slope of y against x with its standard error, and the drift over the window."""
    xc = x - x.mean()
    slope = float(np.sum(xc * y) / np.sum(xc * xc))
    resid = y - y.mean() - slope * xc
    se = float(np.sqrt(np.sum(resid**2) / (len(x) - 2) / np.sum(xc * xc))) if len(x) > 2 else float("nan")
    width = float(x[-1] - x[0]) * len(x) / (len(x) - 1)  # block centres span (n-1)/n of the window
    return {f"slope_{q}": slope, f"slope_{q}_se": se, f"drift_{q}": slope * width}


def latest_states(results: list[dict]) -> list[dict]:
    """Of several windows of one state (Q, mu_p, I*, N, seed), the one reached after the most strain.

    A state is reached by several cases: the generation-1 rung, the stays at I* = 0.1 and the
    generation-2 ladder (run_cases.LADDER's comment). The one whose window ends furthest along
    its ladder is the most relaxed; the others are kept in the run directory only.
    """
    best: dict[tuple, dict] = {}
    for r in results:
        c = r["meta"]["case"]
        k = (c["Q"], c["mu_p"], c["I"], c["n_clumps"], c["seed"])
        end = r["meta"].get("ladder_offset", 0.0) + r["meta"]["strain_window"][1]
        if k not in best or end > best[k][0]:
            best[k] = (end, r)
    return [r for _, r in best.values()]


def window_label(r: dict, sep: str = "–") -> str:
    """The averaged strain range, counted along the whole ladder of the state (to its first start)."""
    g0, g1 = r["meta"]["strain_window"]
    off = r["meta"].get("ladder_offset", 0.0)
    return f"{off + g0:.1f}{sep}{off + g1:.1f}"


def ladder_offset(case_dir: Path) -> float:
    """Strain sheared by the ancestors of a case before it started (its parents' totals)."""
    off = 0.0
    case = json.loads((case_dir / "case.json").read_text())
    while case.get("parent"):
        pdir = Path(case["parent"])
        case = json.loads((pdir / "case.json").read_text())
        off += case["strain_transient"] + case["strain_average"]
    return off


def finished_cases(run_dir: Path, keys: list[str]) -> list[Path]:
    return [run_dir / k for k in keys if (run_dir / k / "done.json").exists()]


def _fmt(v: float) -> str:
    return f"{v:.6g}"


TREND_COLS = [f"slope_{q}{sfx}" for q in ("mu", "phi", "A11") for sfx in ("", "_se")] + [
    f"drift_{q}" for q in ("mu", "phi", "A11")
]


def write_tables(results: list[dict], data_dir: Path = DATA_DIR) -> tuple[Path, Path, Path]:
    """The calibration CSV (granular_fem.calibration's schema), the full table with errors, the transients."""
    results = sorted(
        results, key=lambda r: (r["meta"]["case"]["mu_p"], r["meta"]["case"]["Q"], -r["meta"]["case"]["I"])
    )
    c0, d0 = results[0]["meta"]["case"], results[0]["meta"]["done"]
    windows = "; ".join(
        f"Q={r['meta']['case']['Q']:g} mu_p={r['meta']['case']['mu_p']:g} I*={r['meta']['case']['I']:g}: "
        f"gamma {r['meta']['strain_window'][0]:.2f}-{r['meta']['strain_window'][1]:.2f}"
        + (
            f" (from {r['meta']['case']['parent'].rsplit('/', 1)[-1]}; ladder strain {window_label(r, '-')})"
            if r["meta"]["case"].get("parent")
            else ""
        )
        for r in results
    )
    header = [
        "# DEM reference data for the steady 3-D calibration, produced for granular_fem (not from a paper).",
        f"# Yade {d0['yade']} (Debian package yade), script benchmarks/dem/shear_cell.py driven by "
        "benchmarks/dem/run_cases.py, averaged by benchmarks/dem/analysis.py",
        "# 3-D simple shear v = gdot x2 e1 in a periodic cell (O.cell.velGrad), constant normal stress "
        "-T22 = P held by a controller on velGrad[1,1]; no gravity",
        f"# grains: clumps of overlapping spheres (diameter d) on a line, tip-to-tip length Q d, centre "
        f"spacing <= d/{1 / c0['spacing_max']:.0f}, approximating spherocylinders; r_g = (Q-1)/(Q+1); "
        f"Q = 1 is single spheres",
        f"# N = {c0['n_clumps']} grains per case; seed {c0['seed']} (one seed per (Q, mu_p) ladder: the "
        "highest I starts from a random dilute packing, each lower I continues from the final state above; "
        "the strain window of each state, counted along its ladder, is listed below)",
        f"# contact: Hertz-Mindlin (Ip2_FrictMat_FrictMat_MindlinPhys, Law2_ScGeom_MindlinPhys_Mindlin), "
        f"pair modulus E* = {c0['E_star']:g} P (overlap ~1e-3 d at a force P d^2), "
        f"poisson {c0['poisson']:g}, "
        f"viscous damping for restitution e_n = e_s = {c0['e_n']:g}, Coulomb friction mu_p (0 = frictionless "
        "as Nagy et al. 2017); NewtonIntegrator(damping=0); dt = 0.1 of the binary contact time",
        "# I = gdot d_v sqrt(rho/P), d_v the volume-equivalent diameter of the grain; stresses = contact "
        "(Love-Weber, clump-centre branches) + kinetic, normalised by |T22| (T22 = -1)",
        f"# steady state: samples every {c0['sample_strain']:g} strain past the transient, "
        f"{N_BLOCKS} blocks; *_se = standard error of the block means (std/sqrt(n_blocks)), of the "
        f"normalised value; every quantity with trends and CPU time in {STATS_NAME}",
        f"# strain windows averaged: {windows}",
        f"# written {datetime.date.today().isoformat()}",
    ]
    data_dir.mkdir(parents=True, exist_ok=True)
    main_path, stats_path = data_dir / CSV_NAME, data_dir / STATS_NAME
    with main_path.open("w", newline="") as fh:
        fh.write("\n".join(header) + "\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(list(SCHEMA_COLS) + [f"{q}_se" for q in SE_COLS])
        for r in results:
            c = r["meta"]["case"]
            grains = c["Q"] > 1.0
            row = [
                3,
                _fmt((c["Q"] - 1) / (c["Q"] + 1)),
                _fmt(c["Q"]),
                _fmt(c["mu_p"]),
                _fmt(r["I"][0]),
                _fmt(r["T11"][0]),
                _fmt(r["T12"][0]),
                "-1",
                _fmt(r["T33"][0]),
            ]
            # A to 1e-9, renormalised so that tr A = 1 survives the rounding (the loader checks 1e-6)
            tr = r["A11"][0] + r["A22"][0] + r["A33"][0] if grains else 1.0
            row += [
                f"{r[a][0] / tr:.9f}" if grains else "" for a in ("A11", "A12", "A22", "A33", "A13", "A23")
            ]
            row += [_fmt(r[q][1]) if q in r else "" for q in SE_COLS]
            w.writerow(row)
    meta_cols = [
        "aspect_ratio",
        "r_g",
        "mu_p",
        "I_target",
        "n_grains",
        "n_members",
        "strain_from",
        "strain_to",
        "ladder_strain_from",
        "n_samples",
        "cpu_s",
    ]
    relax_cols = [
        f"relax_{q}_{k}" for q in RELAX_QS for k in ("inf", "inf_se", "gamma_r", "gamma_r_se", "bias")
    ]
    cols = (
        meta_cols
        + [f"{q}{sfx}" for q in QUANTITIES for sfx in ("", "_se")]
        + TREND_COLS
        + ["stationary"]
        + relax_cols
    )
    with stats_path.open("w", newline="") as fh:
        fh.write(
            "\n".join(header[:8]) + "\n# NOT in the calibration schema: means and standard errors (_se) "
            "of every quantity; slope_q = d/d(strain) of a line through the block values, slope_q_se its "
            "standard error, drift_q = slope_q * window; stationary = |slope| < t_95 slope_se for mu and A11 "
            "(t_95 = 3.18, Student, n_blocks - 2 dof); "
            "strain_from/to count from the start of the case (ladder_strain_from: from the ladder's start); "
            "relax_q_*: exponential relaxation of q along the I* = 0.1 stay (asymptote inf, strain scale "
            "gamma_r, bias = window mean - inf; blank where not resolved; docs/dem.md)\n"
        )
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in results:
            c, d = r["meta"]["case"], r["meta"]["done"]
            row = [
                _fmt(c["Q"]),
                _fmt((c["Q"] - 1) / (c["Q"] + 1)),
                _fmt(c["mu_p"]),
                _fmt(c["I"]),
                d["n_grains"],
                d["n_members"],
                _fmt(r["meta"]["strain_window"][0]),
                _fmt(r["meta"]["strain_window"][1]),
                _fmt(r["meta"].get("ladder_offset", 0.0) + r["meta"]["strain_window"][0]),
                r["meta"]["n_samples"],
                _fmt(d["cpu_s"]),
            ]
            for q in QUANTITIES:
                row += [_fmt(r[q][0]), _fmt(r[q][1])] if q in r else ["", ""]
            row += [_fmt(r[q]) if q in r else "" for q in TREND_COLS]
            row += [int(r["stationary"])]
            for q in RELAX_QS:
                f = r.get("relax", {}).get(q)
                ok = f is not None and f["resolved"]
                row += [
                    _fmt(f[k]) if ok else "" for k in ("y_inf", "y_inf_se", "gamma_r", "gamma_r_se", "bias")
                ]
            w.writerow(row)
    return main_path, stats_path, write_transients(results, data_dir, header)


def write_transients(results: list[dict], data_dir: Path = DATA_DIR, header: list[str] | None = None) -> Path:
    """The fabric and mu along each I* = 0.1 stay from the isotropic start, in bins of TRANSIENT_BIN strain.

    One row per (mu_p, Q > 1, bin): the start of the shear is strain 0, the grains' axes
    are isotropic there (the compression keeps them so). For checking the fabric
    equation's transient (not only its steady state) against the DEM.
    """
    rows = []
    for r in sorted(results, key=lambda r: (r["meta"]["case"]["mu_p"], r["meta"]["case"]["Q"])):
        c = r["meta"]["case"]
        if c["Q"] == 1.0 or c["I"] != LADDER_TOP:
            continue
        strain, s = stay_samples(Path(c["out_dir"]))
        edges = np.arange(0.0, strain.max() + 1e-9, TRANSIENT_BIN)
        rows += _binned_rows(
            strain, s, edges, [_fmt(c["mu_p"]), _fmt(c["Q"]), _fmt((c["Q"] - 1) / (c["Q"] + 1))]
        )
    path = data_dir / TRANSIENTS_NAME
    head = (header or [])[:6] + [
        f"# the I* = 0.1 stays (first rung and its continuations) from the start of the shear, means over "
        f"bins of {TRANSIENT_BIN:g} strain (strain = bin centre); A renormalised to tr A = 1; mu = T12/|T22| "
        "of the bin means; the averaged windows of these stays are in the other two files",
        f"# written {datetime.date.today().isoformat()}",
    ]
    return _write_series(path, head, rows)


SERIES_COLS = ["mu_p", "aspect_ratio", "r_g", "strain", "A11", "A12", "A22", "A33", "A13", "A23", "mu", "phi"]


def _write_series(path: Path, head: list[str], rows: list[list[str]]) -> Path:
    """A strain-series file (transients, reversals): comment header, SERIES_COLS, the rows."""
    with path.open("w", newline="") as fh:
        fh.write("\n".join(head) + "\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(SERIES_COLS)
        w.writerows(rows)
    return path


def _binned_rows(strain, s, edges, lead):
    rows = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (strain > a + 1e-9) & (strain <= b + 1e-9)
        if not sel.any():
            continue
        A = np.array([[s[f"A{i}{j}"][sel].mean() for j in (1, 2, 3)] for i in (1, 2, 3)])
        A /= np.trace(A)
        T12 = (s["S12"] + s["K12"])[sel].mean()
        T22 = (s["S22"] + s["K22"])[sel].mean()
        rows.append(
            lead
            + [_fmt(0.5 * (a + b))]
            + [f"{A[i, j]:.6f}" for i, j in ((0, 0), (0, 1), (1, 1), (2, 2), (0, 2), (1, 2))]
            + [_fmt(T12 / -T22), _fmt(float(s["phi"][sel].mean()))]
        )
    return rows


def write_reversals(
    case_dirs: list[Path], data_dir: Path = DATA_DIR, header: list[str] | None = None
) -> Path:
    """The fabric, mu (signed) and phi across each shear reversal, in bins of REVERSAL_BIN strain.

    Strain 0 is the reversal; negative strains are the last REVERSAL_BEFORE of the stay
    before it (sheared v = +|gdot| x2 e1), positive ones after (v = -|gdot| x2 e1).
    """
    rows = []
    for d in case_dirs:
        c = json.loads((d / "case.json").read_text())
        parent = Path(c["parent"])
        sp, pp = stay_samples(parent)
        sr = load_samples(d / "samples.csv")
        strain = np.concatenate([sp - sp.max(), sr["strain"]])
        s = {k: np.concatenate([pp[k], sr[k]]) for k in sr}
        edges = np.arange(-REVERSAL_BEFORE, sr["strain"].max() + 1e-9, REVERSAL_BIN)
        lead = [_fmt(c["mu_p"]), _fmt(c["Q"]), _fmt((c["Q"] - 1) / (c["Q"] + 1))]
        rows += _binned_rows(strain, s, edges, lead)
    path = data_dir / REVERSAL_NAME
    head = (header or [])[:6] + [
        "# shear reversal at I* = 0.1: the state at the end of the stay (strain 11) sheared back; "
        f"strain 0 is the reversal, negative strains the last {REVERSAL_BEFORE:g} of the stay "
        "(v = +|gdot| x2 e1), positive ones after it (v = -|gdot| x2 e1); means over bins of "
        f"{REVERSAL_BIN:g} strain (strain = bin centre); A renormalised to tr A = 1; "
        "mu = T12/|T22| (its sign is the shear direction's)",
        f"# written {datetime.date.today().isoformat()}",
    ]
    return _write_series(path, head, rows)


def table(results: list[dict]) -> str:
    """A plain-text table of the main numbers (value ± standard error)."""
    out = []
    for r in sorted(results, key=lambda r: (r["meta"]["case"]["mu_p"], r["meta"]["case"]["Q"], -r["I"][0])):
        c = r["meta"]["case"]

        def pm(q, nd=3, r=r):
            return f"{r[q][0]:.{nd}f}±{r[q][1]:.{nd}f}" if q in r else "-"

        out.append(
            f"Q={c['Q']:<3g} mu_p={c['mu_p']:<3g} I={r['I'][0]:.4f} mu={pm('mu')} N1={pm('N1_over_P')} "
            f"N2={pm('N2_over_P')} phi={pm('phi')} eig={pm('A_eig1')}/{pm('A_eig2')}/{pm('A_eig3')} "
            f"theta={pm('theta_deg', 1)} S={pm('S')} slope(mu)="
            f"{r.get('slope_mu', float('nan')):+.3f}±{r.get('slope_mu_se', float('nan')):.3f} slope(A11)="
            f"{r.get('slope_A11', float('nan')):+.3f}±{r.get('slope_A11_se', float('nan')):.3f}"
            f"{'' if r['stationary'] else ' DRIFTING'} cpu={r['meta']['done']['cpu_s']:.0f}"
        )
    return "\n".join(out)


def markdown(results: list[dict]) -> str:
    """Markdown tables (value ± standard error) for docs/dem.md."""

    def pm(r, q, nd=3):
        return f"{r[q][0]:.{nd}f} ± {r[q][1]:.{nd}f}" if q in r else "–"

    rows = sorted(
        results, key=lambda r: (r["meta"]["case"]["mu_p"], -r["meta"]["case"]["I"], r["meta"]["case"]["Q"])
    )
    out = [
        "| μ_p | I* | Q | r_g | I | μ = T12/P | N1/P | N2/P "
        "| φ_s | window | dμ/dγ | dA11/dγ | steady | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["meta"]["case"]
        out.append(
            f"| {c['mu_p']:g} | {c['I']:g} | {c['Q']:g} | {(c['Q'] - 1) / (c['Q'] + 1):.3f} | "
            f"{pm(r, 'I', 4)} | {pm(r, 'mu')} | {pm(r, 'N1_over_P')} | {pm(r, 'N2_over_P')} | "
            f"{pm(r, 'phi')} | {window_label(r)} | "
            + " | ".join(
                f"{r[k]:+.3f} ± {r[k + '_se']:.3f}" if k in r else "–" for k in ("slope_mu", "slope_A11")
            )
            + f" | {'yes' if r['stationary'] else '**no**'} | {r['meta']['done']['cpu_s']:.0f} |"
        )
    out += [
        "",
        "| μ_p | I* | Q | A11 | A12 | A22 | A33 | λ1 | λ2 | λ3 | θ (deg) | S |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["meta"]["case"]
        if c["Q"] == 1.0:
            continue
        out.append(
            f"| {c['mu_p']:g} | {c['I']:g} | {c['Q']:g} | "
            + " | ".join(pm(r, q) for q in ("A11", "A12", "A22", "A33", "A_eig1", "A_eig2", "A_eig3"))
            + f" | {pm(r, 'theta_deg', 1)} | {pm(r, 'S')} |"
        )
    return "\n".join(out)


def stay_samples(case_dir: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Samples of a case and of its ancestors at the same I*, on one strain axis from their start."""
    chain = [Path(case_dir)]
    case = json.loads((chain[0] / "case.json").read_text())
    while case.get("parent"):
        parent = Path(case["parent"])
        pc = json.loads((parent / "case.json").read_text())
        if pc["I"] != case["I"]:
            break
        chain.insert(0, parent)
        case = pc
    strain, parts, off = [], [], 0.0
    for d in chain:
        s = load_samples(d / "samples.csv")
        c = json.loads((d / "case.json").read_text())
        strain.append(off + s["strain"])
        parts.append(s)
        off += c["strain_transient"] + c["strain_average"]
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out["mu"] = (out["S12"] + out["K12"]) / -(out["S22"] + out["K22"])  # per sample, T22 = -P
    return np.concatenate(strain), out


def relaxation(case_dir: Path, q: str = "A11", bin_strain: float = 0.5, start: float = 1.0) -> dict:
    """Exponential relaxation y = y_inf + (y_start - y_inf) exp(-(strain - start)/gamma_r) of a stay.

    Fitted (scipy curve_fit) to the means of bins of bin_strain strain from strain `start`
    on, over the case and its ancestors at the same I* (stay_samples). Returns y_inf,
    gamma_r with standard errors from the fit's covariance (the bins are correlated, so
    these are optimistic) and, for the case's own averaging window, the window mean minus
    y_inf ("bias": how far the window is from the fitted steady value); "resolved" is
    granular_fem.calibration.RelaxationFit's (where False, y_inf is not to be used).
    """
    strain, s = stay_samples(case_dir)
    y = s[q]
    edges = np.arange(start, strain.max() + 1e-9, bin_strain)
    x, m = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (strain > a) & (strain <= b)
        if sel.any():
            x.append(0.5 * (a + b))
            m.append(float(y[sel].mean()))
    f = fit_relaxation(np.array(x), np.array(m), start)
    case = json.loads((Path(case_dir) / "case.json").read_text())
    total = strain.max()
    window = strain > total - case["strain_average"] + 1e-9
    return {
        "y_inf": f.y_inf,
        "y_inf_se": f.y_inf_se,
        "gamma_r": f.gamma_r,
        "gamma_r_se": f.gamma_r_se,
        "window_mean": float(y[window].mean()),
        "bias": float(y[window].mean() - f.y_inf),
        "strain_end": float(total),
        "rms": f.rms,
        "resolved": f.resolved,
    }


RELAX_QS = ("A11", "mu")


def attach_relaxation(results: list[dict]) -> None:
    """r["relax"] = {q: relaxation() or None} for the I* = 0.1 states of elongated grains."""
    for r in results:
        c = r["meta"]["case"]
        if c["Q"] == 1.0 or c["I"] != LADDER_TOP:
            continue
        r["relax"] = {}
        for q in RELAX_QS:
            try:
                r["relax"][q] = relaxation(Path(c["out_dir"]), q)
            except (RuntimeError, ValueError, TypeError):  # no convergence, or too few bins
                r["relax"][q] = None


def relaxation_markdown(states: list[dict]) -> str:
    """The A11 and mu relaxation of the stays at I* = 0.1 (attach_relaxation)."""
    out = [
        "| μ_p | Q | N | seed | strain | A11 window | A11∞ | window − A11∞ | γ_r (A11) "
        "| μ window | μ∞ | window − μ∞ | γ_r (μ) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def fit(f):
        if f is None:
            return "fit failed | – | – | –"
        if not f["resolved"]:
            return f"{f['window_mean']:.3f} | not resolved | – | –"
        return (
            f"{f['window_mean']:.3f} | {f['y_inf']:.3f} ± {f['y_inf_se']:.3f} | {f['bias']:+.3f} | "
            f"{f['gamma_r']:.1f} ± {f['gamma_r_se']:.1f}"
        )

    rows = [r for r in states if "relax" in r]
    for r in sorted(
        rows, key=lambda r: (r["meta"]["case"]["mu_p"], r["meta"]["case"]["Q"], r["meta"]["case"]["n_clumps"])
    ):
        c = r["meta"]["case"]
        end = ladder_offset(Path(c["out_dir"])) + r["meta"]["strain_window"][1]
        out.append(
            f"| {c['mu_p']:g} | {c['Q']:g} | {c['n_clumps']} | {c['seed']} | {end:.1f} | "
            f"{fit(r['relax']['A11'])} | {fit(r['relax']['mu'])} |"
        )
    return "\n".join(out)


def load_states(run_dir: Path, cases: list[dict], key) -> list[dict]:
    """The latest steady state of every finished case of the list (latest_states)."""
    results = []
    for d in finished_cases(run_dir, [key(c) for c in cases]):
        r = steady_state(d)
        r["meta"]["ladder_offset"] = ladder_offset(d)
        results.append(r)
    return results


def ladder_position(case: dict) -> tuple:
    """Where a case sits in its series (the same for every N and seed): I*, stay, ladder."""
    return (
        case["Q"],
        case["mu_p"],
        case["I"],
        bool(case.get("extension")),
        case.get("stay", 1),
        case.get("ladder", 1),
    )


def check_markdown(production: list[dict], checks: list[dict]) -> str:
    """The finite-size and seed checks against the production case at the same place of its series.

    Each check state is compared with the production state of the same (Q, mu_p, I*) and the
    same position along the ladder (ladder_position), i.e. after the same strain history.
    z = (check - production) / sqrt(se_check^2 + se_production^2): |z| > 2 is a difference the
    block errors do not explain.
    """
    qs = ("mu", "N1_over_P", "phi", "A11", "S")
    names = {"mu": "μ", "N1_over_P": "N1/P", "phi": "φ_s", "A11": "A11", "S": "S"}
    out = [
        "| Q | μ_p | I* | N | seed | window | "
        + " | ".join(names[q] for q in qs)
        + " | steady | z ("
        + ", ".join(names[q] for q in qs)
        + ") | CPU s |",
        "|" + "---|" * (9 + len(qs)),
    ]
    ref = {ladder_position(r["meta"]["case"]): r for r in production}
    shown = set()

    def row(r, z):
        c = r["meta"]["case"]
        vals = " | ".join(f"{r[q][0]:.3f} ± {r[q][1]:.3f}" if q in r else "–" for q in qs)
        return (
            f"| {c['Q']:g} | {c['mu_p']:g} | {c['I']:g} | {c['n_clumps']} | {c['seed']} | "
            f"{window_label(r)} | {vals} | {'yes' if r['stationary'] else '**no**'} | {z} | "
            f"{r['meta']['done']['cpu_s']:.0f} |"
        )

    rows = sorted(
        checks,
        key=lambda r: (r["meta"]["case"]["Q"], r["meta"]["case"]["n_clumps"], r["meta"]["case"]["seed"]),
    )
    for r in rows:
        base = ref.get(ladder_position(r["meta"]["case"]))
        if base is not None and id(base) not in shown:
            out.append(row(base, "reference"))
            shown.add(id(base))
        z = ", ".join(
            f"{(r[q][0] - base[q][0]) / math.hypot(r[q][1], base[q][1]):+.1f}"
            if base is not None and q in r and q in base
            else "–"
            for q in qs
        )
        out.append(row(r, z))
    return "\n".join(out)


def _replace_between(text: str, name: str, body: str) -> str:
    a, b = f"<!-- {name}:begin -->\n", f"<!-- {name}:end -->"
    if a not in text or b not in text:
        raise SystemExit(f"{DOC} has no {a.strip()} ... {b} markers")
    head, rest = text.split(a, 1)
    return head + a + body + "\n" + b + rest.split(b, 1)[1]


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    import run_cases

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, default=run_cases.RUN_DIR)
    ap.add_argument("--data-dir", type=Path, default=DATA_DIR)
    ap.add_argument("--print", action="store_true", help="print the table only")
    ap.add_argument("--markdown", action="store_true", help="print Markdown tables only")
    ap.add_argument("--update-doc", action="store_true", help="rewrite the tables of docs/dem.md too")
    args = ap.parse_args(argv)
    all_results = load_states(args.run_dir, run_cases.production_cases(), run_cases.key)
    results = all_results
    if not results:
        print("no finished case")
        return 1
    cpu_all = sum(r["meta"]["done"]["cpu_s"] for r in results)
    results = latest_states(results)
    checks = latest_states(load_states(args.run_dir, run_cases.check_cases(), run_cases.key))
    attach_relaxation(results + checks)
    if args.markdown:
        print(markdown(results))
        if checks:
            print("\n" + check_markdown(all_results, checks))
        print("\n" + relaxation_markdown(results + checks))
        return 0
    print(table(results))
    print(f"{len(results)} states; CPU of every finished case (kept or replaced) {cpu_all:.0f} s")
    if args.update_doc:
        text = _replace_between(DOC.read_text(), "tables", markdown(results))
        if checks:
            text = _replace_between(text, "checks", check_markdown(all_results, checks))
        text = _replace_between(text, "relaxation", relaxation_markdown(results + checks))
        DOC.write_text(text)
        print("wrote", DOC)
    if not args.print:
        for p in write_tables(results, args.data_dir):
            print("wrote", p)
        revs = finished_cases(
            args.run_dir, [run_cases.key(c) for c in run_cases.reversal_cases() if c.get("reverse")]
        )
        if revs:
            header = args.data_dir.joinpath(CSV_NAME).read_text().splitlines()
            print("wrote", write_reversals(revs, args.data_dir, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())

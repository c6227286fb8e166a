"""Item 8: well-posedness maps (mesh-free, granular_fem.wellposed).

* Isotropic μ(I): Barker et al.'s coefficient C(I) (ill-posed where C > 0) for
  Jop's glass beads (Barker et al. 2015: well-posed for 0.0194 < I < 0.852),
  for Jop's law with the OpenFOAM-muI tutorial values and for its Barker–Gray
  (2017) regularisation.
* The anisotropic 2-D law (thesis 3.12, ν = η) with φ, η scaled in r_g as in
  demos/shear_channel_2d.py, for each ν weight and each μ(I), over (I, r_g), at
  the steady fabric of simple shear. Three criteria:

  1. plane shear, ∂τ12/∂γ̇ at fixed fabric and fixed -T22 (the exact modulus of
     layered short waves in a confined channel), and at fixed p for contrast;
  2. all short waves at fixed fabric (``short_wave_stability``: every direction,
     incompressible, the pressure perturbation included);
  3. fabric softening along the homogeneous path from the isotropic fabric
     (``fabric_softening_modulus`` at fixed -T22): softening with a rate-independent
     τ12 is ill-posed, with ∂τ12/∂γ̇ > 0 a bounded localisation instability.

The state: simple shear L = γ̇ e1⊗e2 with γ̇ = γ̇_ref = 1 (so the "rate" weight
is the thesis's literal |D| at the thesis channel's rate), p = 1, ρ_s = 1 and
d_g = I, so that the inertial number is I; at fixed -T22 the confining stress is
the one that gives p = 1 in that state. δ = 1e-6.
"""

from __future__ import annotations

import math

import numpy as np

from granular_fem.fabric import advance_fabric, isotropic_fabric, steady_fabric
from granular_fem.friction import BarkerGrayFriction, JopFriction
from granular_fem.kinematics import simple_shear_gradient
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, deviatoric_stress
from granular_fem.wellposed import (
    barker_coefficient,
    fabric_softening_modulus,
    shear_rate_sensitivity,
    short_wave_stability,
    well_posed_intervals,
    well_posed_window,
)

try:
    from stab_common import FIGURES, plt, scaled_parameters
except ImportError:  # imported as benchmarks.stab_maps
    from .stab_common import FIGURES, plt, scaled_parameters

GLASS = JopFriction(math.tan(math.radians(20.9)), math.tan(math.radians(32.76)), 0.279)
BG = BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069)
JOP_TUTORIAL = JopFriction(
    0.342, 0.557, 0.069
)  # BG's upper branch without μ_∞ and without the regularisation
FRICTIONS = {
    "jop_glass": GLASS,
    "jop_tutorial": JOP_TUTORIAL,
    "barker_gray": BG,
}
FRICTION_LABELS = {
    "jop_glass": "Jop, glass beads (μs=tan20.9°, μ2=tan32.76°, I0=0.279)",
    "jop_tutorial": "Jop, OpenFOAM-muI values (μs=0.342, μ2=0.557, I0=0.069)",
    "barker_gray": "Barker-Gray regularised (μs=0.342, μ2=0.557, μ∞=0.05, α=1.9, I0=0.069)",
}
DELTA = 1e-6
TOL = 1e-8  # relative rate sensitivity below this is "rate-independent" (marginal)


def barker_part(quick: bool) -> dict:
    """C(I) of the isotropic laws and their well-posed windows."""
    I = np.geomspace(1e-6, 1e3, 300 if quick else 1200)
    out = {"I": I, "laws": {}}
    for name, f in FRICTIONS.items():
        C = barker_coefficient(f, I)
        intervals = well_posed_intervals(f, 1e-8, 1e3)
        entry = {"C": C, "well_posed_intervals": intervals, "label": FRICTION_LABELS[name]}
        try:
            entry["window"] = well_posed_window(f, 1e-8, 1e3)
        except ValueError as exc:
            entry["window"] = None
            entry["window_error"] = str(exc)
        out["laws"][name] = entry
    out["barker_gray_I1N"] = BG.I_1N
    lo, hi = out["laws"]["jop_glass"]["window"]
    out["glass_window"] = (lo, hi)
    out["glass_window_matches_barker_2015"] = bool(abs(lo - 0.0194) < 1e-4 and abs(hi - 0.852) < 1e-3)
    return out


def fabric_path(r_g: float, strain_end: float = 6.0, n: int = 241) -> tuple[np.ndarray, np.ndarray]:
    """The homogeneous simple-shear fabric path from the isotropic fabric (exact exponential steps)."""
    shape = GrainShape(r_g)
    strain = np.linspace(0.0, strain_end, n)
    L = simple_shear_gradient(1.0, 2)
    A = isotropic_fabric(2)
    path = [A]
    for ds in np.diff(strain):
        A = advance_fabric(A, L, ds, shape.lam, shape.psi, method="exp")
        path.append(A)
    return strain, np.array(path)


def law_at(friction, r_g: float, weight: str, I: float) -> StressLaw:
    """The scaled anisotropic 2-D law at inertial number I (d_g = I in the map's state)."""
    phi, eta = scaled_parameters(r_g)
    if r_g == 0.0:
        return StressLaw.isotropic(friction, delta=DELTA, d_g=I)
    return StressLaw.thesis_2d(friction, phi, eta, nu_weight=weight, delta=DELTA, d_g=I, gamma_dot_ref=1.0)


def point(friction, r_g: float, weight: str, I: float, A_ss, strain, path, n_dir: int) -> dict:
    """The three criteria at one (I, r_g)."""
    law = law_at(friction, r_g, weight, I)
    L = simple_shear_gradient(1.0, 2)
    A = A_ss if law.needs_fabric else None
    P_n = 1.0 - float(deviatoric_stress(law, L, A, 1.0)[1, 1])  # -T22 of the state with p = 1
    row = {}
    try:
        s22 = shear_rate_sensitivity(law, A, P_n, 1.0, hold="T22")
        row["plane_T22"] = s22.relative
    except ValueError:
        row["plane_T22"] = -math.inf  # no confined pressure: the normal stress falls as p rises
    row["plane_p"] = shear_rate_sensitivity(law, A, 1.0, 1.0, hold="p").relative
    sw = short_wave_stability(law, L, A, 1.0, n_directions=n_dir)
    row["short_wave"] = sw.min_modulus if sw.min_pressure_denominator > 0 else -math.inf
    row["short_wave_ok"] = bool(sw.well_posed)
    row["short_wave_direction_deg"] = math.degrees(math.atan2(sw.worst_direction[1], sw.worst_direction[0]))
    if law.needs_fabric:
        try:
            soft = fabric_softening_modulus(law, strain, path, P_n, 1.0, hold="T22")
            row["softening_H"] = soft.min_modulus / abs(float(soft.tau12[-1]))
            row["softening"] = bool(soft.softening)
            row["softening_ok"] = bool(soft.well_posed)
            row["softening_bound"] = soft.growth_rate_bound
        except ValueError:  # no confined pressure somewhere along the path
            row.update(softening_H=-math.inf, softening=True, softening_ok=False, softening_bound=math.inf)
    else:
        row.update(softening_H=0.0, softening=False, softening_ok=True, softening_bound=math.nan)
    return row


def classify(rows: list[list[dict]]) -> dict[str, np.ndarray]:
    """Integer codes per criterion: 1 well-posed, 0 marginal (rate-independent), -1 ill-posed."""

    def grid(fn):
        return np.array([[fn(c) for c in r] for r in rows], dtype=int)

    return {
        "plane_T22": grid(lambda c: -1 if c["plane_T22"] < -TOL else (0 if c["plane_T22"] <= TOL else 1)),
        "plane_p": grid(lambda c: -1 if c["plane_p"] < -TOL else (0 if c["plane_p"] <= TOL else 1)),
        "short_wave": grid(lambda c: 1 if c["short_wave_ok"] else -1),
        "softening": grid(
            lambda c: 1 if not c["softening"] else (0 if c["softening_ok"] else -1)
        ),  # 0: softening with a bounded growth rate
    }


def _ranges(I: np.ndarray, ok: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous runs of I where ok holds, as (first, last) grid values."""
    out, k = [], 0
    while k < ok.size:
        if not ok[k]:
            k += 1
            continue
        j = k
        while j + 1 < ok.size and ok[j + 1]:
            j += 1
        out.append((float(I[k]), float(I[j])))
        k = j + 1
    return out


def maps_part(quick: bool) -> dict:
    """The (I, r_g) maps for each friction and ν weight."""
    I = np.geomspace(1e-4, 10.0, 9 if quick else 31)
    r_grid = np.array(
        [0.0, 0.1, 0.3, 0.5] if quick else [0.0, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
    )
    n_dir = 60 if quick else 180
    frictions = ["jop_tutorial", "barker_gray"] if quick else list(FRICTIONS)
    paths = {r: fabric_path(r, n=121 if quick else 241) for r in r_grid}
    L = simple_shear_gradient(1.0, 2)
    A_ss = {
        r: steady_fabric(L, GrainShape(r).lam, GrainShape(r).psi) if r else isotropic_fabric(2)
        for r in r_grid
    }
    out = {"I": I, "r_g": r_grid, "maps": {}}
    for fname in frictions:
        f = FRICTIONS[fname]
        for weight in ("unit", "rate"):
            rows = [[point(f, r, weight, i, A_ss[r], *paths[r], n_dir) for i in I] for r in r_grid]
            codes = classify(rows)
            combined = np.minimum.reduce([codes["plane_T22"], codes["short_wave"], codes["softening"]])
            ranges = {}
            for k, r in enumerate(r_grid):
                ranges[f"{r:g}"] = {
                    "well_posed_all_criteria": _ranges(I, combined[k] >= 0),
                    "plane_T22_well_posed": _ranges(I, codes["plane_T22"][k] >= 0),
                    "short_wave_well_posed": _ranges(I, codes["short_wave"][k] > 0),
                    "softening_not_ill_posed": _ranges(I, codes["softening"][k] >= 0),
                }
            out["maps"][f"{fname}/{weight}"] = {
                "values": {
                    key: np.array([[c[key] for c in r] for r in rows], dtype=float)
                    for key in ("plane_T22", "plane_p", "short_wave", "softening_H", "softening_bound")
                },
                "codes": codes,
                "combined": combined,
                "well_posed_I_ranges_by_r_g": ranges,
                "fraction_well_posed": float(np.mean(combined >= 0)),
            }
    return out


def barker_figure(b: dict, path) -> None:
    """C(I) of the three isotropic laws, with the well-posed windows shaded."""
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(7.5, 6.0))
    I = np.asarray(b["I"], dtype=float)
    colours = {"jop_glass": "tab:blue", "jop_tutorial": "tab:orange", "barker_gray": "tab:green"}
    for name, e in b["laws"].items():
        C = np.asarray(e["C"], dtype=float)
        win = "; ".join(
            f"{'I' if lo <= 1e-8 else f'{lo:.3g} <'} I < {hi:.3g}".replace("I I", "I")
            for lo, hi in e["well_posed_intervals"]
        )
        ax.plot(
            I,
            np.sign(C) * np.log10(1 + np.abs(C) / 1e-3),
            color=colours[name],
            label=f"{e['label']}\n  well-posed: {win}",
        )
        for lo, hi in e["well_posed_intervals"]:
            ax.axvspan(lo, hi, color=colours[name], alpha=0.07)
    lo, hi = b["glass_window"]
    for x in (lo, hi):
        ax.axvline(x, color="tab:blue", lw=0.8, ls="--")
    ax.text(lo, 2.6, f" I = {lo:.4f}", color="tab:blue", fontsize=8)
    ax.text(hi, 2.2, f" I = {hi:.3f}", color="tab:blue", fontsize=8)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xscale("log")
    ax.set(
        xlabel="inertial number I",
        ylabel="sign(C) log10(1 + |C|/1e-3)",
        title="Barker et al. (2015) coefficient C(I): ill-posed where C > 0",
    )
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=1)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot.close(fig)


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around (possibly non-uniform) centres c: midpoints, ends mirrored."""
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def map_figure(m: dict, fname: str, path) -> None:
    """One friction: rows = ν weight, columns = criterion; blue well-posed, grey marginal, red ill-posed."""
    from matplotlib.colors import ListedColormap

    pyplot = plt()
    cmap = ListedColormap(["tab:red", "0.8", "tab:blue"])
    cols = [
        ("plane_p", "plane shear ∂τ12/∂γ̇, fixed A and p"),
        ("plane_T22", "plane shear ∂τ12/∂γ̇, fixed A and -T22"),
        ("short_wave", "all short waves, fixed fabric"),
        ("softening", "fabric softening (grey: bounded growth)"),
        ("combined", "all criteria"),
    ]
    fig, ax = pyplot.subplots(2, 5, figsize=(18, 6.5), sharex=True, sharey=True)
    x = np.log10(np.asarray(m["I"], dtype=float))
    r = np.asarray(m["r_g"], dtype=float)
    x_edges = _edges(x)
    r_edges = _edges(r)
    for i, weight in enumerate(("unit", "rate")):
        entry = m["maps"][f"{fname}/{weight}"]
        for j, (key, title) in enumerate(cols):
            codes = entry["combined"] if key == "combined" else entry["codes"][key]
            a = ax[i, j]
            a.pcolormesh(x_edges, r_edges, np.asarray(codes), cmap=cmap, vmin=-1.5, vmax=1.5, shading="flat")
            a.set_title(f"{weight}: {title}", fontsize=8)
            if i == 1:
                a.set_xlabel("log10 I")
            if j == 0:
                a.set_ylabel("r_g")
    fig.suptitle(
        f"well-posedness of the anisotropic 2-D law, {FRICTION_LABELS[fname]}\n"
        "blue: well-posed, red: ill-posed, grey: marginal (rate-independent) or bounded growth; "
        "'all criteria' combines fixed -T22, short waves and softening",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    pyplot.close(fig)


def run(quick: bool, figures=FIGURES) -> dict:
    """Item 8: compute, draw and return the results."""
    b = barker_part(quick)
    m = maps_part(quick)
    figures.mkdir(parents=True, exist_ok=True)
    barker_figure(b, figures / "stab_barker.png")
    for key in {k.split("/")[0] for k in m["maps"]}:
        map_figure(m, key, figures / f"stab_map_{key}.png")
    return {"barker": b, "maps": m}

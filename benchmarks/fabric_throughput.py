"""Throughput of the fabric integrators (a benchmark, not a test).

Measures, per core (NumPy only, one thread), for 10⁶ points in 2-D and 3-D
with one velocity gradient per point (simple shear plus noise, as at FE
quadrature points):

* ``point_steps_per_s``: steps x points per second of one call with
  ``substeps`` steps on the component fast path (coefficients built once per
  call, so this is the cost of the stages; one Euler step = one explicit stage);
* ``per_call_point_steps_per_s``: the same with substeps = 1 (coefficient set-up included);
* ``public_api_point_steps_per_s``: :func:`advance_fabric` on (n, d, d) arrays, substeps = 1;

each the median of several repeats. It then compares with scipy's
``solve_ivp`` (RK45, rtol = atol = 1e-6, 1e-8, 1e-10) integrating one point at
a time, as fiberoripy does, at matched accuracy: every error is measured
against DOP853 at 1e-13 per point, RK4 takes the fewest substeps (powers of
two) that are at least as accurate as scipy, and "exp" takes one step. Finally
it finds the largest strain step each method accepts in simple shear.

Times are the CPU time of this single-threaded process (``--clock wall`` for the
wall clock; both are recorded), so that a shared, loaded machine still gives
per-core figures. Writes ``results/benchmarks/fabric_throughput.json`` and
prints a table.
Run: ``python3 benchmarks/fabric_throughput.py [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granular_fem.fabric import (  # noqa: E402
    FABRIC_METHODS,
    FabricStepError,
    advance_fabric,
    advance_fabric_components,
    fabric_rhs,
    isotropic_fabric,
    pack_fabric,
    psd_safe_timestep,
    steady_fabric,
)
from granular_fem.shape import GrainShape  # noqa: E402

SHAPE = GrainShape(0.5)
STAGES = {"euler": 1, "ssprk3": 3, "rk4": 4, "exp": 1}
SUBSTEPS = {"euler": 20, "ssprk3": 10, "rk4": 10, "exp": 4}


def gradients(n: int, d: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    L = np.zeros((n, d, d))
    L[:, 0, 1] = 1.0
    L += 0.1 * rng.normal(size=(n, d, d))
    return L


CLOCK = {"cpu": time.process_time, "wall": time.perf_counter}
CLOCK_NAME = "cpu"  # set by main(): per-core throughput is work / CPU time of this 1-thread process


def median_time(fn, repeats: int, clock: str | None = None) -> float:
    """Median over repeats of the time of fn() on the chosen clock (CPU time by default)."""
    now = CLOCK[clock or CLOCK_NAME]
    ts = []
    for _ in range(repeats):
        t0 = now()
        fn()
        ts.append(now() - t0)
    return statistics.median(ts)


def throughput(n: int, repeats: int, exp_points: int) -> list[dict]:
    rows = []
    dt_step = 0.01  # strain step ~0.01: inside the a-priori PSD bound (no per-step checks)
    for d in (2, 3):
        L = gradients(n, d)
        A = isotropic_fabric(d, n)
        a0 = pack_fabric(A)
        for method in FABRIC_METHODS:
            m = n if method != "exp" or d == 2 else exp_points
            Lm, am, Am = L[:m], a0[:, :m], A[:m]
            S = SUBSTEPS[method]
            work = am.copy()

            def many(work=work, am=am, Lm=Lm, method=method, S=S):
                np.copyto(work, am)
                advance_fabric_components(work, Lm, dt_step * S, SHAPE.lam, SHAPE.psi, method, S)

            def one(work=work, am=am, Lm=Lm, method=method):
                np.copyto(work, am)
                advance_fabric_components(work, Lm, dt_step, SHAPE.lam, SHAPE.psi, method, 1)

            def public(Am=Am, Lm=Lm, method=method):
                advance_fabric(Am, Lm, dt_step, SHAPE.lam, SHAPE.psi, method, 1)

            def copy(work=work, am=am):
                np.copyto(work, am)

            t_copy = median_time(copy, repeats)
            t_many_wall = median_time(many, repeats, "wall") - median_time(copy, repeats, "wall")
            t_many = median_time(many, repeats) - t_copy
            t_one = median_time(one, repeats) - t_copy
            t_pub = median_time(public, repeats)
            rows.append(
                {
                    "integrator": method,
                    "dim": d,
                    "n_points": m,
                    "substeps": S,
                    "stages_per_step": STAGES[method],
                    "point_steps_per_s": m * S / t_many,
                    "point_steps_per_s_wall_clock": m * S / t_many_wall,
                    "stage_point_evaluations_per_s": m * S * STAGES[method] / t_many,
                    "per_call_point_steps_per_s": m / t_one,
                    "public_api_point_steps_per_s": m / t_pub,
                }
            )
    return rows


def scipy_comparison(n_scipy: int, n_ours: int, repeats: int) -> list[dict]:
    """scipy solve_ivp per point vs our vectorised integrators, matched accuracy, strain 4."""
    from scipy.integrate import solve_ivp

    out = []
    t_end = 4.0

    def per_point(A0, Lp, d, rtol, method):
        def f(t, y):
            return fabric_rhs(y.reshape(d, d), Lp, SHAPE.lam, SHAPE.psi).ravel()

        sol = solve_ivp(f, (0.0, t_end), A0.ravel(), method=method, rtol=rtol, atol=rtol)
        return sol.y[:, -1].reshape(d, d)

    for d in (2, 3):
        L = gradients(max(n_scipy, n_ours), d, seed=1)
        A0 = isotropic_fabric(d)
        # independent reference: DOP853 at 1e-13 (its own error ~1e-12 bounds what can be measured)
        exact = np.array([per_point(A0, L[p], d, 1e-13, "DOP853") for p in range(n_scipy)])
        ours_exp = advance_fabric(A0, L[:n_scipy], t_end, SHAPE.lam, SHAPE.psi, method="exp")
        e_exp = float(np.abs(ours_exp - exact).max())
        for rtol in (1e-6, 1e-8, 1e-10):
            now = CLOCK[CLOCK_NAME]
            t0 = now()
            sols = [per_point(A0, L[p], d, rtol, "RK45") for p in range(n_scipy)]
            s_scipy = (now() - t0) / n_scipy
            err = float(np.abs(np.array(sols) - exact).max())
            # ours: RK4 with the fewest substeps (powers of two) that is at least as accurate
            S = 1
            while True:
                try:
                    mine = advance_fabric(
                        A0, L[:n_scipy], t_end, SHAPE.lam, SHAPE.psi, method="rk4", substeps=S
                    )
                    e_ours = float(np.abs(mine - exact).max())
                except FabricStepError:
                    e_ours = math.inf
                if e_ours <= err or S > 4096:
                    break
                S *= 2
            a = pack_fabric(isotropic_fabric(d, n_ours))
            LL = L[:n_ours]
            for method, subs, acc in (("rk4", S, e_ours), ("exp", 1, e_exp)):
                work = a.copy()

                def run(work=work, a=a, LL=LL, method=method, subs=subs):
                    np.copyto(work, a)
                    advance_fabric_components(work, LL, t_end, SHAPE.lam, SHAPE.psi, method, subs)

                s_ours = median_time(run, repeats) / n_ours
                out.append(
                    {
                        "dim": d,
                        "strain": t_end,
                        "scipy_method": "RK45",
                        "scipy_rtol_atol": rtol,
                        "scipy_points": n_scipy,
                        "scipy_seconds_per_point": s_scipy,
                        "scipy_accuracy": err,
                        "ours_integrator": method,
                        "ours_substeps": subs,
                        "ours_points": n_ours,
                        "ours_seconds_per_point": s_ours,
                        "ours_accuracy": acc,
                        "speedup": s_scipy / s_ours,
                    }
                )
    return out


def largest_strain_steps(eps_min: float = 0.01) -> list[dict]:
    """Simple shear from isotropy to strain ≥ 40 in steps of ε; the largest ε accepted.

    ε = eps_min·2^(k/2) below 8000 (0.01 ... ~7000 by default); the largest ε accepted
    (no FabricStepError, finite) and the error against the steady fabric there.
    """
    out = []
    eps_grid = [eps_min * 2 ** (k / 2) for k in range(0, 60) if eps_min * 2 ** (k / 2) < 8000]
    for d in (2, 3):
        L = np.zeros((d, d))
        L[0, 1] = 1.0
        nD = math.sqrt(0.5)
        Ass = steady_fabric(L, SHAPE.lam, SHAPE.psi)
        for method in FABRIC_METHODS:
            best = None
            for eps in eps_grid:
                h = eps / nD
                nsteps = max(1, math.ceil(40.0 / eps))
                A = isotropic_fabric(d)
                try:
                    for _ in range(nsteps):
                        A = advance_fabric(A, L, h, SHAPE.lam, SHAPE.psi, method=method)
                except FabricStepError:
                    continue
                err = float(np.abs(A - Ass).max())
                if np.isfinite(err):
                    best = (eps, err)
            out.append(
                {
                    "integrator": method,
                    "dim": d,
                    "largest_accepted_strain_step": best[0] if best else None,
                    "steady_state_error_at_that_step": best[1] if best else None,
                    "a_priori_psd_safe_strain_step": float(psd_safe_timestep(L, SHAPE.lam, SHAPE.psi)) * nD,
                    "strain_steps_tried": f"{eps_grid[0]:.3g}..{eps_grid[-1]:.3g}",
                }
            )
    return out


def step_rows(steps: list[dict]) -> list[list]:
    """The rows of the largest-step table: integrator, dim, largest accepted step, its error, the bound."""
    keys = (
        "integrator",
        "dim",
        "largest_accepted_strain_step",
        "steady_state_error_at_that_step",
        "a_priori_psd_safe_strain_step",
    )
    return [[r[k] for k in keys] for r in steps]


def table(header: list[str], rows: list[list]) -> None:
    """Print rows under a header, numbers in 3 significant digits."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}"
        return str(v)

    cells = [header] + [[fmt(v) for v in r] for r in rows]
    width = [max(len(c[i]) for c in cells) for i in range(len(header))]
    for c in cells:
        print("  ".join(x.rjust(w) for x, w in zip(c, width, strict=True)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10⁵ points, fewer repeats")
    ap.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        default="cpu",
        help="time per core from the process's CPU time (default; robust on a shared "
        "machine) or from the wall clock",
    )
    args = ap.parse_args()
    global CLOCK_NAME
    CLOCK_NAME = args.clock
    load_before = os.getloadavg()
    quick = args.quick or os.environ.get("CI") == "true"
    n = 100_000 if quick else 1_000_000
    repeats = 3 if quick else 7
    rows = throughput(n, repeats, exp_points=n // 10)
    cmp_rows = scipy_comparison(n_scipy=40 if quick else 300, n_ours=n // 10, repeats=repeats)
    steps = largest_strain_steps()
    target_stage = 2e7
    e3 = next(r for r in rows if r["integrator"] == "euler" and r["dim"] == 3)
    best: dict[str, float] = {}
    for r in cmp_rows:
        key = f"{r['dim']}d_rtol{r['scipy_rtol_atol']:.0e}"
        best[key] = max(best.get(key, 0.0), r["speedup"])
    result = {
        "benchmark": "fabric_throughput",
        "quick": quick,
        "clock": CLOCK_NAME,
        "load_average_before_after": [load_before[0], os.getloadavg()[0]],
        "machine": {
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "threads": 1,
        },
        "shape": {"r_g": SHAPE.r_g, "lam": SHAPE.lam, "psi": SHAPE.psi},
        "results": rows,
        "scipy_comparison": cmp_rows,
        "strain_steps": steps,
        "targets": {
            "explicit_stage_3d_point_steps_per_s": target_stage,
            "explicit_stage_3d_met": e3["point_steps_per_s"] >= target_stage,
            "scipy_speedup": 1000.0,
            # at each (dim, accuracy) the best of our integrators; RK4 alone is listed too
            "scipy_speedup_best_per_accuracy": best,
            "scipy_speedup_met": all(v >= 1000.0 for v in best.values()),
            "scipy_speedup_rk4_min": min(r["speedup"] for r in cmp_rows if r["ours_integrator"] == "rk4"),
        },
    }
    from results_io import write_summary  # benchmarks/ is on the path (script or bench_fabric)

    out = write_summary(ROOT / "results" / "benchmarks" / "fabric_throughput.json", result)

    title = "quick, 10^5 points" if quick else "10^6 points"
    print(
        f"fabric throughput ({title}; one velocity gradient per point; medians of {repeats}; "
        f"{CLOCK_NAME} clock; load average {load_before[0]:.1f} -> {os.getloadavg()[0]:.1f} "
        f"on {os.cpu_count()} cores)"
    )
    table(
        [
            "integrator",
            "dim",
            "points",
            "substeps",
            "stages/s",
            "steps/s",
            "(wall)",
            "call S=1",
            "(n,d,d) S=1",
        ],
        [
            [
                r["integrator"],
                r["dim"],
                r["n_points"],
                r["substeps"],
                r["stage_point_evaluations_per_s"],
                r["point_steps_per_s"],
                r["point_steps_per_s_wall_clock"],
                r["per_call_point_steps_per_s"],
                r["public_api_point_steps_per_s"],
            ]
            for r in rows
        ],
    )
    print("\nscipy solve_ivp (RK45) per point vs vectorised, matched accuracy, strain 4")
    table(
        ["dim", "rtol", "scipy s/pt", "scipy err", "ours", "S", "ours s/pt", "ours err", "speedup"],
        [
            [
                r["dim"],
                r["scipy_rtol_atol"],
                r["scipy_seconds_per_point"],
                r["scipy_accuracy"],
                r["ours_integrator"],
                r["ours_substeps"],
                r["ours_seconds_per_point"],
                r["ours_accuracy"],
                r["speedup"],
            ]
            for r in cmp_rows
        ],
    )
    print("\nlargest accepted strain step, simple shear r_g = 0.5, from isotropy to strain 40")
    table(
        ["integrator", "dim", "accepted <=", "steady err", "a-priori bound"],
        step_rows(steps),
    )
    t = result["targets"]
    print(
        f"\ntargets: 3-D explicit stage {e3['point_steps_per_s']:.3g} point-steps/s >= 2e7: "
        f"{t['explicit_stage_3d_met']}; best speedup over scipy >= 1000 at every accuracy: "
        f"{t['scipy_speedup_met']} (RK4 alone: min {t['scipy_speedup_rk4_min']:.3g}x)"
    )
    print(f"written {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()

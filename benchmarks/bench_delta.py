"""Item 5: the regularisation δ: error against δ, and Newton iterations with and without continuation.

The law divides by |D|_δ = sqrt(D:D + δ²) instead of |D| (MODEL.md 1). Two
measures of what δ costs in accuracy, both against the δ → 0 limit:

* Bagnold flow (``tests/test_steady_bagnold.py``'s case, P2/P1, ny cells): the
  relative L2 velocity error against the analytic (δ = 0) profile, and, to
  separate the δ-error from the discretisation error, against the FE solution
  at the smallest δ on the same mesh;
* homogeneous simple shear (the sheared 2-D layer, ``scenes.sheared_layer``,
  isotropic Jop μ(I), γ̇ = 1): the FE wall shear stress against the exact δ = 0
  value μ(I) P.

Newton: the Bagnold case from rest (zero velocity, p = half the lithostatic
pressure), Newton at the target δ directly ("without continuation":
``problem.solver.solve()``, the failure caught and recorded) and through
``SteadyFlow.solve`` (which, after that failure, continues from 10⁴ δ down by
factors of 10: "with continuation"); and from the test's good initial guess
(half the exact profile).
"""

from __future__ import annotations

import math

import numpy as np
from bench_common import chart, g, log_slope, say, table, target_row, timed

NAME = "wp_delta"


def sheared_layer_error(delta: float) -> dict:
    """Wall T12 of the FE sheared layer (isotropic Jop μ(I)) against the exact δ = 0 value μ(I) P."""
    from granular_fem.friction import JopFriction
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.stress import StressLaw

    friction = JopFriction(0.38, 0.64, 0.3)
    d_g, P, gd = 0.04, 1.0, 1.0
    law = StressLaw.isotropic(friction, d_g=d_g, rho_s=1.0, delta=delta)
    problem = build_sheared_layer(ShearedLayer(dim=2, gamma_dot=gd, P_wall=P, n=4, periodic=True), law)
    res = problem.solve()
    T = problem.mean_stress()
    exact = float(friction.mu(gd * d_g / math.sqrt(P / 1.0))) * P
    return {
        "delta": delta,
        "T12": T[0, 1],
        "error": abs(T[0, 1] - exact) / exact,
        "newton": res.newton_iterations,
    }


def run(quick: bool = False) -> dict:
    from bench_space import bagnold_problem

    from granular_fem.fem import SolveError

    ny = 16 if quick else 32
    deltas = (
        (1e-1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8)
        if quick
        else (3e-1, 1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
    )
    rows = []
    fields = {}
    for delta in deltas:
        say(f"  delta: δ = {delta:g}")
        row = {"delta": delta}
        # accuracy and Newton from the good initial guess
        problem, w0, error = bagnold_problem(ny, 2, delta=delta, initial_velocity=True)
        res, wall, _ = timed(problem.solve)
        row.update(
            error=error(),
            newton_good_start=sum(res.newton_iterations),
            path_good_start=len(res.delta_path),
            wall_good_start=wall,
        )
        fields[delta] = problem.w.x.array.copy()
        # from rest: without continuation (Newton at δ directly)
        problem, w0, _ = bagnold_problem(ny, 2, delta=delta, initial_velocity=False)
        try:
            its, wall, _ = timed(problem.solver.solve)
            row.update(without_converged=True, without_newton=its, without_wall=wall)
        except SolveError as exc:
            row.update(without_converged=False, without_newton=exc.iterations, without_reason=str(exc)[:160])
            row["without_wall"] = math.nan
        # from rest: with continuation (SteadyFlow.solve: direct first, continuation after a failure)
        problem, w0, error_c = bagnold_problem(ny, 2, delta=delta, initial_velocity=False)
        try:
            res, wall, _ = timed(problem.solve)
            row.update(
                with_converged=True,
                with_newton=sum(res.newton_iterations)
                + (0 if row["without_converged"] else int(row["without_newton"])),
                with_newton_path=sum(res.newton_iterations),
                with_path=[float(x) for x in res.delta_path],
                with_wall=wall,
                with_error=error_c(),
            )
        except SolveError as exc:
            row.update(with_converged=False, with_newton=None, with_reason=str(exc)[:200], with_wall=math.nan)
        layer = sheared_layer_error(delta)
        row.update(layer_T12=layer["T12"], layer_T12_error=layer["error"], layer_newton=layer["newton"])
        rows.append(row)
    # δ-error alone: against the smallest δ on the same mesh (velocity DOFs, max norm relative)
    w_min = fields[min(deltas)]
    scale = np.abs(w_min).max()
    for row in rows:
        row["error_vs_smallest_delta"] = float(np.abs(fields[row["delta"]] - w_min).max() / scale)
    big = [r for r in rows if 1e-4 <= r["delta"] <= 1e-1]
    rate_bag = log_slope([r["delta"] for r in big], [r["error_vs_smallest_delta"] for r in big])
    rate_layer = log_slope([r["delta"] for r in big], [r["layer_T12_error"] for r in big])
    data = {"ny": ny, "rows": rows, "rate_bagnold_delta_error": rate_bag, "rate_layer_T12_error": rate_layer}

    d = [r["delta"] for r in rows]
    panels = [
        {
            "curves": [
                {"x": d, "y": [r["error"] for r in rows], "label": f"Bagnold: L2 vs analytic (ny = {ny})"},
                {
                    "x": [r["delta"] for r in rows if r["delta"] > min(deltas)],
                    "y": [r["error_vs_smallest_delta"] for r in rows if r["delta"] > min(deltas)],
                    "label": f"Bagnold: max vs FE at δ = {min(deltas):g}",
                    "style": "--",
                },
                {
                    "x": d,
                    "y": [max(r["layer_T12_error"], 1e-16) for r in rows],
                    "label": "homogeneous shear: |T12 - μ(I)P|/μ(I)P",
                    "marker": "s",
                },
            ],
            "xlabel": "δ [1/s]",
            "ylabel": "relative error",
            "title": "accuracy against δ (δ → 0 is the law)",
        },
        {
            "curves": [
                {
                    "x": d,
                    "y": [r["newton_good_start"] for r in rows],
                    "label": "good initial guess",
                    "marker": "o",
                },
                {
                    "x": [r["delta"] for r in rows if r["without_converged"]],
                    "y": [r["without_newton"] for r in rows if r["without_converged"]],
                    "label": "from rest, no continuation (converged)",
                    "marker": "^",
                },
                {
                    "x": [r["delta"] for r in rows if not r["without_converged"]],
                    "y": [r["without_newton"] for r in rows if not r["without_converged"]],
                    "label": "from rest, no continuation: FAILED",
                    "marker": "x",
                    "style": "none",
                    "ms": 9,
                    "color": "k",
                },
                {
                    "x": [r["delta"] for r in rows if r["with_converged"]],
                    "y": [r["with_newton"] for r in rows if r["with_converged"]],
                    "label": "from rest, SteadyFlow.solve (total, incl. failed try)",
                    "marker": "s",
                },
            ],
            "xlabel": "δ [1/s]",
            "ylabel": "Newton iterations",
            "logy": False,
            "title": f"Newton iterations, Bagnold P2/P1, ny = {ny}",
        },
    ]
    fig = chart(NAME, panels, title="Regularisation δ: accuracy and Newton iterations")

    def cont(r):
        if not r["with_converged"]:
            return "failed"
        if len(r["with_path"]) == 1:
            return f"{r['with_newton']} (direct)"
        n_path = len(r["with_path"])
        return f"{r['with_newton']} = {r['without_newton']} failed + {r['with_newton_path']} on {n_path} δ"

    tab = [
        [
            r["delta"],
            r["error"],
            r["error_vs_smallest_delta"] if r["delta"] > min(deltas) else "-",
            r["layer_T12_error"],
            r["newton_good_start"],
            f"{r['without_newton']}" if r["without_converged"] else f"failed after {r['without_newton']}",
            cont(r),
        ]
        for r in rows
    ]
    md = [
        "## 5. Regularisation δ: error and Newton iterations",
        "",
        f"Bagnold (P2/P1, ny = {ny}; analytic δ = 0 profile) and homogeneous simple shear (FE sheared "
        "layer, isotropic Jop μ(I), γ̇ = 1; exact δ = 0 stress μ(I) P). Newton: SNES (line search, "
        "MUMPS), from the test's initial guess (half the exact profile) and from rest; 'without "
        "continuation' is Newton at the target δ directly (failures caught: SNES's 40-iteration limit "
        "or a line-search failure), 'with' is `SteadyFlow.solve`, which after that failure restarts "
        "from 10⁴ δ and divides δ by 10 per solve (its total includes the failed direct attempt).",
        "",
        f"![delta]({fig})",
        "",
        table(
            [
                "δ",
                "Bagnold L2 vs analytic",
                f"Bagnold vs δ = {min(deltas):g}",
                "shear T12 error",
                "Newton (good guess)",
                "Newton from rest, no continuation",
                "from rest, with continuation (δ values)",
            ],
            tab,
        ),
        "",
    ]
    fail = [r["delta"] for r in rows if not r["without_converged"]]
    rescued = [r["delta"] for r in rows if not r["without_converged"] and r["with_converged"]]
    plateau = min(r["error"] for r in rows)
    sentence = (
        f"**Conclusion.** The δ-error falls as δ^{g(rate_bag)} (Bagnold, against the smallest δ) and "
        f"δ^{g(rate_layer)} (homogeneous stress, δ²/(2|D|²) expected) and is below the discretisation "
        f"error ({g(plateau)} at ny = {ny}) for δ ≤ "
    )
    below = [
        r["delta"] for r in rows if r["error_vs_smallest_delta"] < 0.5 * plateau and r["delta"] > min(deltas)
    ]
    sentence += f"{g(max(below)) if below else '-'}; "
    if fail:
        sentence += (
            f"from rest, Newton without continuation fails for δ ≤ {g(max(fail))} "
            f"({len(fail)} of {len(rows)} values), and continuation rescues {len(rescued)} of them at a "
            "cost of "
            + ", ".join(f"{r['with_newton']}" for r in rows if r["delta"] in rescued)
            + " iterations in total, while from a good initial guess Newton needs "
            f"{min(r['newton_good_start'] for r in rows)}-{max(r['newton_good_start'] for r in rows)} "
            "iterations at every δ."
        )
    else:
        sentence += "Newton converged from rest at every δ without continuation."
    md += [sentence, ""]
    targets = [
        target_row(
            "δ: continuation rescues the failed direct solves",
            "every failure rescued",
            f"{len(rescued)} of {len(fail)} failures rescued",
            len(rescued) == len(fail),
        )
    ]
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}

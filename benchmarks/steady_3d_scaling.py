"""Scaling of the steady 3-D solver: the sheared box from ~1e4 to ~1e6 unknowns, direct and iterative.

The case: the sheared 3-D box of the calibration scene
(granular_fem/scenes/sheared_layer.py): v = γ̇ y e1 between a resting bottom and a
top wall moving at γ̇ H with the confining stress e2·T e2 = -P_wall, the exact
velocity on the x-faces (the iterative option cannot take periodic faces),
free-slip z-faces; Taylor-Hood P2/P1 on n x n x n cubes of 6 tetrahedra; the
thesis's 3-D law (2.29) with the synthetic data's r_g = 0.5 parameters
(φ = 1.5, η = -0.407, μ = 0.1 + 0.6 I^0.4, d_g = 0.01, so I ≈ 0.01; δ = 1e-6)
and the local-equilibrium fabric fixed point. Newton starts from the perturbed
profile v = (y + 0.3 sin πx sin πy sin πz, 0.1 sin πx sin πy, 0) and uniform
p = P_wall, so it has real work to do.

Each (solver, n) runs in a fresh ``mpirun -n RANKS`` process (peak memory =
getrusage's maxrss, summed and maximised over the ranks; wall time of build and
solve; Newton iterations of every momentum solve; Krylov iterations summed).
A solver's ladder stops when the next rung is projected (from the last one, time
∝ N^1.5, memory ∝ N^1.3) beyond --budget seconds or --memory GB, or a rung fails.

Studies of the iterative option (small meshes): ``--delta-study`` (Krylov
iterations against δ, from the perturbed start and from rest) and
``--options-study`` (Krylov iterations against the mesh for the old and new
defaults and alternatives).

    .venv/bin/python benchmarks/steady_3d_scaling.py --quick          # n = 7 only (~1e4 unknowns)
    .venv/bin/python benchmarks/steady_3d_scaling.py                  # the ladder, both solvers
    .venv/bin/python benchmarks/steady_3d_scaling.py --delta-study --options-study --no-ladder

Writes results/benchmarks/steady_3d_scaling.json, results/benchmarks/steady_3d_scaling_*.png
and docs/steady_3d_scaling.md (the tables; the text of the analysis is in this file).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT_JSON = REPO / "results" / "benchmarks" / "steady_3d_scaling.json"
OUT_MD = REPO / "docs" / "steady_3d_scaling.md"
LADDER = (7, 11, 15, 22, 28, 34)  # 1.1e4, 3.8e4, 9.3e4, 2.9e5, 5.8e5, 1.03e6 unknowns

# Variants of the iterative option for the options study: name -> (PETSc overrides, Schur sign)
VARIANTS = {
    "new defaults": ({}, "-"),
    "old defaults (Jacobi smoother, +M_p/η)": (
        {"fieldsplit_u_mg_levels_pc_type": "jacobi", "ksp_gmres_restart": 200},
        "+",
    ),
    "new, Jacobi smoother": ({"fieldsplit_u_mg_levels_pc_type": "jacobi"}, "-"),
    "new, +M_p/η": ({}, "+"),
    "new, hypre BoomerAMG on u": ({"fieldsplit_u_pc_type": "hypre"}, "-"),
    "new, hypre (HMIS, ext+i, P_max 4, θ 0.5)": (
        {
            "fieldsplit_u_pc_type": "hypre",
            "fieldsplit_u_pc_hypre_boomeramg_coarsen_type": "HMIS",
            "fieldsplit_u_pc_hypre_boomeramg_interp_type": "ext+i",
            "fieldsplit_u_pc_hypre_boomeramg_P_max": 4,
            "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5,
        },
        "-",
    ),
    "new, exact (LU) velocity block": ({"fieldsplit_u_pc_type": "lu"}, "-"),
}


# Variants of the velocity block for the linear study: name -> (PETSc overrides, near null space of the
# velocity split: "rigid" (the default: rigid-body modes, block size 3), "translations" (block size 3,
# GAMG's default modes) or "scalar" (the old unblocked split, block size 1))
LINEAR_VARIANTS = {
    "defaults (rigid modes, Chebyshev(4)/Jacobi, threshold 0.02)": ({}, "rigid"),
    "rigid modes, Chebyshev(2)/Jacobi, threshold 0": (
        {"fieldsplit_u_mg_levels_ksp_max_it": 2, "fieldsplit_u_pc_gamg_threshold": 0.0},
        "rigid",
    ),
    "rigid modes, Chebyshev(2)/Jacobi, threshold 0.02": ({"fieldsplit_u_mg_levels_ksp_max_it": 2}, "rigid"),
    "rigid modes, Chebyshev(2)/SOR": (
        {"fieldsplit_u_mg_levels_ksp_max_it": 2, "fieldsplit_u_mg_levels_pc_type": "sor"},
        "rigid",
    ),
    "rigid modes, no prolongator smoothing": ({"fieldsplit_u_pc_gamg_agg_nsmooths": 0}, "rigid"),
    "translations, Chebyshev(2)/SOR, threshold 0.02": (
        {"fieldsplit_u_mg_levels_ksp_max_it": 2, "fieldsplit_u_mg_levels_pc_type": "sor"},
        "translations",
    ),
    "scalar split, Chebyshev(2)/SOR (the previous defaults)": (
        {
            "fieldsplit_u_mg_levels_ksp_max_it": 2,
            "fieldsplit_u_mg_levels_pc_type": "sor",
            "fieldsplit_u_pc_gamg_threshold": 0.0,
        },
        "scalar",
    ),
    "hypre BoomerAMG (translations' block size 3, strong threshold 0.5)": (
        {"fieldsplit_u_pc_type": "hypre", "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5},
        "translations",
    ),
}


def dofs_of(n: int) -> int:
    """Unknowns of P2/P1 on the n³ box: 3 (2n+1)³ + (n+1)³."""
    return 3 * (2 * n + 1) ** 3 + (n + 1) ** 3


# ---------------------------------------------------------------------------
# worker: one case in this (MPI) process
# ---------------------------------------------------------------------------


def _law(delta: float):
    import math

    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw

    # the synthetic data's generating values at r_g = 0.5 (benchmarks/make_synthetic_dem.py)
    return StressLaw.thesis_3d(
        PowerLawFriction(0.1, 0.6, 0.4), 1.5, -0.45 * math.tanh(1.5), d_g=0.01, delta=delta
    )


def _swap_schur_sign(problem, options: dict) -> None:
    """Rebuild the problem's solver with +M_p/η_eff in the preconditioner (the old sign), for comparison."""
    import dataclasses

    import ufl

    from granular_fem.fem import forms
    from granular_fem.fem.solver import NonlinearSolver, iterative_setup

    law, W = problem.law, problem.W
    v, p = ufl.split(problem.w)
    _, q = ufl.TestFunctions(W)
    _, dp = ufl.TrialFunctions(W)
    Dv = ufl.sym(ufl.grad(v))
    Dd = ufl.sqrt(ufl.inner(Dv, Dv) + problem.delta**2)
    eta_eff = law.c * forms.positive_pressure(p, problem.p_min) * law.friction.mu_s * law.phi / (2 * Dd)
    P = ufl.derivative(problem.F, problem.w) + (1.0 / eta_eff) * dp * q * problem.dx
    setup = iterative_setup(W, problem.F, problem.w, problem.delta, problem.p_min, law, problem.dx)
    setup = dataclasses.replace(setup, P=P)
    problem.solver.destroy()
    problem.solver = NonlinearSolver(
        problem.F,
        problem.w,
        problem.boundary.dirichlet,
        options=dict(setup.petsc_options) | options,
        iterative=setup,
    )


def run_case(spec: dict) -> dict:
    """Build and solve one sheared box; return timings, iterations and memory (on rank 0)."""
    import resource

    import numpy as np
    from bench_common import count_krylov, iteration_totals, petsc_phases
    from mpi4py import MPI
    from petsc4py import PETSc

    import granular_fem.fem.steady as steady_module
    from granular_fem.fem import SolveError, SolverOptions
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape

    comm = MPI.COMM_WORLD
    PETSc.Log.begin()
    fabric_s = [0.0]
    local_update = steady_module.SteadyFlow.update_local_fabric

    def timed_fabric(self):
        t = time.perf_counter()
        try:
            return local_update(self)
        finally:
            fabric_s[0] += time.perf_counter() - t

    steady_module.SteadyFlow.update_local_fabric = timed_fabric  # the whole A <- A_ss(L) update, L included
    comm.barrier()
    t0 = time.perf_counter()
    law = _law(spec["delta"])
    options = SolverOptions(
        linear_solver=spec["solver"],
        petsc_options=spec.get("petsc_options") or None,
        continuation_start=spec.get("continuation_start"),
    )
    cfg = ShearedLayer(dim=3, gamma_dot=1.0, P_wall=1.0, n=spec["n"], periodic=False)
    problem = build_sheared_layer(cfg, law, GrainShape(0.5), options, comm)
    if spec.get("schur_sign", "-") == "+":
        _swap_schur_sign(problem, dict(spec.get("petsc_options") or {}))
    if spec["start"] == "perturbed":
        problem.set_initial(
            velocity=lambda x: np.vstack(
                [
                    x[1] + 0.3 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]) * np.sin(np.pi * x[2]),
                    0.1 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]),
                    0 * x[0],
                ]
            )
        )
    else:
        problem.set_initial(velocity=lambda x: 0 * x)
    solver = problem.solver
    krylov = count_krylov(solver)
    comm.barrier()
    t1, c1 = time.perf_counter(), time.process_time()
    status, newton, path = "ok", [], []
    try:
        result = problem.solve()
        newton, path = result.newton_iterations, result.delta_path
        T = problem.mean_stress()
        stress = {"T12": T[0, 1], "T22": T[1, 1], "T33": T[2, 2]}
    except SolveError as exc:
        status, stress = f"failed: {str(exc)[:300]}", {}
    comm.barrier()
    t2 = time.perf_counter()
    # what the machine gave each rank during the solve (1.0: a whole core)
    cpu_over_wall = comm.gather((time.process_time() - c1) / max(t2 - t1, 1e-9), root=0)
    rss = comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, root=0)  # MB (Linux: KB)
    dofs = problem.W.dofmap.index_map.size_global * problem.W.dofmap.index_map_bs
    out = {
        **spec,
        "dofs": int(dofs),
        "ranks": comm.size,
        "status": status,
        "build_s": t1 - t0,
        "solve_s": t2 - t1,
        "total_s": t2 - t0,
        "newton": [int(i) for i in newton],
        **iteration_totals(newton, krylov),
        "krylov_per_newton": (sum(krylov) / max(sum(newton), 1)) if spec["solver"] == "iterative" else None,
        "delta_path": path,
        "stress": stress,
    }
    # per-rank cost of each phase (PETSc's log, rank 0; seconds, messages, reductions)
    out["phases"] = petsc_phases(
        (("pc_apply", "PCApply"), ("mat_mult", "MatMult"), ("orthogonalisation", "KSPGMRESOrthog"))
    )
    out["phases"]["fabric"] = {"time": fabric_s[0]}
    if comm.rank == 0:
        out["maxrss_sum_MB"] = float(sum(rss))
        out["maxrss_max_MB"] = float(max(rss))
        out["loadavg_1min"] = os.getloadavg()[0]
        out["cpu_over_wall"] = [float(x) for x in cpu_over_wall]
    return out


def run_linear(spec: dict) -> list[dict]:
    """Krylov iterations of one linear solve (the first Newton step) for each variant of LINEAR_VARIANTS.

    The box at the perturbed start with the fabric at A_ss of that flow; J, P and
    F assembled once, then each variant's KSP solves J x = F to ksp_rtol.
    """
    from mpi4py import MPI
    from petsc4py import PETSc

    from granular_fem import _compat as C
    from granular_fem.fabric import steady_fabric
    from granular_fem.fem import SolverOptions
    from granular_fem.fem.solver import ITERATIVE_OPTIONS
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.shape import GrainShape

    comm = MPI.COMM_WORLD
    cfg = ShearedLayer(dim=3, gamma_dot=1.0, P_wall=1.0, n=spec["n"], periodic=False)
    options = SolverOptions(linear_solver="iterative")
    problem = build_sheared_layer(cfg, _law(1e-6), GrainShape(0.5), options, comm)
    problem.set_initial(velocity=_perturbed)
    problem.fabric.set(
        steady_fabric(problem.fabric.velocity_gradient(), problem.shape.lam, problem.shape.psi)
    )
    s = problem.solver
    C.petsc_vec(s.u).copy(s.x)
    s._residual(None, s.x, s.b)
    s._jacobian(None, s.x, s.A, s.Pmat)
    u_split = problem.solver.split_is["u"]
    rows = []
    for k, (name, (extra, modes)) in enumerate(LINEAR_VARIANTS.items()):
        if spec.get("variants") and not any(v in name for v in spec["variants"]):
            continue
        prefix = f"linear_{k}_"
        opts = PETSc.Options()
        merged = dict(ITERATIVE_OPTIONS) | extra
        for key, value in merged.items():
            opts[prefix + key] = value
        is_u = PETSc.IS().createGeneral(u_split.getIndices(), comm=comm)
        if modes != "scalar":
            is_u.setBlockSize(3)
        if modes == "rigid":
            is_u.compose("nearnullspace", s.near_nullspace)
        ksp = PETSc.KSP().create(comm)
        ksp.setOptionsPrefix(prefix)
        ksp.setOperators(s.A, s.Pmat)
        ksp.getPC().setType("fieldsplit")
        ksp.getPC().setFieldSplitIS(("u", is_u), ("p", s.split_is["p"]))
        ksp.setFromOptions()
        y = s.b.duplicate()
        t0 = time.perf_counter()
        ksp.solve(s.b, y)
        rows.append(
            {
                "study": "linear",
                "variant": name,
                "n": spec["n"],
                "dofs": int(s.A.getSize()[0]),
                "krylov": int(ksp.getIterationNumber()),
                "reason": int(ksp.getConvergedReason()),
                "solve_s": time.perf_counter() - t0,
                "loadavg_1min": os.getloadavg()[0],
            }
        )
        for key in merged:
            opts.delValue(prefix + key)
        ksp.destroy()
        y.destroy()
    return rows


def _perturbed(x):
    import numpy as np

    return np.vstack(
        [
            x[1] + 0.3 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]) * np.sin(np.pi * x[2]),
            0.1 * np.sin(np.pi * x[0]) * np.sin(np.pi * x[1]),
            0 * x[0],
        ]
    )


# ---------------------------------------------------------------------------
# driver: a fresh mpirun process per case
# ---------------------------------------------------------------------------


def launch(spec: dict, ranks: int, timeout: float) -> dict:
    """Run one case under ``mpirun -n ranks`` and return its record."""
    env = dict(os.environ)
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    cmd = [
        "mpirun",
        "-n",
        str(ranks),
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        json.dumps(spec),
    ]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**spec, "dofs": dofs_of(spec["n"]), "status": f"timeout after {timeout:.0f} s"}
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            rec = json.loads(line[7:])
            return rec | {"process_s": time.perf_counter() - t0} if isinstance(rec, dict) else rec
    tail = (proc.stderr or proc.stdout)[-600:]
    return {**spec, "dofs": dofs_of(spec["n"]), "status": f"crashed (exit {proc.returncode}): {tail}"}


def ladder(solvers, ns, ranks, budget, memory_gb, say) -> list[dict]:
    """The DOF ladder for each solver, stopping where the next rung would exceed the budgets."""
    runs = []
    for solver in solvers:
        last = None
        for n in ns:
            spec = {"study": "ladder", "solver": solver, "n": n, "delta": 1e-6, "start": "perturbed"}
            if last is not None:
                ratio = dofs_of(n) / last["dofs"]
                t_proj = last["total_s"] * ratio**1.5
                m_proj = last["maxrss_sum_MB"] / 1024 * ratio**1.3
                if t_proj > budget or m_proj > memory_gb:
                    runs.append(
                        {
                            **spec,
                            "dofs": dofs_of(n),
                            "status": f"skipped: projected {t_proj:.0f} s, {m_proj:.1f} GB "
                            f"(budget {budget:.0f} s, {memory_gb:g} GB)",
                        }
                    )
                    say(f"{solver:9s} n={n:3d} {runs[-1]['status']}")
                    break
            rec = launch(spec, ranks, timeout=2.5 * budget)
            runs.append(rec)
            say(_line(rec))
            if rec["status"] != "ok":
                break
            last = rec
    return runs


def _line(r: dict) -> str:
    if r.get("status") != "ok":
        return f"{r['solver']:9s} n={r['n']:3d} N={r['dofs']:8d} {r['status'][:200]}"
    kpn = f"{r['krylov_per_newton']:.0f}" if r.get("krylov_per_newton") is not None else "-"
    return (
        f"{r['solver']:9s} n={r['n']:3d} N={r['dofs']:8d} {r['total_s']:7.1f} s (build {r['build_s']:.1f}) "
        f"mem {r['maxrss_sum_MB']:7.0f} MB Newton {r['newton']} Krylov {r['krylov_total']} ({kpn}/Newton) "
        f"delta path {r['delta_path'][:3]}{'...' if len(r['delta_path']) > 3 else ''} "
        f"load {r['loadavg_1min']:.1f}"
    )


def _iterative(n: int, delta: float, start: str) -> dict:
    """The part of a case's spec that names the iterative solver, the mesh n, δ and the start."""
    return {"solver": "iterative", "n": n, "delta": delta, "start": start}


def delta_study(ranks, ns, say) -> list[dict]:
    runs = []
    for start in ("perturbed", "rest"):
        for n in ns:
            for delta in (1e-2, 1e-4, 1e-6):
                for cont in (None, 1e-2):
                    if cont is not None and (start == "perturbed" or delta >= cont):
                        continue
                    spec = {"study": "delta", **_iterative(n, delta, start), "continuation_start": cont}
                    rec = launch(spec, ranks, timeout=1200)
                    runs.append(rec)
                    say(f"[delta {delta:g} start {start} cont {cont}] " + _line(rec))
    return runs


def options_study(ranks, ns, say, variants=None) -> list[dict]:
    runs = []
    for name, (opts, sign) in VARIANTS.items():
        if variants and not any(v in name for v in variants):
            continue
        for n in ns:
            spec = {
                "study": "options",
                "variant": name,
                **_iterative(n, 1e-6, "perturbed"),
                "petsc_options": opts,
                "schur_sign": sign,
            }
            rec = launch(spec, ranks, timeout=1500)
            runs.append(rec)
            say(f"[{name}] " + _line(rec))
    return runs


# ---------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------


def charts(data: dict, out_dir: Path) -> list[Path]:
    from granular_fem.plots import work_precision

    ok = [r for r in data.get("ladder", []) if r.get("status") == "ok"]
    paths = []
    for key, label, name in (
        ("total_s", "wall time [s] (build + solve)", "time"),
        ("maxrss_sum_MB", "peak memory, summed over ranks [MB]", "memory"),
        ("krylov_per_newton", "Krylov iterations per Newton iteration", "krylov"),
    ):
        curves = {}
        for solver in ("direct", "iterative"):
            pts = [(r["dofs"], r[key]) for r in ok if r["solver"] == solver and r.get(key) is not None]
            if pts:
                curves[solver] = tuple(zip(*pts, strict=True))
        if curves:
            paths.append(
                work_precision(
                    curves,
                    out_dir / f"steady_3d_scaling_{name}.png",
                    "unknowns (P2/P1)",
                    label,
                    f"sheared 3-D box, {data['ranks']} ranks: {name}",
                )
            )
    return paths


def _fmt_runs(rows: list[dict], extra: tuple[str, ...] = ()) -> list[str]:
    head = [
        "solver",
        *extra,
        "n",
        "unknowns",
        "status",
        "time [s]",
        "build [s]",
        "peak mem sum/max [MB]",
        "Newton its",
        "Krylov its (per Newton)",
    ]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ok = r.get("status") == "ok"
        ex = [str(r.get(e) if r.get(e) is not None else "-") for e in extra]
        if ok:
            kr = "-" if r["solver"] == "direct" else f"{r['krylov_total']} ({r['krylov_per_newton']:.0f})"
            cells = [
                r["solver"],
                *ex,
                str(r["n"]),
                f"{r['dofs']:,}",
                "ok",
                f"{r['total_s']:.1f}",
                f"{r['build_s']:.1f}",
                f"{r['maxrss_sum_MB']:.0f} / {r['maxrss_max_MB']:.0f}",
                f"{r['newton_total']} {r['newton']}",
                kr,
            ]
        else:
            cells = [r["solver"], *ex, str(r["n"]), f"{r['dofs']:,}", r["status"][:90].replace("|", "/")]
            cells += [""] * (len(head) - len(cells))
        out.append("| " + " | ".join(cells) + " |")
    return out


def _variant(r: dict) -> str:
    opts = r.get("petsc_options") or {}
    return ", ".join(f"{k.removeprefix('fieldsplit_u_')}={v}" for k, v in opts.items()) or "defaults"


def _ph(r: dict, key: str) -> float:
    return r.get("phases", {}).get(key, {}).get("time", float("nan"))


def _setup_md(rows: list[dict]) -> list[str]:
    """The AMG set-up study: one row per (variant, n), PETSc's phases on rank 0."""
    if not rows:
        return []
    head = ["variant (PETSc options over the defaults)", "n", "unknowns", "Newton", "Krylov/Newton"]
    head += ["AMG set-up [s]", "Jacobian assembly [s]", "Krylov incl. set-up [s]", "solve [s]"]
    head += ["peak mem [MB]", "MatMult [Mflop/s]", "CPU/wall", "load"]
    out = [
        "## Cutting the AMG set-up: options tried",
        "",
        "One solve of the box per row, 1 rank, the worker of this script (`--worker`, launched by hand, "
        "records added with `--add-records`), ITERATIVE_OPTIONS as they were before `square_graph` "
        "(the 'defaults' rows) plus the options shown; the rows named 'current defaults' ran with "
        "the options and the Jacobian applied from P as committed. The machine was shared: every rank "
        "got the CPU time/wall time shown, but the memory bandwidth was shared with other jobs, so "
        "the MatMult rate (same work in every row) shows how fast the machine was for that row; "
        "compare times within a similar rate. Set-up = PETSc's PCSetUp (the fieldsplit and GAMG "
        "hierarchy, rebuilt every Newton step).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in sorted(rows, key=lambda r: (r["n"], r.get("variant_order", 0))):
        mm = r.get("phases", {}).get("mat_mult", {})
        rate = mm.get("flops", 0.0) / mm["time"] / 1e6 if mm.get("time") else float("nan")
        cw = r.get("cpu_over_wall") or []
        cells = [
            r.get("variant") or _variant(r),
            str(r["n"]),
            f"{r['dofs']:,}",
            str(r["newton_total"]),
            f"{r['krylov_per_newton']:.1f}",
            f"{_ph(r, 'pc_setup'):.1f}",
            f"{_ph(r, 'jacobian'):.1f}",
            f"{_ph(r, 'ksp_solve'):.1f}",
            f"{r['solve_s']:.1f}",
            f"{r.get('maxrss_sum_MB', float('nan')):.0f}",
            f"{rate:.0f}",
            f"{min(cw):.2f}" if cw else "-",
            f"{r.get('loadavg_1min', float('nan')):.1f}",
        ]
        out.append("| " + " | ".join(cells) + " |")
    return out + [""]


def _large_md(rows: list[dict], setup: list[dict]) -> list[str]:
    """The largest boxes on several ranks with the current defaults (``--large``)."""
    if not rows:
        return []
    head = ["n", "unknowns", "ranks", "status", "solve [s]", "build [s]", "peak mem sum/max [MB]"]
    head += ["Newton its", "Krylov/Newton", "AMG set-up [s]", "Jacobian [s]", "CPU/wall", "load"]
    out = [
        "## The largest box on 2 ranks (current defaults)",
        "",
        "`--large N --ranks 2`: one solve per row with the current ITERATIVE_OPTIONS, in a fresh "
        "`mpirun` process; times on rank 0 (PETSc's phases), memory the peak resident size summed over "
        "the ranks; budget asked by issue 16: ≤ 600 s, ≤ 8 GB.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in sorted(rows, key=lambda r: r["n"]):
        if r.get("status") != "ok":
            cells = [
                str(r["n"]),
                f"{r.get('dofs', dofs_of(r['n'])):,}",
                str(r.get("ranks", "")),
                r["status"][:90],
            ]
            out.append("| " + " | ".join(cells + [""] * (len(head) - len(cells))) + " |")
            continue
        cw = r.get("cpu_over_wall") or []
        cells = [
            str(r["n"]),
            f"{r['dofs']:,}",
            str(r["ranks"]),
            "ok",
            f"{r['solve_s']:.1f}",
            f"{r['build_s']:.1f}",
            f"{r['maxrss_sum_MB']:.0f} / {r['maxrss_max_MB']:.0f}",
            f"{r['newton_total']} {r['newton']}",
            f"{r['krylov_per_newton']:.1f}",
            f"{_ph(r, 'pc_setup'):.1f}",
            f"{_ph(r, 'jacobian'):.1f}",
            f"{min(cw):.2f}" if cw else "-",
            f"{r.get('loadavg_1min', float('nan')):.1f}",
        ]
        out.append("| " + " | ".join(cells) + " |")
    return out + [""] + _large_verdict(rows) + _projection_1e6(rows, setup)


def _large_verdict(rows: list[dict], seconds: float = 600.0, gigabytes: float = 8.0) -> list[str]:
    """Which measured rows meet the budget (wall = build + solve, summed peak memory), and the limits."""
    ok = sorted((r for r in rows if r.get("status") == "ok"), key=lambda r: r["n"])
    if not ok:
        return []
    parts = []
    for r in ok:
        wall, mem = r["build_s"] + r["solve_s"], r["maxrss_sum_MB"] / 1024
        met = wall <= seconds and mem <= gigabytes
        over = f"{wall / seconds:.2f}x the time, {mem / gigabytes:.2f}x the memory"
        verdict = "within the budget" if met else over
        parts.append(f"n = {r['n']} ({r['dofs']:,} unknowns): {wall:.0f} s and {mem:.1f} GB, {verdict}")
    return [
        "**Measured against the budget (≤ 600 s wall, ≤ 8 GB summed):** " + "; ".join(parts) + ". "
        "What bounds it on this machine: memory grows like the unknowns (about 11 kB per unknown summed "
        "over the ranks: the Jacobian's preconditioning matrix, the fieldsplit's copy of its velocity "
        "block, the AMG hierarchy, FGMRES(100)'s 200 vectors), and the time like the unknowns times the "
        "Krylov count, which grows about 1.6x per doubling of n beyond 10⁵ unknowns with GAMG here. "
        "What would remove it: more ranks or nodes for the memory (8 GB holds about 7e5 unknowns), a "
        "smaller FGMRES restart (-ksp_gmres_restart 30 saves about 1.1 GB at 10⁶), and a preconditioner "
        "whose count stays flat for the time.",
        "",
    ]


def _projection_1e6(rows: list[dict], setup: list[dict], n_target: int = 34) -> list[str]:
    """Time and memory of the n = 34 box (1,028,402 unknowns) from the largest measured row, if smaller.

    Local work and memory scale with the unknowns; the Krylov iterations per Newton
    step with the growth per doubling of n measured from the largest 1-rank row with
    the current defaults (set-up study) to the largest row here.
    """
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok or max(r["n"] for r in ok) >= n_target:
        return []
    r = max(ok, key=lambda r: r["n"])
    cur = [s for s in setup if str(s.get("variant", "")).startswith("current defaults") and s["n"] < r["n"]]
    if not cur:
        return []
    c = max(cur, key=lambda s: s["n"])
    g = (r["krylov_per_newton"] / c["krylov_per_newton"]) ** (1.0 / math.log2(r["n"] / c["n"]))
    ratio = dofs_of(n_target) / r["dofs"]
    k_ratio = g ** math.log2(n_target / r["n"])
    iterations = _ph(r, "ksp_solve") - _ph(r, "pc_setup")
    t = (r["total_s"] - iterations) * ratio + iterations * ratio * k_ratio
    mem = r["maxrss_sum_MB"] * ratio
    return [
        f"**n = {n_target} ({dofs_of(n_target):,} unknowns), projected, not run:** from the n = {r['n']} row "
        f"(local work and memory ∝ unknowns, ×{ratio:.2f}; Krylov iterations per Newton step growing "
        f"{g:.2f}x per doubling of n, as from n = {c['n']} on 1 rank ({c['krylov_per_newton']:.1f}) to "
        f"n = {r['n']} ({r['krylov_per_newton']:.1f}), ×{k_ratio:.2f}): about {t:.0f} s and "
        f"{mem / 1024:.1f} GB on 2 ranks, over both budgets (600 s, 8 GB), so it was not attempted.",
        "",
    ]


def markdown(data: dict) -> str:
    L = [
        "# Steady 3-D solver: scaling and the iterative option",
        "",
        "Generated by `benchmarks/steady_3d_scaling.py` (numbers: "
        "`results/benchmarks/steady_3d_scaling.json`). The case, the protocol and how to rerun are in "
        "that script's docstring: the sheared 3-D box of the calibration scene (P2/P1 on n³ cubes of 6 "
        "tetrahedra, exact velocity on the x-faces, r_g = 0.5 law with the fabric fixed point, δ = 1e-6, "
        "a perturbed Newton start), one fresh `mpirun` process per row.",
        "",
        f"Machine: {data['machine']}. **The 2 cores were shared** with other jobs (a DEM run and "
        "other engineers' benchmarks): the 1-minute load average at each run is in the JSON "
        f"(range {data['load_range']}); wall times are therefore inflated, by up to the load/2.",
        "",
        "## DOF ladder",
        "",
        *_fmt_runs(data.get("ladder", [])),
        "",
        "Charts: `results/benchmarks/steady_3d_scaling_{time,memory,krylov}.png`.",
        "",
    ]
    if data.get("krylov"):
        L += [
            "## Iterative solver: Krylov iterations per Newton step against the mesh (current defaults)",
            "",
            "From `benchmarks/bench_krylov.py` (its box ladder; 1 rank, a loaded machine: the load "
            "of each rung is in the JSON).",
            "",
            *_fmt_runs(data["krylov"]),
            "",
        ]
    L += _setup_md(data.get("setup", []))
    L += _large_md(data.get("large", []), data.get("setup", []))
    if data.get("linear"):
        ns = sorted({r["n"] for r in data["linear"] if "n" in r})
        head = ["velocity block variant", *[f"n = {n} ({dofs_of(n):,})" for n in ns]]
        L += [
            "## Velocity-block variants: Krylov iterations of the first Newton step",
            "",
            "`--linear-study`: one linear solve J x = F at the perturbed start (fabric at A_ss of that "
            "flow) to ksp_rtol = 1e-7, per variant (`LINEAR_VARIANTS` in the script); "
            "'PC failed' = the preconditioner broke down (SOR's zero pivot with the rotations).",
            "",
            "| " + " | ".join(head) + " |",
            "|" + "---|" * len(head),
        ]
        for name in LINEAR_VARIANTS:
            cells = []
            for n in ns:
                r = next((r for r in data["linear"] if r.get("variant") == name and r.get("n") == n), None)
                if r is None:
                    cells.append("-")
                elif r["reason"] > 0:
                    cells.append(str(r["krylov"]))
                else:
                    cells.append("PC failed" if r["krylov"] == 0 else f"{r['krylov']} (diverged)")
            L.append("| " + " | ".join([name, *cells]) + " |")
        L.append("")
    if data.get("options"):
        L += [
            "## Iterative option: Krylov iterations against the mesh for the old and new settings",
            "",
            *_fmt_runs(data["options"], extra=("variant",)),
            "",
        ]
    if data.get("delta"):
        L += [
            "## Iterative option: Krylov iterations against δ",
            "",
            *_fmt_runs(data["delta"], extra=("start", "delta", "continuation_start")),
            "",
        ]
    L += ANALYSIS.splitlines()
    return "\n".join(L) + "\n"


ANALYSIS = """## What limits the iterative option, and what was changed

**Why the Krylov solver struggles.** The velocity block of the Jacobian is the
consistent tangent of τ = c p μ(I) φ [N + η (...)], N = D/|D|_δ. Its stiffness
along N itself is only the rate sensitivity, κ = I μ'(I)/μ (about 0.1 at the
I ≈ 0.01 of this case; δ²/|D|² for a constant μ, i.e. zero for a
rate-independent law), against the full secant stiffness across N. In simple
shear N ∝ e1⊗e2 + e2⊗e1, so the soft modes are the shear profiles v1(y) (and
v2(x)): the tangent is an anisotropic operator whose weak direction follows the
flow. Smoothed-aggregation AMG on the velocity block does not resolve that
anisotropy, and its Krylov count grows with the mesh (the ladder tables above
were measured before the velocity block got its vector structure, below).
Replacing the tangent by an isotropic
(Picard, or Picard plus the missing N-stiffness, or a larger δ for the
preconditioner only) operator makes AMG happy but preconditions the soft modes
badly: measured with an exact (LU) solve of such blocks, the outer iterations
were 3-5 times higher than with the tangent itself, and grew faster with the mesh.
So the preconditioning matrix keeps the Jacobian as its velocity block.

**δ.** In the sheared box |D| ≫ δ everywhere once it flows, and Krylov
iterations do not depend on δ from the perturbed start (table above). From
rest, the first Newton step at small δ is where the solver fails: the Jacobian
at rest is a Stokes operator with viscosity ~ c p μ/δ, the residual is of that
size, and a Krylov tolerance relative to it leaves a pressure error ∝ 1/δ
(measured: p in [-222, 181] after the first step at δ = 1e-6 instead of
p ≈ 1; [0.98, 1.02] at δ = 1e-2). Where p < p_min the law has no stiffness and
the next linear solve stagnates. The existing continuation in δ (from 1e4 δ,
triggered by the failure) recovers it; starting the continuation at δ ~ 1e-2 of
the shear rate (`SolverOptions(continuation_start=...)`) does the same without the failed
attempt. The direct solver takes the first step exactly and is unaffected.

**Changes (minimal).**
1. `granular_fem/fem/steady.py`, the iterative P form: the pressure block is
   **-M_p/η_eff** (was +M_p/η_eff). The Schur complement S = -B A⁻¹ Bᵀ of the
   saddle point is negative; with the matching sign the block-triangular
   preconditioned operator has its spectrum clustered on one side of zero, and
   FGMRES needs about half the iterations.
2. `granular_fem/fem/solver.py`, `ITERATIVE_OPTIONS`: SOR instead of Jacobi
   inside the Chebyshev smoother on the AMG levels (about half the iterations again
   on this anisotropic tangent, and less time); `ksp_gmres_restart` 200 → 100
   (FGMRES keeps 2 x restart vectors: 3.2 GB at 1e6 unknowns with 200) and
   `ksp_max_it` 500 → 1000 (the count still grows with the mesh).

Tried and not kept (single linear solves at n = 4-10, r_g = 0.5): hypre
BoomerAMG on the velocity block (similar counts, 2-4 times slower set-up),
GAMG thresholds 0.02-0.25, unsmoothed aggregation, classical GAMG, more smoothing
sweeps, ILU/ASM smoothers, inner GMRES on the velocity block (fewer outer, more
total work), Schur factorisation "full"/"lower"/"diag" (within ±10 % of "upper",
"diag" 2.5 times the count), `selfp` Schur preconditioning.

**The vector structure (this session's change).** The fieldsplit's velocity
IS is now the collapsed velocity space's dofs in node-blocked order (block
size 3; PCFIELDSPLIT needs sorted ISs, and the mixed dofmap numbers a node's
three components consecutively, so the sorted IS is blocked), and the six
rigid-body modes, built from the velocity dof coordinates, are composed on it as
"nearnullspace", which PCFIELDSPLIT attaches to the velocity sub-matrix on every
rebuild (PETSc 3.18 here; the same query exists in later PETSc).
`granular_fem.fem.solver.iterative_setup` builds all of it, for steady and
transient problems alike (periodic sides: the ISs and modes in the reduced
numbering, P_r = Pᵀ P P). The consistent tangent stays the velocity block.
With the rotations in the near null space, SOR on the AMG levels breaks down:
an aggregate of one Dirichlet node (its row decoupled, so a singleton in the
graph) cannot carry six modes on three dofs, its coarse rows are zero, and
SOR's inode block inverse hits a zero pivot (PC failed, tables above);
Jacobi takes 1 on a zero diagonal, so the levels use Chebyshev/Jacobi, with
4 sweeps and a graph threshold of 0.02, the variant with the fewest iterations
and the slowest growth among those that work with the rigid modes (table of
velocity-block variants).

**What still makes the count grow.** The soft direction of the tangent
(stiffness κ ≈ 0.1 along N, κ = δ²/|D|² ≈ 0 for a rate-independent law) is a
property of the operator, not of the grid: AMG's aggregates follow the strong
couplings but the near null space does not contain the soft shear profiles.
Still to try (not done here): a Schur complement that sees the tangent
(`selfp` was tried before; an approximate commutator such as PETSc's LSC),
PCPATCH vertex-star (Vanka-type) smoothing on the velocity levels (PETSc 3.18 here has
PCPATCH, but it needs its discretisation callbacks or a DM, which dolfinx
does not set), and hypre BoomerAMG, whose count grew least in the table of
velocity-block variants but whose set-up cost and memory are higher.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="n = 7 (~1e4 unknowns) only, both solvers")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--n", type=int, nargs="+", default=None, help="mesh ladder (cells per side)")
    ap.add_argument("--solvers", nargs="+", default=["direct", "iterative"])
    ap.add_argument("--budget", type=float, default=600.0, help="seconds a rung may take (projected)")
    ap.add_argument("--memory", type=float, default=8.0, help="GB a rung may take (projected)")
    ap.add_argument("--no-ladder", action="store_true")
    ap.add_argument("--delta-study", action="store_true")
    ap.add_argument("--options-study", action="store_true")
    ap.add_argument("--linear-study", action="store_true", help="first-step Krylov its per AMG variant")
    ap.add_argument("--krylov-json", type=Path, default=None, help="bench_krylov.py's JSON: its box ladder")
    ap.add_argument("--study-n", type=int, nargs="+", default=[4, 7, 11])
    ap.add_argument("--variants", nargs="+", default=None, help="options study: names containing these")
    ap.add_argument("--merge", action="store_true", help="keep the other studies of an existing JSON")
    ap.add_argument(
        "--append",
        action="store_true",
        help="with --merge: add ladder/options rows to the existing ones (same case replaced)",
    )
    ap.add_argument("--large", type=int, nargs="+", default=None, help="boxes of n cells per side on --ranks")
    ap.add_argument(
        "--add-records",
        type=Path,
        nargs="+",
        default=None,
        help="files with the worker's RESULT lines (runs launched by hand): the AMG set-up study",
    )
    ap.add_argument("--out", type=Path, default=OUT_JSON)
    ap.add_argument("--md", type=Path, default=OUT_MD)
    args = ap.parse_args(argv)

    if args.worker:
        from mpi4py import MPI

        spec = json.loads(args.worker)
        rec = run_linear(spec) if spec.get("study") == "linear" else run_case(spec)
        if MPI.COMM_WORLD.rank == 0:
            print("RESULT " + json.dumps(rec, default=float), flush=True)
        return 0

    def say(line: str) -> None:
        print(line, flush=True)

    data = json.loads(args.out.read_text()) if args.merge and args.out.exists() else {}
    data.update(
        ranks=args.ranks,
        machine=f"{platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()}",
    )
    if not args.no_ladder:
        ns = [7] if args.quick else (args.n or list(LADDER))
        rows = ladder(args.solvers, ns, args.ranks, args.budget, args.memory, say)
        if args.append:
            new = {(r["solver"], r["n"]) for r in rows}
            rows = [r for r in data.get("ladder", []) if (r["solver"], r["n"]) not in new] + rows
            rows.sort(key=lambda r: (r["solver"], r["n"]))
        data["ladder"] = rows
    if args.delta_study:
        data["delta"] = delta_study(args.ranks, args.study_n[:2], say)
    if args.options_study:
        rows = options_study(args.ranks, args.study_n, say, args.variants)
        if args.append:
            new = {(r["variant"], r["n"]) for r in rows}
            rows = [r for r in data.get("options", []) if (r["variant"], r["n"]) not in new] + rows
            rows.sort(key=lambda r: (list(VARIANTS).index(r["variant"]), r["n"]))
        data["options"] = rows
    if args.linear_study:
        rows = []
        for n in args.study_n:
            spec = {"study": "linear", "solver": "iterative", "n": n, "variants": args.variants}
            rec = launch(spec, args.ranks, timeout=7200)
            rows += rec if isinstance(rec, list) else [rec]
            say(json.dumps(rows[-1]))
        data["linear"] = rows
    if args.large:
        rows = [r for r in data.get("large", []) if r["n"] not in args.large]
        for n in args.large:
            spec = {"study": "large", "solver": "iterative", "n": n, "delta": 1e-6, "start": "perturbed"}
            rows.append(launch(spec, args.ranks, timeout=2.5 * args.budget))
            say(_line(rows[-1]))
        data["large"] = rows
    if args.add_records:
        rows = data.get("setup", [])
        for path in args.add_records:
            for line in path.read_text().splitlines():
                if line.startswith("RESULT "):
                    rec = json.loads(line[7:])
                    key = (rec["n"], rec.get("variant") or _variant(rec))
                    rows = [r for r in rows if (r["n"], r.get("variant") or _variant(r)) != key] + [rec]
        data["setup"] = rows
    if args.krylov_json:
        data["krylov"] = json.loads(args.krylov_json.read_text())["data"]["box"]
    studies = ("ladder", "delta", "options", "krylov")
    loads = [r["loadavg_1min"] for k in studies for r in data.get(k, []) if "loadavg_1min" in r]
    data["load_range"] = f"{min(loads):.1f}-{max(loads):.1f}" if loads else "n/a"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=1, default=float))
    charts(data, args.out.parent)
    args.md.parent.mkdir(parents=True, exist_ok=True)
    args.md.write_text(markdown(data))
    say(f"wrote {args.out}, {args.md} and the charts")
    return 0


if __name__ == "__main__":
    sys.exit(main())

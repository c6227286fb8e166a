"""Krylov iterations per Newton step against the mesh: does the iterative solver scale?

Two ladders, each rung a fresh process (``mpirun -n RANKS``), the iterative
linear solver with its defaults (``linear_solver="iterative"``:
FGMRES, Schur fieldsplit, GAMG on the node-blocked velocity block with the
rigid-body modes as near null space; granular_fem.fem.solver.iterative_setup):

1. the steady 3-D sheared box of ``benchmarks/steady_3d_scaling.py`` (r_g = 0.5,
   the calibration's law, fabric fixed point, perturbed Newton start, δ = 1e-6),
   n = 4, 8, 16, 22 cells per side (2,312 → 285,542 unknowns);
2. the transient 2-D shear channel (r_g = 0.5, thesis law, periodic sides),
   one BDF1 step (Δt = 0.02) from rest, ny × nx = 16 x 2 → 256 x 32 cells
   (669 → 150,348 unknowns, the mesh doubling both ways).

The target (issue 16): the Krylov iterations per Newton step grow by at most
1.3x per doubling of the cells per side; per doubling means the ratio of
successive rungs raised to 1/log2(h_coarse/h_fine). Each rung also records
PETSc's per-rank time of the phases (assembly, preconditioner set-up, Krylov
iterations, fabric update), from which the projection in the section is made.
Wall times are on a shared 2-core machine: the 1-minute load average of each
rung is recorded beside it.

    .venv/bin/python benchmarks/bench_krylov.py            # both ladders (the box's n = 22 rung: ~1 h)
    .venv/bin/python benchmarks/bench_krylov.py --quick    # channel 16 x 2 only (seconds: the CI smoke run)
    .venv/bin/python benchmarks/run_all.py --only krylov   # the same, into docs/benchmarks.md
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_common import count_krylov, iteration_totals, load_average, petsc_phases  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BOX_LADDER = (4, 8, 16, 22)
CHANNEL_LADDER = ((16, 2), (32, 4), (64, 8), (128, 16), (256, 32))
GROWTH_TARGET = 1.3


# ---------------------------------------------------------------------------
# worker: one channel step in this (MPI) process
# ---------------------------------------------------------------------------


def run_channel(spec: dict) -> dict:
    """One BDF1 step of the channel from rest; Newton and Krylov counts, time, phases (rank 0)."""
    import resource

    from mpi4py import MPI
    from petsc4py import PETSc

    from granular_fem.fem import SolverOptions
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    comm = MPI.COMM_WORLD
    PETSc.Log.begin()
    t0 = time.perf_counter()
    cfg = ShearChannel(
        r_g=0.5,
        start=spec.get("start", "rest"),
        ny=spec["ny"],
        nx=spec["nx"],
        parameters=spec.get("parameters", "thesis"),
    )
    flow = build_shear_channel(
        cfg,
        TimeStepping(dt=spec.get("dt", 0.02), t_end=spec.get("dt", 0.02), scheme="bdf1"),
        SolverOptions(linear_solver=spec.get("solver", "iterative"), petsc_options=spec.get("petsc_options")),
        comm=comm,
    )
    solver, newton = flow.solver, []
    krylov = count_krylov(solver, newton)
    comm.barrier()
    t1, c1 = time.perf_counter(), time.process_time()
    status = "ok"
    try:
        info = flow.step()
        halvings = info.halvings
    except Exception as exc:  # noqa: BLE001  (a failed rung is a row of the table)
        status, halvings = f"failed: {str(exc)[:200]}", None
    comm.barrier()
    t2 = time.perf_counter()
    # what the machine gave each rank during the solve (1.0: a whole core)
    cpu_over_wall = comm.gather((time.process_time() - c1) / max(t2 - t1, 1e-9), root=0)
    rss = comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, root=0)
    red = solver.snes.getFunction()[0].getSize()
    out = {
        **spec,
        "case": "channel",
        "dofs": int(flow.W.dofmap.index_map.size_global * flow.W.dofmap.index_map_bs),
        "reduced_dofs": int(red),
        "ranks": comm.size,
        "status": status,
        "halvings": halvings,
        "build_s": t1 - t0,
        "solve_s": t2 - t1,
        "newton": newton,
        **iteration_totals(newton, krylov),
        "krylov_per_newton": sum(krylov) / max(sum(newton), 1),
        "ksp_type": solver.snes.getKSP().getType(),
        "phases": petsc_phases(),
    }
    if comm.rank == 0:
        out["maxrss_sum_MB"] = float(sum(rss))
        out["loadavg_1min"] = os.getloadavg()[0]
        out["cpu_over_wall"] = [float(x) for x in cpu_over_wall]
    return out


# ---------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------


def _launch(args: list[str], ranks: int, timeout: float) -> dict | str:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    cmd = ["mpirun", "-n", str(ranks), sys.executable, *args]
    try:
        proc = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"timeout after {timeout:.0f} s"
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    return f"crashed (exit {proc.returncode}): {(proc.stderr or proc.stdout)[-400:]}"


def box_rung(n: int, ranks: int, timeout: float) -> dict:
    """One rung of the box ladder through steady_3d_scaling's worker."""
    from steady_3d_scaling import dofs_of

    spec = {"study": "krylov", "solver": "iterative", "n": n, "delta": 1e-6, "start": "perturbed"}
    rec = _launch(
        [str(REPO / "benchmarks" / "steady_3d_scaling.py"), "--worker", json.dumps(spec)], ranks, timeout
    )
    if isinstance(rec, str):
        return {**spec, "case": "box", "dofs": dofs_of(n), "ranks": ranks, "status": rec}
    return rec | {"case": "box"}


def channel_rung(
    ny: int, nx: int, ranks: int, timeout: float, solver: str = "iterative", extra: dict | None = None
) -> dict:
    """One rung of the channel ladder in a fresh process (``extra``: parameters, start of the scene)."""
    spec = {"ny": ny, "nx": nx, "solver": solver, **(extra or {})}
    rec = _launch([str(Path(__file__).resolve()), "--worker", json.dumps(spec)], ranks, timeout)
    if isinstance(rec, str):
        return {**spec, "case": "channel", "ranks": ranks, "status": rec}
    return rec


def growth(rows: list[dict], size_key) -> list[float | None]:
    """Per-doubling growth of the Krylov count between successive ok rungs (None for the first)."""
    out, last = [], None
    for r in rows:
        if r.get("status") != "ok":
            out.append(None)
            continue
        if last is None:
            out.append(None)
        else:
            doublings = math.log2(size_key(r) / size_key(last))
            out.append((r["krylov_per_newton"] / last["krylov_per_newton"]) ** (1.0 / doublings))
        last = r
    return out


def _table(rows: list[dict], label, size_key) -> list[str]:
    """The rungs of one ladder: the iterative solver's, then MUMPS's (Newton iterations to compare)."""
    out = _solver_table([r for r in rows if r.get("solver", "iterative") == "iterative"], label, size_key)
    direct = [r for r in rows if r.get("solver") == "direct"]
    if direct:
        out += ["", "The same rungs with MUMPS (Newton iterations for comparison):", ""]
        out += _solver_table(direct, label, size_key, krylov=False)
    return out


def _solver_table(rows: list[dict], label, size_key, krylov: bool = True) -> list[str]:
    head = ["mesh", "unknowns", "status", "Newton its", "Krylov its", "per Newton", "growth per doubling"]
    head += ["build [s]", "solve [s]", "peak mem sum [MB]", "load", "CPU/wall"]
    if not rows:
        return ["(no rung in this run)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r, gr in zip(rows, growth(rows, size_key), strict=True):
        if r.get("status") != "ok":
            cells = [label(r), f"{r.get('dofs', 0):,}", r["status"][:80].replace("|", "/")]
            out.append("| " + " | ".join(cells + [""] * (len(head) - len(cells))) + " |")
            continue
        cells = [
            label(r),
            f"{r['dofs']:,}",
            "ok",
            str(r["newton_total"]),
            str(r["krylov_total"]) if krylov else "-",
            f"{r['krylov_per_newton']:.1f}" if krylov else "-",
            "-" if gr is None or not krylov else f"{gr:.2f}",
            f"{r['build_s']:.1f}",
            f"{r['solve_s']:.1f}",
            f"{r.get('maxrss_sum_MB', float('nan')):.0f}",
            f"{r.get('loadavg_1min', float('nan')):.1f}",
            f"{min(r['cpu_over_wall']):.2f}" if r.get("cpu_over_wall") else "-",
        ]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _target(name: str, rows: list[dict], size_key, asked: str, min_dofs: int, quick: bool = False) -> dict:
    rows = [r for r in rows if r.get("solver", "iterative") == "iterative"]
    ok = [r for r in rows if r.get("status") == "ok"]
    gr = [x for x in growth(rows, size_key) if x is not None]
    span = f"{ok[0]['dofs']:,} → {ok[-1]['dofs']:,} unknowns" if ok else "no rung ran"
    worst = max(gr) if gr else None
    measured = f"max {worst:.2f}x per doubling over {span}" if worst is not None else span
    failed = [r for r in rows if r.get("status") != "ok"]
    note = "; ".join(f"{r.get('dofs', '?')}: {r['status'][:60]}" for r in failed)
    return {
        "target": f"{name}: Krylov its per Newton grow ≤ {GROWTH_TARGET}x per doubling",
        "asked": asked,
        "measured": measured,
        "met": None
        if quick
        else bool(
            ok and worst is not None and worst <= GROWTH_TARGET and not failed and ok[-1]["dofs"] >= min_dofs
        ),
        "note": "quick run: one rung, no growth measured" if quick else note,
    }


def _say(case: str, r: dict) -> None:
    keys = ("n", "ny", "nx", "dofs", "status", "newton", "krylov_per_newton", "solve_s", "loadavg_1min")
    print(case, json.dumps({k: r[k] for k in keys if k in r}), flush=True)


def run(
    quick: bool = False,
    ranks: int = 1,
    box_ns=None,
    channel_meshes=None,
    timeout: float = 7200.0,
    partial: Path | None = None,
    channel_solvers=("iterative", "direct"),
) -> dict:
    """Both ladders; the run_all section (markdown, data, targets), written to ``partial`` after each rung."""
    box_ns = (() if quick else BOX_LADDER) if box_ns is None else box_ns
    if channel_meshes is None:
        channel_meshes = CHANNEL_LADDER[:1] if quick else CHANNEL_LADDER
    if quick:
        channel_solvers = ("iterative",)
    load0 = load_average()
    box, channel = [], []
    res = _section(quick, ranks, box, channel, load0)
    for ny, nx in channel_meshes:
        for solver in channel_solvers:
            channel.append(channel_rung(ny, nx, ranks, timeout, solver))
            _say("channel", channel[-1])
            res = _section(quick, ranks, box, channel, load0, partial)
    for n in box_ns:
        box.append(box_rung(n, ranks, timeout))
        _say("box", box[-1])
        res = _section(quick, ranks, box, channel, load0, partial)
    return res


def _section(quick, ranks, box, channel, load0, partial: Path | None = None, calibrated=None) -> dict:
    calibrated = calibrated or []
    data = {"ranks": ranks, "box": box, "channel": channel, "load_before_after": [load0, load_average()]}
    if calibrated:
        data["channel_calibrated"] = calibrated
    res = {
        "name": "bench_krylov",
        "markdown": markdown(data),
        "data": data,
        "targets": [
            _target("3-D box", box, lambda r: r["n"], "2,312 → ≥ 285,542 unknowns", 285_542, quick),
            _target("2-D channel", channel, lambda r: r["ny"], "669 → ≥ 150,000 unknowns", 150_000, quick),
        ]
        + (
            [
                _target(
                    "2-D channel, calibrated μ(I)",
                    calibrated,
                    lambda r: r["ny"],
                    "669 → ≥ 150,000 unknowns",
                    150_000,
                    quick,
                )
            ]
            if calibrated
            else []
        ),
        "figures": [],
    }
    if partial is not None:
        partial.parent.mkdir(parents=True, exist_ok=True)
        partial.write_text(json.dumps(res, indent=1, default=float))
    return res


#: assumptions of the cluster projection (stated in the section)
CLUSTER = {
    "unknowns": 1e8,
    "ranks": 1024,
    "allreduce_latency_s": 5e-6,  # one MPI_Allreduce of a few doubles per tree level (InfiniBand-class)
    "reductions_per_iteration": 52,  # FGMRES(100): ~50 dot products (classical Gram-Schmidt, one reduction
    # each in PETSc's default) + 2 norms, averaged over a restart cycle
    "halo_per_iteration_s": 2e-4,  # neighbour exchanges of the MatMults in one V-cycle + the outer product
    "setup_overhead": 1.5,  # GAMG set-up per dof, many ranks against one (coarse levels, repartitioning)
}


def projection(rows: list[dict], cluster: dict = CLUSTER) -> dict | None:
    """The time of a steady box solve of ``cluster['unknowns']`` on ``cluster['ranks']`` ranks.

    From the largest ok box rung: per-dof, per-rank costs of assembly
    (residual + Jacobian), AMG set-up, one Krylov iteration and one fabric
    update, scaled to N/P unknowns per rank (weak scaling of the local work);
    the Krylov count extrapolated with the worst measured growth per doubling;
    communication added per Krylov iteration (reductions x latency x log2 P,
    plus halo exchanges); the Newton and fabric iteration counts as measured.
    """
    ok = [r for r in rows if r.get("status") == "ok" and r.get("phases")]
    if not ok:
        return None
    r = ok[-1]
    ph = {k: v.get("time", 0.0) for k, v in r["phases"].items()}
    n_local = r["dofs"] / r["ranks"]
    newton, krylov = max(r["newton_total"], 1), max(r["krylov_total"], 1)
    fabric_calls = max(len(r["newton"]) - 1, 1)
    per_dof = {
        "assembly": (ph["residual"] + ph["jacobian"]) / newton / n_local,
        "pc_setup": ph["pc_setup"] / newton / n_local,
        "iteration": max(ph["ksp_solve"] - ph["pc_setup"], 0.0) / krylov / n_local,
        "fabric": ph["fabric"] / fabric_calls / n_local,
    }
    N, P = cluster["unknowns"], cluster["ranks"]
    nP = N / P
    gr = [x for x in growth(rows, lambda x: x["n"]) if x is not None]
    g = max(gr) if gr else 1.0
    n_side = next(n for n in range(1, 100000) if 3 * (2 * n + 1) ** 3 + (n + 1) ** 3 >= N)
    k = r["krylov_per_newton"] * g ** math.log2(n_side / r["n"])
    comm_it = cluster["reductions_per_iteration"] * cluster["allreduce_latency_s"] * math.log2(P)
    comm_it += cluster["halo_per_iteration_s"]
    t = {
        "assembly": newton * per_dof["assembly"] * nP,
        "amg set-up": newton * per_dof["pc_setup"] * nP * cluster["setup_overhead"],
        "Krylov iterations (local work)": newton * k * per_dof["iteration"] * nP,
        "communication": newton * k * comm_it,
        "fabric update": fabric_calls * per_dof["fabric"] * nP,
    }
    return {
        "from": {"n": r["n"], "dofs": r["dofs"], "ranks": r["ranks"], "load": r.get("loadavg_1min")},
        "per_dof_s": per_dof,
        "growth_per_doubling": g,
        "n_side": n_side,
        "krylov_per_newton": k,
        "newton": newton,
        "fabric_calls": fabric_calls,
        "times_s": t,
        "total_s": sum(t.values()),
        "cluster": cluster,
    }


def _projection_md(pr: dict | None) -> list[str]:
    if pr is None:
        return ["(no box rung with PETSc phase times ran: no projection)", ""]
    c, f = pr["cluster"], pr["from"]
    lines = [
        f"**Projection: a {c['unknowns']:.0e}-unknown steady box (n = {pr['n_side']}) "
        f"on {c['ranks']} ranks.** From the largest rung measured (n = {f['n']}, {f['dofs']:,} unknowns, "
        f"{f['ranks']} rank(s), load {f['load']:.1f}: per-dof costs inflated by the load, so the projection "
        "is pessimistic by up to that factor over 2 cores) the per-rank, per-dof costs: "
        + ", ".join(f"{k} {v * 1e6:.2f} µs" for k, v in pr["per_dof_s"].items())
        + f". Krylov iterations per Newton step extrapolated from {f['n']} to {pr['n_side']} cells per side "
        f"with the worst measured growth per doubling ({pr['growth_per_doubling']:.2f}x): "
        f"{pr['krylov_per_newton']:.0f}; {pr['newton']} Newton steps and {pr['fabric_calls']} fabric updates "
        "as measured. Assumptions: the local work per rank scales with N/P "
        f"({c['unknowns'] / c['ranks']:.2g} unknowns per rank, weak scaling of assembly, smoothing and "
        f"MatMult); an MPI_Allreduce costs {c['allreduce_latency_s'] * 1e6:.0f} µs per tree level "
        f"(log2 P = {math.log2(c['ranks']):.0f} levels), {c['reductions_per_iteration']} per FGMRES(100) "
        f"iteration; halo exchanges {c['halo_per_iteration_s'] * 1e3:.1f} ms per iteration; GAMG set-up "
        f"{c['setup_overhead']}x its serial per-dof cost (coarse levels on few ranks).",
        "",
        "| phase | projected time [s] |",
        "|---|---|",
        *[f"| {k} | {v:.0f} |" for k, v in pr["times_s"].items()],
        f"| **total** | **{pr['total_s']:.0f}** |",
        "",
    ]
    return lines


def _direct_newton(data: dict, r: dict) -> str:
    for d in data["channel"]:
        if d.get("solver") == "direct" and d["ny"] == r["ny"] and d.get("status") == "ok":
            return str(d["newton"])
    return "not run"


def _notes(data: dict) -> list[str]:
    """What the ladders show and what this run leaves unmeasured (from the data, not by hand)."""
    lines = []
    ch = [
        r for r in data["channel"] if r.get("status") == "ok" and r.get("solver", "iterative") == "iterative"
    ]
    hard = [r for r in ch if r["newton"] and max(r["newton"]) > 15]
    if hard:
        lines += [
            "Channel rungs whose first coupling pass needs many Newton iterations ("
            + ", ".join(f"{r['ny']} x {r['nx']}: {r['newton']}" for r in hard)
            + ") are hard nonlinear steps from rest (MUMPS: "
            + ", ".join(f"{r['ny']} x {r['nx']}: {_direct_newton(data, r)}" for r in hard)
            + "); their Krylov count per Newton step measures those iterates, not the mesh.",
            "",
        ]
    gr = [x for x in growth(ch, lambda r: r["ny"]) if x is not None]
    if gr and max(gr) > GROWTH_TARGET:
        lines += [
            "The channel's count is not bounded. Its law has a constant μ (rate-independent), so the "
            "tangent has no stiffness along N = D/|D|_δ (δ²/|D|² only): the soft shear modes are held by "
            "the inertia ρ/Δt alone, which at fixed Δt falls against the viscous stiffness like h². That "
            "near-singular, flow-aligned operator is what GAMG with the rigid-body modes does not capture "
            "(the likely cause, not isolated by a measurement here; the calibrated channel's rate-dependent "
            "μ(I) keeps a stiffness κ = I μ'/μ along N, and its count is bounded, below).",
            "",
        ]
    box = [r for r in data["box"] if r.get("status") == "ok"]
    gb = [x for x in growth(box, lambda r: r["n"]) if x is not None]
    if gb and max(gb) > GROWTH_TARGET:
        lines += [
            f"The box's count grows by up to {max(gb):.2f}x per doubling on the last rung. GAMG aggregates "
            "on the squared graph on every level (`pc_gamg_square_graph 10`, `ITERATIVE_OPTIONS`): that "
            "cut its set-up 3.9x at n = 16 (docs/steady_3d_scaling.md) for slightly more iterations per "
            "Newton step. With squaring on the first level only (PETSc's default) the same ladder gave 34.9, "
            "40.9, 46.7, 52.7 (growth 1.17, 1.14, 1.30) but a slower solve (228 s against 118 s at "
            "n = 16, one rank, docs/steady_3d_scaling.md): the iterations are not what limits the time. "
            "A flatter count would need a stronger smoother along the shear gradient or another AMG "
            "(hypre BoomerAMG is installed; not tried with these settings).",
            "",
        ]
    big_box = max((r["dofs"] for r in data["box"] if r.get("status") == "ok"), default=0)
    big_ch = max((r["dofs"] for r in ch), default=0)
    missing = []
    if big_box < 285_542:
        missing.append(f"the box beyond {big_box:,} unknowns (asked: ≥ 285,542, and ≥ 10⁶ on 2 ranks)")
    if big_ch < 150_000:
        missing.append(
            f"the thesis (constant-μ) channel beyond {big_ch:,} unknowns (asked: ≥ 150,000; its count is "
            "not bounded, above; the calibrated channel's ladder reaches it)"
        )
    if missing:
        lines += [
            "**Not measured in this run:** "
            + "; ".join(missing)
            + ". The 1 → 2 ranks speed-up of the iterative solver is in section 7, the largest box on "
            "2 ranks in docs/steady_3d_scaling.md.",
            "",
        ]
    return lines


#: the calibrated channel rungs: the rate-dependent μ(I) of the 2-D DEM, from the linear profile
CALIBRATED = {"parameters": "calibrated", "start": "linear"}


def _calibrated_md(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    return [
        "The same channel with the calibrated, rate-dependent μ(I) (`ShearChannel(parameters='calibrated')`, "
        "μ = μ_s + μ_1 I^0.4), one BDF1 step (Δt = 0.02) from the linear profile (`--calibrated-channel`):",
        "",
        *_solver_table(rows, lambda r: f"{r['ny']} x {r['nx']}", lambda r: r["ny"]),
        "",
        _calibrated_sentence(rows),
        "",
    ]


def _calibrated_sentence(rows: list[dict]) -> str:
    gr = [x for x in growth(rows, lambda r: r["ny"]) if x is not None]
    if not gr:
        return ""
    worst = max(gr)
    if worst <= GROWTH_TARGET:
        return (
            f"The count grows by at most {worst:.2f}x per doubling: with a rate-dependent law the tangent "
            "keeps a stiffness along N (κ = I μ'/μ) and the count is bounded (target met on this ladder); "
            "what defeats the preconditioner in the thesis channel is the law's rate independence, not the "
            "channel or its periodic sides."
        )
    return f"The count grows by up to {worst:.2f}x per doubling (target {GROWTH_TARGET}x: not met)."


def _machine_sentence(data: dict) -> str:
    """What the machine gave the rungs: CPU/wall per rank where recorded, else the load average."""
    rungs = [r for r in data["box"] + data["channel"] if r.get("status") == "ok"]
    ratios = [min(r["cpu_over_wall"]) for r in rungs if r.get("cpu_over_wall")]
    la = data["load_before_after"]
    if ratios and len(ratios) == len(rungs) and min(ratios) >= 0.9:
        return (
            f"every rank of every rung got at least {min(ratios):.2f} of a core (CPU time / wall time of "
            "the solve, column CPU/wall), so the times are the code's, on this 2-core machine."
        )
    text = (
        f"**a loaded machine** (1-minute load {la[0]:.1f} → {la[1]:.1f} on 2 cores, shared with other "
        "engineers' runs): the iteration counts are the result, the times only say the order of magnitude"
    )
    if ratios:
        text += (
            f"; CPU/wall (what a rank got of a core) {min(ratios):.2f}-{max(ratios):.2f} where recorded "
            "(rungs without it ran before it was recorded)"
        )
    return text + "."


def markdown(data: dict) -> str:
    """The section of docs/benchmarks.md: the two ladders' tables."""
    lines = [
        "## 8. Krylov iterations against the mesh (iterative solver)",
        "",
        f"`benchmarks/bench_krylov.py`, {data['ranks']} rank(s), one fresh process per rung; "
        + _machine_sentence(data)
        + f" Target: ≤ {GROWTH_TARGET}x per doubling of the cells per side.",
        "",
        "3-D sheared box (steady, r_g = 0.5, the calibration's law, fabric fixed point, perturbed start):",
        "",
        *_table(data["box"], lambda r: f"n = {r['n']}", lambda r: r["n"]),
        "",
        "2-D shear channel (one BDF1 step from rest, Δt = 0.02, r_g = 0.5, periodic sides):",
        "",
        *_table(data["channel"], lambda r: f"{r['ny']} x {r['nx']}", lambda r: r["ny"]),
        "",
        *_calibrated_md(data.get("channel_calibrated", [])),
        *_projection_md(projection(data["box"])),
        *_notes(data),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--box", type=int, nargs="*", default=None, help="box ladder (cells per side)")
    ap.add_argument(
        "--channel", type=int, nargs="*", default=None, help="channel ladder: ny values (nx = ny/8)"
    )
    ap.add_argument(
        "--out", type=Path, default=REPO / "results" / "benchmarks" / "bench_krylov_standalone.json"
    )
    ap.add_argument("--channel-solvers", nargs="+", default=["iterative", "direct"])
    ap.add_argument("--markdown-from", type=Path, default=None, help="print the section from a stored JSON")
    ap.add_argument(
        "--calibrated-channel",
        type=int,
        nargs="*",
        default=None,
        help="with --merge-into: calibrated rungs (ny)",
    )
    ap.add_argument(
        "--merge-into",
        type=Path,
        default=None,
        help="stored summary (results/benchmarks/bench_krylov.json): replace its box ladder by this run's "
        "(--box) and keep its channel ladder, the section regenerated",
    )
    args = ap.parse_args(argv)
    if args.markdown_from:
        res = json.loads(args.markdown_from.read_text())
        print(markdown(res["data"]))
        return 0
    if args.worker:
        from mpi4py import MPI

        rec = run_channel(json.loads(args.worker))
        if MPI.COMM_WORLD.rank == 0:
            print("RESULT " + json.dumps(rec, default=float), flush=True)
        return 0
    meshes = None if args.channel is None else [(ny, max(ny // 8, 1)) for ny in args.channel]
    if args.merge_into:
        stored = json.loads(args.merge_into.read_text())
        data = dict(stored["data"])
        if args.box:
            new = run(False, args.ranks, args.box, [], partial=args.out)
            data["box"] = new["data"]["box"]
            data["load_before_after"] = new["data"]["load_before_after"]
        if args.calibrated_channel:
            rows = []
            for ny in args.calibrated_channel:
                rows.append(channel_rung(ny, max(ny // 8, 1), args.ranks, 7200.0, extra=CALIBRATED))
                _say("channel (calibrated)", rows[-1])
            data["channel_calibrated"] = rows
        res = _section(
            False,
            args.ranks,
            data["box"],
            data["channel"],
            data["load_before_after"][0],
            calibrated=data.get("channel_calibrated"),
        )
        stored.update(markdown=markdown(data), data=data, targets=res["targets"])
        stored["date"] = (
            f"{stored['date'].split(' ')[0]} (box ladder rerun {time.strftime('%Y-%m-%dT%H:%M:%S')})"
        )
        args.merge_into.write_text(json.dumps(stored, indent=1, default=float))
        print(stored["markdown"])
        return 0
    res = run(
        args.quick, args.ranks, args.box, meshes, partial=args.out, channel_solvers=args.channel_solvers
    )
    print(res["markdown"])
    for t in res["targets"]:
        print(t)
    return 0


if __name__ == "__main__":
    sys.exit(main())

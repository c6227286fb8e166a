"""Item 6: where the time of one transient step of the channel goes, against one linear Stokes solve.

The channel scene (r_g = 0.5, "unit" weight, linear start, Δt = 0.05, implicit
coupling, exponential fabric update) on its default mesh (16 x 2 cells) and
on finer ones. One step is ``TransientFlow.step`` followed by what the scene
does after it (``run_channel``'s record: wall traction and mean fabric; the
XDMF output). The pieces are timed without touching the package:

* PETSc's own log events (wall clock): ``SNESFunctionEval`` (residual
  assembly), ``SNESJacobianEval`` (Jacobian assembly and the periodic
  reduction PᵀJP), ``KSPSolve`` (MUMPS factorisation and solve), ``SNESSolve``;
* ``time.perf_counter`` wrappers, installed on the flow's objects for the run
  (instance attributes; the fabric model's ``advance`` patched
  and restored): the fabric update (L at the DG nodes, the exponential
  update, reading and writing A), the per-step diagnostics (dissipation,
  roughness), the record callback, ``XDMFSeries.write``.

Baseline: one plain linear Stokes solve on the same mixed space, the same
boundary data and the same periodic constraint (viscosity 1; one Newton step
of a linear residual with the same SNES/MUMPS options: residual, Jacobian,
factorisation, solve), median of repeats in the same run, before and after
the steps.
"""

from __future__ import annotations

import contextlib
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_common import chart, g, say, table, target_row

NAME = "bench_breakdown"
EVENTS = ("SNESSolve", "SNESFunctionEval", "SNESJacobianEval", "KSPSolve", "PCSetUp", "PCApply")


_LOGGING = []


def _log_begin() -> None:
    """Start PETSc's default logging once per process (a second PetscLogDefaultBegin is not a no-op)."""
    from petsc4py import PETSc

    if not _LOGGING:
        PETSc.Log.begin()
        _LOGGING.append(True)


def _events() -> dict:
    from petsc4py import PETSc

    return {e: PETSc.Log.Event(e).getPerfInfo()["time"] for e in EVENTS}


class Clock:
    """Accumulated wall time per label (perf_counter)."""

    def __init__(self):
        self.t: dict[str, float] = {}

    def wrap(self, label: str, fn):
        def wrapped(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.t[label] = self.t.get(label, 0.0) + time.perf_counter() - t0

        return wrapped

    def take(self) -> dict:
        out, self.t = self.t, {}
        return out


@contextlib.contextmanager
def patched_advance(clock: Clock, flow):
    model = type(flow.fabric_model)  # the class: a frozen model takes no instance attribute
    original = model.advance
    model.advance = clock.wrap("fabric: exponential update", original)
    try:
        yield
    finally:
        model.advance = original


def stokes_baseline(flow, repeats: int) -> dict:
    """Median cost of one linear Stokes solve (Taylor-Hood, MUMPS) on the flow's space and constraint."""
    import ufl
    from dolfinx import fem

    from granular_fem.fem.solver import NonlinearSolver

    W = flow.W
    w = fem.Function(W)
    u, p = ufl.split(w)
    v, q = ufl.split(flow.F.arguments()[0])  # the flow's own test function (its traction term uses it)
    dx = flow.dx
    F = (
        2.0 * ufl.inner(ufl.sym(ufl.grad(u)), ufl.sym(ufl.grad(v))) * dx
        - p * ufl.div(v) * dx
        - q * ufl.div(u) * dx
    )
    if flow.boundary.traction != 0:
        F = F - flow.boundary.traction
    solver = NonlinearSolver(
        F, w, flow.boundary.dirichlet, prefix="bench_stokes_", options={}, constraint=flow.constraint
    )
    solver.solve()  # warm-up (symbolic factorisation, JIT)
    walls, cpus, parts = [], [], []
    for _ in range(repeats):
        w.x.array[:] = 0.0
        w.x.scatter_forward()
        e0 = _events()
        t0, c0 = time.perf_counter(), time.process_time()
        its = solver.solve()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        e1 = _events()
        parts.append({k: e1[k] - e0[k] for k in EVENTS})
    solver.destroy()
    med = {k: statistics.median(p[k] for p in parts) for k in EVENTS}
    return {"wall": statistics.median(walls), "cpu": statistics.median(cpus), "newton": its, "events": med}


def scene_flow(ny: int, nx: int, dt: float):
    """The channel scene's linear start (r_g = 0.5, 'unit') on ny x nx cells."""
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes import shear_channel as sc

    cfg = sc.ShearChannel(r_g=0.5, ny=ny, nx=nx, start="linear")
    return sc.build_shear_channel(cfg, TimeStepping(dt=dt, t_end=1e3 * dt))


def smooth_flow(dt: float):
    """The well-posed smooth start of the BDF-order test (power-law μ(I), 1 x 8 cells), after one step."""
    from granular_fem.verification.smooth_start import smooth_start

    return smooth_start("bdf2", dt, dt)


def breakdown(
    label: str,
    make_flow,
    n_steps: int,
    repeats: int,
    output: bool = True,
    max_degraded: int = 1,
    dt: float = 0.05,
) -> dict:
    """Time ``n_steps`` steps after a warm-up step; steps that needed a halving are kept apart.

    A step that fails and is retried with Δt/2 (``StepInfo.halvings``) is not a
    typical step: it is listed under ``degraded`` and the run stops after
    ``max_degraded`` of them (on fine meshes the linear start breaks down early).
    """
    from granular_fem.fem.output import FIELD_NAMES, XDMFSeries, fabric_fields

    _log_begin()
    flow = make_flow()
    dofs = int(flow.W.dofmap.index_map.size_global * flow.W.dofmap.index_map_bs)
    base_before = stokes_baseline(flow, repeats)
    clock = Clock()
    fab = flow.fabric
    fab.velocity_gradient = clock.wrap("fabric: L at the DG nodes", fab.velocity_gradient)
    fab.values = clock.wrap("fabric: read/write A", fab.values)
    fab.set = clock.wrap("fabric: read/write A", fab.set)
    flow._diag.evaluate = clock.wrap("diagnostics (dissipation, ill-posedness)", flow._diag.evaluate)
    flow._diag.roughness = clock.wrap("diagnostics (roughness)", flow._diag.roughness)
    tmp = tempfile.mkdtemp(prefix="gf_bench_")
    writer = None
    if output:
        import ufl

        v, p = ufl.split(flow.w)
        fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["pressure"]: p, FIELD_NAMES["stress"]: flow.stress}
        fields[FIELD_NAMES["dissipation"]] = flow.dissipation_field
        fields[FIELD_NAMES["fabric"]] = flow.fabric.A
        fields.update(fabric_fields(flow.fabric.A))
        writer = XDMFSeries(Path(tmp) / "bench.xdmf", flow.domain.mesh, fields)
        writer.write(0.0)
    steps, degraded = [], []
    with patched_advance(clock, flow):
        for k in range(n_steps + 1):
            e0 = _events()
            c0 = time.process_time()
            t0 = time.perf_counter()
            info = flow.step(dt)
            t_step = time.perf_counter() - t0
            c_step = time.process_time() - c0
            e1 = _events()
            t1 = time.perf_counter()
            flow.boundary_traction("top")
            flow.mean_fabric()
            t_record = time.perf_counter() - t1
            t_out = 0.0
            if writer is not None:
                t2 = time.perf_counter()
                writer.write(flow.t)
                t_out = time.perf_counter() - t2
            cpu = time.process_time() - c0
            pieces = clock.take()
            if k == 0:
                continue  # the first step is BDF1 from the initial state and warms the caches
            ev = {e: e1[e] - e0[e] for e in EVENTS}
            if info.halvings:
                degraded.append(
                    {"t": flow.t, "step": t_step, "halvings": info.halvings, "newton": info.newton_iterations}
                )
                if len(degraded) >= max_degraded:
                    break
                continue
            steps.append(
                {
                    "t": flow.t,
                    "step": t_step,
                    "step_cpu": c_step,
                    "record": t_record,
                    "output": t_out,
                    "cpu_step_record_output": cpu,
                    "newton": info.newton_iterations,
                    "passes": info.coupling_iterations,
                    "events": ev,
                    "pieces": pieces,
                }
            )
    base_after = stokes_baseline(flow, repeats)

    def med(f):
        return statistics.median(f(s) for s in steps)

    labels = sorted({k for s in steps for k in s["pieces"]})
    pieces = {k: med(lambda s, k=k: s["pieces"].get(k, 0.0)) for k in labels}
    ev = {e: med(lambda s, e=e: s["events"][e]) for e in EVENTS}
    step = med(lambda s: s["step"])
    fabric = sum(v for k, v in pieces.items() if k.startswith("fabric"))
    assembly = ev["SNESFunctionEval"] + ev["SNESJacobianEval"]
    linear = ev["KSPSolve"] + ev["PCSetUp"]  # PETSc logs the factorisation (PCSetUp) outside KSPSolve
    snes_other = max(ev["SNESSolve"] - assembly - linear, 0.0)
    diag = sum(v for k, v in pieces.items() if k.startswith("diagnostics"))
    rest = max(step - ev["SNESSolve"] - fabric - diag, 0.0)
    stokes = statistics.median([base_before["wall"], base_after["wall"]])
    return {
        "label": label,
        "dofs": dofs,
        "steps_timed": len(steps),
        "healthy_until_t": max(st["t"] for st in steps),
        "degraded": degraded,
        "step_wall": step,
        "step_cpu_with_record_output": med(lambda s: s["cpu_step_record_output"]),
        "record_wall": med(lambda s: s["record"]),
        "output_wall": med(lambda s: s["output"]),
        "newton_per_step": [s["newton"] for s in steps],
        "passes_per_step": [s["passes"] for s in steps],
        "events": ev,
        "pieces": pieces,
        "split": {
            "assembly (residual + Jacobian)": assembly,
            "linear solve (MUMPS factor + solve)": linear,
            "SNES other (line search, vectors)": snes_other,
            "fabric update": fabric,
            "step diagnostics": diag,
            "rest of the step (Python, predictor)": rest,
            "history record (traction, mean A)": med(lambda s: s["record"]),
            "XDMF output": med(lambda s: s["output"]),
        },
        "stokes_before": base_before,
        "stokes_after": base_after,
        "stokes_wall": stokes,
        "step_over_stokes": step / stokes,
        "step_cpu": med(lambda s: s["step_cpu"]),
        "stokes_cpu": statistics.median([base_before["cpu"], base_after["cpu"]]),
        "step_over_stokes_cpu": med(lambda s: s["step_cpu"])
        / statistics.median([base_before["cpu"], base_after["cpu"]]),
        "step_with_record_output_over_stokes": (
            step + med(lambda s: s["record"]) + med(lambda s: s["output"])
        )
        / stokes,
        "fabric_fraction_of_step": fabric / step,
    }


def run(quick: bool = False) -> dict:
    # (ny, nx, steps timed after the warm-up): on the finer meshes the linear start breaks down
    # after strain ~0.2 (failed Newton solves, halvings), so only the steps before that are typical
    meshes = (
        [(16, 2, 5), (32, 4, 7), (64, 8, 2)] if quick else [(16, 2, 12), (32, 4, 7), (64, 8, 3), (128, 16, 2)]
    )
    repeats = 5
    dt = 0.05
    runs = []
    say("  breakdown: smooth start, 8 x 1 cells")
    runs.append(breakdown("smooth start 8 x 1", lambda: smooth_flow(dt), 6 if quick else 12, repeats, dt=dt))
    for ny, nx, n_steps in meshes:
        say(f"  breakdown: linear start, {ny} x {nx} cells")
        runs.append(
            breakdown(
                f"linear start {ny} x {nx}",
                lambda ny=ny, nx=nx: scene_flow(ny, nx, dt),
                n_steps,
                repeats,
                max_degraded=1 if (ny, nx) == (32, 4) else 0,
                dt=dt,
            )
        )
    data = {"dt": dt, "runs": runs}
    colours = {
        "assembly (residual + Jacobian)": "tab:blue",
        "linear solve (MUMPS factor + solve)": "tab:red",
        "SNES other (line search, vectors)": "tab:pink",
        "fabric update": "tab:green",
        "step diagnostics": "tab:olive",
        "rest of the step (Python, predictor)": "tab:gray",
        "history record (traction, mean A)": "tab:purple",
        "XDMF output": "tab:brown",
    }
    panels = []
    for r in runs:
        bars = {k: v / r["stokes_wall"] for k, v in r["split"].items()}
        panels.append(
            {
                "bars": bars,
                "colors": [colours[k] for k in bars],
                "xlabel": "wall time per step / one linear Stokes solve",
                "title": f"{r['label']}: {r['dofs']} DOFs (Stokes {g(r['stokes_wall'] * 1e3)} ms)",
            }
        )
    fig = chart(
        NAME,
        panels,
        title="One channel step, piece by piece, in units of one linear Stokes solve",
        width=5.2,
        height=3.8,
    )
    md = [
        "## 6. Cost of one transient step of the channel",
        "",
        "The channel scene (r_g = 0.5, 'unit' weight, linear start, Δt = 0.05, implicit coupling to "
        "1e-10, exponential fabric update) on 16 x 2 (the scene's mesh) to 128 x 16 cells, and the "
        "well-posed smooth start of the BDF-order test (power-law μ(I), 8 x 1 cells); a few steps after "
        "a warm-up step (the number is in the table), median per step. "
        "Pieces: PETSc log events (assembly = SNESFunctionEval + SNESJacobianEval, the latter including "
        "the periodic reduction PᵀJP; linear solve = PCSetUp + KSPSolve, i.e. MUMPS factorisation "
        "and solve) and perf_counter wrappers around the fabric update (L at the DG nodes, the exponential "
        "update, reading/writing A), the step's diagnostics, the scene's history record and the XDMF "
        f"output. Baseline: one plain linear Stokes solve (Taylor-Hood, MUMPS, median of {repeats}, "
        "measured before and after the steps) on the same space, boundary data and periodic constraint. "
        "The pieces are wall clock (PETSc's events are wall-clock only); the step/Stokes ratio is given "
        "on both clocks and the target is judged on CPU time, which the machine's load distorts less.",
        "",
        f"![step breakdown]({fig})",
        "",
    ]
    tab = []
    for r in runs:
        tab.append(
            [
                f"{r['label']}",
                r["dofs"],
                r["stokes_wall"] * 1e3,
                r["step_wall"] * 1e3,
                r["step_over_stokes"],
                r["step_over_stokes_cpu"],
                r["step_with_record_output_over_stokes"],
                f"{g(np.mean(r['newton_per_step']))} (max {max(r['newton_per_step'])})",
                f"{g(np.mean(r['passes_per_step']))}",
                100 * r["fabric_fraction_of_step"],
                r["steps_timed"],
            ]
        )
    md += [
        table(
            [
                "mesh",
                "DOFs",
                "Stokes [ms]",
                "step [ms]",
                "step / Stokes (wall)",
                "step / Stokes (CPU)",
                "+ record + output / Stokes (wall)",
                "Newton/step",
                "coupling passes",
                "fabric % of step",
                "steps timed",
            ],
            tab,
        ),
        "",
        "Per step, in ms (median):",
        "",
        table(
            ["piece"] + [f"{r['label']}" for r in runs],
            [[k] + [r["split"][k] * 1e3 for r in runs] for k in runs[0]["split"]],
        ),
        "",
    ]
    for r in runs:
        if r["degraded"]:
            d0 = r["degraded"][0]
            md += [
                f"With the {r['label']} cells the step at t = {g(d0['t'])} s (strain {g(d0['t'])}) failed "
                f"and was retried with Δt/2 ({d0['halvings']} halving(s)): it cost "
                f"{g(d0['step'] * 1e3)} ms, {g(d0['step'] / r['step_wall'])}× a normal step.",
                "",
            ]
    big = max((r for r in runs if r["label"].startswith("linear")), key=lambda r: r["dofs"])
    smooth = runs[0]
    scene = runs[1]
    worst = max(runs, key=lambda r: r["step_over_stokes_cpu"])
    rec = scene["split"]["history record (traction, mean A)"]
    out = scene["split"]["XDMF output"]
    sentence = (
        f"**Conclusion.** One coupled step costs {g(min(r['step_over_stokes_cpu'] for r in runs))}-"
        f"{g(worst['step_over_stokes_cpu'])} linear Stokes solves on the same mesh in CPU time (largest: "
        f"{worst['label']}; {g(big['step_over_stokes_cpu'])} on the finest, {big['dofs']} DOFs; wall-clock "
        f"ratios {g(min(r['step_over_stokes'] for r in runs))}-"
        f"{g(max(r['step_over_stokes'] for r in runs))}), "
        f"with {g(np.mean(big['newton_per_step']))} Newton iterations per step on the linear start and "
        f"{g(np.mean(smooth['newton_per_step']))} (max {max(smooth['newton_per_step'])}) on the "
        f"smooth start, in {g(np.mean(smooth['passes_per_step']))} coupling passes; the fabric update is "
        f"{g(100 * min(r['fabric_fraction_of_step'] for r in runs))}-"
        f"{g(100 * max(r['fabric_fraction_of_step'] for r in runs))} % of a step. Outside the step, on the "
        f"scene's 16 x 2 mesh, the scene's history record (`TransientFlow.boundary_traction` and "
        f"`mean_fabric`, whose forms are compiled on the first call only) costs {g(rec * 1e3)} ms per step, "
        f"{g(rec / scene['step_wall'])}× the step, and the XDMF output of all fields "
        f"{g(out * 1e3)} ms, {g(out / scene['step_wall'])}× the step (it is written every step here; "
        "`write_every` thins it)."
    )
    md += [sentence, ""]
    newton_mean = float(np.mean(big["newton_per_step"]))
    solver_keys = ("assembly (residual + Jacobian)", "linear solve (MUMPS factor + solve)")

    def overhead(r):  # the step's cost outside assembly and the linear solves (ms)
        return 1e3 * (r["step_wall"] - sum(r["split"][k] for k in solver_keys))

    slow = [r for r in runs if r["step_over_stokes_cpu"] > 3.0]
    many = [r for r in runs if max(r["newton_per_step"]) > 6]
    fab_big = [r for r in runs if r["fabric_fraction_of_step"] >= 0.1]
    targets = [
        target_row(
            "step: coupled step ≤ 3× one linear Stokes solve (same mesh)",
            "≤ 3",
            "; ".join(
                f"{r['label']} ({r['dofs']} DOFs): {g(r['step_over_stokes_cpu'])}× CPU, "
                f"{g(r['step_over_stokes'])}× wall"
                for r in runs
            ),
            not slow,
            "met on: "
            + (", ".join(r["label"] for r in runs if r["step_over_stokes_cpu"] <= 3.0) or "none")
            + "; not on: "
            + (
                ", ".join(
                    f"{r['label']} (Stokes {g(r['stokes_wall'] * 1e3)} ms; the step's cost outside assembly "
                    f"and linear solves, i.e. Python, SNES, fabric, diagnostics, {g(overhead(r))} ms, "
                    f"{g(np.mean(r['passes_per_step']))} coupling passes)"
                    for r in slow
                )
                or "none"
            )
            + " (healthy steps; on meshes finer than 16 x 2 the linear start breaks down after strain "
            "~0.2-0.3 and a failed step costs tens of normal steps, see the text)",
        ),
        target_row(
            "step: Newton ≤ 6 iterations per step",
            "≤ 6",
            "; ".join(
                f"{r['label']}: mean {g(np.mean(r['newton_per_step']))}, max {max(r['newton_per_step'])}"
                for r in runs
            ),
            not many,
            "summed over the coupling passes; healthy steps"
            + "".join(
                f"; {r['label']}: {g(np.mean(r['passes_per_step']))} coupling passes per step, each a "
                f"Newton solve of {g(np.sum(r['newton_per_step']) / np.sum(r['passes_per_step']))} "
                "iterations on average"
                for r in many
            ),
        ),
        target_row(
            "step: fabric update a small fraction",
            "small (taken as < 10 %)",
            "; ".join(f"{r['label']}: {g(100 * r['fabric_fraction_of_step'])} %" for r in runs),
            not fab_big,
            "".join(
                f"{r['label']}: {g(r['split']['fabric update'] * 1e3)} ms per step in "
                f"{g(np.mean(r['passes_per_step']))} passes on {r['dofs']} DOFs, a per-call cost (NumPy "
                "calls on small arrays, the interpolation of L) that does not shrink with the mesh; "
                for r in fab_big
            ).rstrip("; "),
        ),
    ]
    data["newton_mean_finest"] = newton_mean
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}

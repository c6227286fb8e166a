"""Item 4: the thesis's explicit finite-difference scheme against granular_fem at matched accuracy.

The thesis's own scene (MODEL.md 6.2, thesis chapter 3): the 2-D shear channel,
r_g = 0.5 with the thesis's Table 3.2 law ("unit" weight), constant μ = 0.4,
H = 2, V = ±1, P_wall = 0.1, ρ = 1, δ = 1e-3, the linear start, to strain 4.
Accuracy: the wall shear stress history, max over the recorded times of
|T12 - T12_exact|/P_wall. The exact history: this flow stays homogeneous, so it
is the 0-D model (``granular_fem.homogeneous``, exponential fabric update, exact
for the constant velocity gradient), sampled finely.

Methods (all the library's law):

* the thesis's scheme (``granular_fem/verification/thesis_fd.py``: collocated second-order
  differences, explicit Euler), on N = 4 intervals (the coarsest it accepts; the
  flow is homogeneous, so N does not change its error, only its cost) and on
  N = 16 (the FE scene's resolution), at step sizes from its largest stable
  step down;
* granular_fem's FE solver (``scenes.shear_channel``, P2/P1, BDF2, implicit
  coupling, exponential fabric update) on a 1 x 2-cell mesh (the "1-D
  equivalent": one cell along the periodic direction, the fewest across) and on
  the scene's own 2 x 16 mesh, at Δt = 0.1 and 0.05 (a history sampled at least
  every 0.1 of strain); the wall stress is read with a traction form compiled
  once (the scene's ``boundary_traction`` compiles it on every call, see item 6);
* granular_fem's 1-D method-of-lines reference (``granular_fem.channel1d``,
  LSODA) on 4 cells at tolerances 1e-4 to 1e-10.

Cost: the wall and CPU time of each method's time loop (set-up excluded),
median of repeats; the ratio at matched accuracy uses CPU time (the machine
is loaded). The FD scheme is a 1-D scheme on N + 1 nodes; the FE solver solves
the 2-D problem (two velocity components, pressure, a periodic constraint,
Newton + MUMPS every step): that is what "granular_fem" costs in the scene, and
the 1 x 2 mesh is the smallest FE problem that represents the same 1-D flow.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np
from bench_common import chart, g, say, table, target_row

NAME = "wp_thesis"
STRAIN = 4.0
EARLY = 2.0  # strain (= time here) up to which the FE flow on the scene's mesh is still homogeneous


def _law():
    from granular_fem.scenes.shear_channel import ShearChannel, channel_law

    return channel_law(ShearChannel(r_g=0.5))


def _exact(t_end: float):
    from granular_fem.homogeneous import HomogeneousConfig, SimpleShear, run_homogeneous
    from granular_fem.scenes.shear_channel import ShearChannel

    cfg = ShearChannel(r_g=0.5)
    law, shape = _law()
    ref = run_homogeneous(
        HomogeneousConfig(
            law, shape.fabric_model(), SimpleShear(cfg.shear_rate, 2), t_end, 1e-3, wall_pressure=cfg.P_wall
        )
    )
    return ref.t, ref.T[:, 0, 1], cfg.P_wall


def _median_clock(fn, repeats: int):
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return out, statistics.median(walls), statistics.median(cpus)


def fd_runs(N: int, t_ref, T_ref, P: float, min_error: float, max_cost: float, repeats: int) -> list[dict]:
    """The thesis scheme on N intervals from its largest stable step down by factors of 4."""
    from dataclasses import replace

    from granular_fem.verification import thesis_fd as fd

    law, shape = _law()
    t_end = STRAIN  # γ̇ = 2V/H = 1
    base = fd.FDConfig(law, shape, N, dt=1.0, t_end=t_end, height=2.0, start="linear", perturbation=1e-4)
    dt_max, _ = fd.largest_stable_step(base, rel_tol=0.05)
    clean = replace(base, perturbation=0.0)
    rows, dt = [], dt_max
    while True:
        cfg = replace(clean, dt=dt)
        res, wall, cpu = _median_clock(lambda cfg=cfg: fd.run_thesis_fd(cfg), repeats)
        err = fd.wall_stress_error(res, t_ref, T_ref) if res.stable else math.inf
        early = res.t <= EARLY + 1e-12
        err2 = (
            float(np.max(np.abs(np.interp(res.t[early], t_ref, T_ref) - res.T12_wall[early])) / P)
            if res.stable
            else math.inf
        )
        rows.append(
            {
                "N": N,
                "dt": dt,
                "steps": res.n_steps,
                "stable": res.stable,
                "error": err,
                "error_to_strain_2": err2,
                "wall": wall,
                "cpu": cpu,
                "loop_wall": res.wall_time,
                "dt_max_stable": dt_max,
            }
        )
        if err <= min_error or cpu * 4 > max_cost:
            break
        dt /= 4.0
    return rows


def fe_runs(ny: int, nx: int, dts, t_ref, T_ref, P: float, repeats: int) -> list[dict]:
    """granular_fem's channel on ny x nx cells: wall-stress history error and time-loop cost per Δt."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=ny, nx=nx, start="linear")
    rows = []
    for dt in dts:
        walls, cpus, hist = [], [], None
        for _ in range(repeats):
            flow = build_shear_channel(cfg, TimeStepping(dt=dt, t_end=cfg.time_of_strain(STRAIN)))
            msh = flow.domain.mesh
            n = ufl.FacetNormal(msh)
            ds = flow.domain.ds("top")
            T12_form = C.form(ufl.dot(flow.stress, n)[0] * ds)
            area = cfg.length
            h = []

            def record(f, info, h=h, T12_form=T12_form, area=area):
                h.append((f.t, MPI.COMM_WORLD.allreduce(fem.assemble_scalar(T12_form), op=MPI.SUM) / area))

            w, c = time.perf_counter(), time.process_time()
            flow.run(callback=record)
            walls.append(time.perf_counter() - w)
            cpus.append(time.process_time() - c)
            hist = np.array(h)
        dev = np.abs(np.interp(hist[:, 0], t_ref, T_ref) - hist[:, 1]) / P
        err = float(np.max(dev))
        rows.append(
            {
                "error_to_strain_2": float(np.max(dev[hist[:, 0] <= EARLY + 1e-12])),
                "ny": ny,
                "nx": nx,
                "dt": dt,
                "steps": len(hist),
                "error": err,
                "wall": statistics.median(walls),
                "cpu": statistics.median(cpus),
                "newton_per_step": float(np.mean([i.newton_iterations for i in flow.history])),
                "dofs": int(flow.W.dofmap.index_map.size_global * flow.W.dofmap.index_map_bs),
            }
        )
    return rows


def mol_runs(rtols, t_ref, T_ref, P: float, repeats: int) -> list[dict]:
    """granular_fem.channel1d (method of lines, LSODA) on 4 cells at several tolerances."""
    from granular_fem.channel1d import ChannelConfig, run_channel

    law, shape = _law()
    rows = []
    for rtol in rtols:
        cfg = ChannelConfig(
            law,
            shape.fabric_model(),
            t_end=STRAIN,
            n_cells=4,
            height=2.0,
            start="linear",
            rtol=rtol,
            atol=rtol * 1e-2,
            n_output=81,
        )
        res, wall, cpu = _median_clock(lambda cfg=cfg: run_channel(cfg), repeats)
        dev = np.abs(np.interp(res.t, t_ref, T_ref) - res.T12_wall) / P
        err = float(np.max(dev))
        rows.append(
            {
                "rtol": rtol,
                "error": err,
                "error_to_strain_2": float(np.max(dev[res.t <= EARLY + 1e-12])),
                "wall": wall,
                "cpu": cpu,
                "loop_wall": res.wall_time,
            }
        )
    return rows


def _cheapest(rows, err: float, key: str = "cpu"):
    ok = [r for r in rows if r["error"] <= err]
    return min(ok, key=lambda r: r[key]) if ok else None


def run(quick: bool = False) -> dict:
    try:
        from granular_fem import channel1d  # noqa: F401
        from granular_fem.verification import thesis_fd  # noqa: F401
    except ImportError as exc:
        raise RuntimeError(
            f"item 4 needs granular_fem/verification/thesis_fd.py and granular_fem/channel1d.py ({exc})"
        ) from exc
    repeats = 3
    t_ref, T_ref, P = _exact(STRAIN)
    say("  thesis: FD scheme")
    # FD cost caps (CPU s of the next run): N = 4 down to error ~3e-6; N = 16 (cost only) less far
    caps = {4: 20.0, 16: 5.0} if not quick else {4: 2.0}
    fd = {
        N: fd_runs(N, t_ref, T_ref, P, 1e-6 if not quick else 1e-3, cap, repeats) for N, cap in caps.items()
    }
    say("  thesis: granular_fem FE")
    fe = {
        "1 x 2 (1-D equivalent)": fe_runs(
            2, 1, (0.1, 0.05) if not quick else (0.1,), t_ref, T_ref, P, repeats
        ),
    }
    if not quick:
        fe["2 x 16 (the scene's mesh)"] = fe_runs(16, 2, (0.1, 0.05), t_ref, T_ref, P, repeats)
    say("  thesis: channel1d")
    mol = mol_runs((1e-4, 1e-6, 1e-8, 1e-10) if not quick else (1e-4, 1e-8), t_ref, T_ref, P, repeats)
    data = {"strain": STRAIN, "fd": fd, "fe": fe, "channel1d": mol}

    targets_err = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
    matched = []
    fe_1d = fe["1 x 2 (1-D equivalent)"]
    for e in targets_err:
        f_fe = _cheapest(fe_1d, e)
        for N, rows in fd.items():
            f_fd = _cheapest(rows, e)
            matched.append(
                {
                    "error": e,
                    "fd_N": N,
                    "fd_cpu": f_fd["cpu"] if f_fd else None,
                    "fd_dt": f_fd["dt"] if f_fd else None,
                    "fe_cpu": f_fe["cpu"] if f_fe else None,
                    "fe_dt": f_fe["dt"] if f_fe else None,
                    "fd_over_fe": (f_fd["cpu"] / f_fe["cpu"]) if (f_fd and f_fe) else None,
                }
            )
    data["matched"] = matched

    panels = []
    for key, upto in (("error", STRAIN), ("error_to_strain_2", EARLY)):
        curves = []
        for N, rows in fd.items():
            ok = [r for r in rows if r["stable"]]
            curves.append(
                {"x": [r[key] for r in ok], "y": [r["cpu"] for r in ok], "label": f"thesis FD, N = {N}"}
            )
        for label, rows in fe.items():
            curves.append(
                {
                    "x": [max(r[key], 1e-16) for r in rows],
                    "y": [r["cpu"] for r in rows],
                    "label": f"granular_fem FE {label}",
                    "marker": "s",
                }
            )
        curves.append(
            {
                "x": [r[key] for r in mol],
                "y": [r["cpu"] for r in mol],
                "label": "granular_fem.channel1d (1-D MOL, LSODA)",
                "marker": "^",
                "style": "--",
            }
        )
        panels.append(
            {
                "curves": curves,
                "xlabel": f"max |T12 - T12_exact| / P_wall up to strain {upto:g}",
                "ylabel": "CPU time of the time loop [s] (median)",
                "title": f"channel, linear start, r_g = 0.5: history to strain {upto:g}",
            }
        )
    fig = chart(NAME, panels, title="The thesis's FD scheme against granular_fem (down-left is better)")
    md = [
        "## 4. The thesis's finite-difference scheme against granular_fem",
        "",
        "The thesis's own scene: the channel with the linear start (r_g = 0.5, Table 3.2 law, 'unit' "
        f"weight, constant μ = 0.4, δ = 1e-3) to strain {STRAIN:g}. Accuracy: max over the recorded "
        "times of |T12 - T12_exact|/P_wall; the exact history is the 0-D model (the flow stays "
        "homogeneous). The thesis scheme (`granular_fem/verification/thesis_fd.py`: collocated differences, "
        "explicit Euler) runs from its largest stable step down by factors of 4; the FE solver at "
        "Δt = 0.1 and 0.05 (the history sampled at least every 0.1 of strain); `granular_fem.channel1d` at "
        f"tolerances 1e-4 to 1e-10. Cost: CPU time of the time loop (median of {repeats}; wall times in "
        "the JSON).",
        "",
        f"![thesis FD against granular_fem]({fig})",
        "",
    ]

    def row(label, dt, steps, r):
        return [label, dt, steps, r["error"], r["error_to_strain_2"], r["cpu"], r["wall"]]

    tab = [row(f"thesis FD N = {N}", g(r["dt"]), r["steps"], r) for N, rows in fd.items() for r in rows]
    tab += [
        row(f"FE {lab}, {r['dofs']} DOFs", g(r["dt"]), r["steps"], r)
        for lab, rows in fe.items()
        for r in rows
    ]
    tab += [row(f"channel1d, 4 cells, rtol {r['rtol']:.0e}", "adaptive", "-", r) for r in mol]
    header = ["method", "Δt", "steps", f"error to strain {STRAIN:g}", f"error to strain {EARLY:g}"]
    md += [table(header + ["CPU [s]", "wall [s]"], tab), ""]
    if "2 x 16 (the scene's mesh)" in fe:
        sc = fe["2 x 16 (the scene's mesh)"]
        md += [
            f"On the scene's 2 x 16 mesh the FE history leaves the homogeneous one late in the run "
            f"(error {g(min(r['error'] for r in sc))}-{g(max(r['error'] for r in sc))} to strain {STRAIN:g}, "
            f"{g(max(r['error_to_strain_2'] for r in sc))} to strain {EARLY:g}): with constant μ and the "
            "'unit' weight the homogeneous state is ill-posed (fabric softening and oblique short waves, "
            "docs/stability.md 9d), so round-off grows at a rate set by the mesh until it is O(1), while "
            "the thesis scheme's collocated differences keep an exactly linear profile linear. That is the "
            "model's ill-posedness, not the discretisation's accuracy, so "
            "the matched-accuracy comparison below uses the 1 x 2 mesh, whose history stays within "
            f"{g(max(r['error'] for r in fe['1 x 2 (1-D equivalent)']))} of the exact one to strain "
            f"{STRAIN:g}.",
            "",
        ]
    md += [
        "At matched accuracy (the cheapest run of each method whose error is at most the given "
        "value; FE on the 1-D-equivalent 1 x 2 mesh):",
        "",
        table(
            ["error ≤", "FD N", "FD CPU [s] (Δt)", "FE CPU [s] (Δt)", "FD / FE"],
            [
                [
                    g(m["error"], 1),
                    m["fd_N"],
                    f"{g(m['fd_cpu'])} ({g(m['fd_dt'])})" if m["fd_cpu"] else "not reached",
                    f"{g(m['fe_cpu'])} ({g(m['fe_dt'])})" if m["fe_cpu"] else "not reached",
                    m["fd_over_fe"] if m["fd_over_fe"] else "-",
                ]
                for m in matched
            ],
        ),
        "",
    ]

    def faster(ratio: float) -> str:
        return (
            f"the FE solver is {g(ratio)}× faster"
            if ratio >= 1
            else f"the thesis scheme is {g(1 / ratio)}× faster"
        )

    mN = [m for m in matched if m["fd_N"] == min(fd)]
    fe_sc = fe.get("2 x 16 (the scene's mesh)")
    both = [m for m in mN if m["fd_over_fe"]]
    fe_err = max(r["error"] for r in fe_1d)
    fd_best = min(r["error"] for r in fd[min(fd)] if r["stable"])
    fd_cap = max(r["cpu"] for r in fd[min(fd)])
    if both:
        sentence = (
            f"**Conclusion.** The FE solver's history is exact to {g(fe_err)} at every step size (the "
            "exponential fabric update integrates this homogeneous flow exactly), so its cost does not "
            "depend on the accuracy asked, while the thesis scheme's explicit Euler is first order and its "
            "cost grows as 1/error: "
            + "; ".join(f"at an error of {g(m['error'], 1)} {faster(m['fd_over_fe'])}" for m in both)
            + f"; below {g(fd_best)} (the thesis scheme's most accurate run, {g(fd_cap)} s; the next step "
            f"size would cost about 4× more) only the FE solver was run, at "
            f"{g(_cheapest(fe_1d, 1.0)['cpu'])} s."
        )
        md += [
            f"What is compared: a 1-D explicit scheme on {min(fd) + 1} nodes (about "
            f"{g(1e6 * fd[min(fd)][-1]['cpu'] / fd[min(fd)][-1]['steps'])} µs per step) against the 2-D FE "
            "problem (two velocity components, pressure, a periodic constraint, Newton and MUMPS every step, "
            f"about {g(1e3 * fe_1d[0]['cpu'] / fe_1d[0]['steps'])} ms per step) on its smallest mesh"
            + (
                f"; on the scene's own 2 x 16 mesh a FE step costs "
                f"{g(1e3 * fe_sc[0]['cpu'] / fe_sc[0]['steps'])} ms."
                if fe_sc
                else "."
            ),
            "",
        ]
    else:
        sentence = "**Conclusion.** No accuracy level was reached by both methods in this run."
    md += [sentence, ""]
    cross = [m["error"] for m in mN if m["fd_over_fe"] and m["fd_over_fe"] >= 10]
    targets = [
        target_row(
            "thesis FD vs granular_fem: ≥ 10× faster at equal accuracy",
            "≥ 10",
            "; ".join(
                f"error ≤ {g(m['error'], 1)}: FD/FE = {g(m['fd_over_fe'])}"
                if m["fd_over_fe"]
                else f"error ≤ {g(m['error'], 1)}: FD not run (> {g(4 * fd_cap)} s), FE {g(m['fe_cpu'])} s"
                for m in mN
            ),
            1e-3 in cross,
            "CPU time of the time loops, FD on N = 4 vs FE on the 1 x 2 mesh; judged at error 1e-3"
            + (f"; ≥ 10× for error ≤ {g(max(cross), 1)}" if cross else "")
            + "; a 2-D FE solve per step against a 1-D explicit scheme",
        )
    ]
    return {"name": NAME, "markdown": "\n".join(md), "data": data, "targets": targets, "figures": [fig]}

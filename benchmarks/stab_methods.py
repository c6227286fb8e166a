"""Item 10: methods pushed beyond their limits, and what the solver does then.

a. Explicit Euler for the fabric beyond its step limit (simple shear, r_g = 0.5):
   the library refuses the step (FabricStepError, naming the point, the step
   and the a-priori bound); plain Euler (A + h RHS(A), written out here) leaves
   the PSD cone. Inside the FE channel the refused fabric step makes the time
   step retry with Δt/2.
b. Newton without continuation at small δ (Bagnold flow from rest, δ = 1e-8):
   the direct solve fails; SteadyFlow's δ continuation rescues it.
c. Time steps too large for BDF2 on the channel (from rest, a rate-dependent
   power-law μ(I) so the problem is well-posed in plane shear): halvings,
   accuracy, overshoot and oscillation of BDF2 against BDF1.
d. No NaN is written: a solution holding NaN is refused by the XDMF writer.
"""

from __future__ import annotations

import math
import tempfile
import time

import numpy as np

from granular_fem.fabric import (
    FabricStepError,
    advance_fabric,
    fabric_rhs,
    isotropic_fabric,
    psd_safe_timestep,
    steady_fabric,
)
from granular_fem.shape import GrainShape

try:
    from stab_common import FIGURES, plt, quiet
except ImportError:
    from .stab_common import FIGURES, plt, quiet

SHAPE = GrainShape(0.5)


def _accepts(A, L, h) -> bool:
    try:
        advance_fabric(A, L, h, SHAPE.lam, SHAPE.psi, method="euler")
        return True
    except FabricStepError:
        return False


def _largest_accepted(A, L) -> float:
    """Largest Euler step the library accepts from A (bisection in log h; acceptance is monotone here)."""
    lo, hi = 1e-3, 1e3
    if not _accepts(A, L, lo):
        return 0.0
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if _accepts(A, L, mid) else (lo, mid)
    return lo


def part_a(quick: bool) -> dict:
    """Euler beyond its step limit: refusal, what plain Euler does, and the FE channel's recovery."""
    L = np.zeros((2, 2))
    L[0, 1] = 1.0  # simple shear, γ̇ = 1: a time step is a strain step
    lam, psi = SHAPE.lam, SHAPE.psi
    A_iso = isotropic_fabric(2)
    A_ss = steady_fabric(L, lam, psi)
    A_mid = advance_fabric(A_iso, L, 1.0, lam, psi, method="exp")  # the fabric after strain 1
    h_star = float(psd_safe_timestep(L, lam, psi))
    out = {"psd_safe_step": h_star, "starts": {}}
    for name, A0 in (("isotropic", A_iso), ("after strain 1", A_mid)):
        h_max = _largest_accepted(A0, L)
        h = 1.5 * h_max
        A_plain = A0 + h * fabric_rhs(A0, L, lam, psi)
        try:
            advance_fabric(A0, L, h, lam, psi, method="euler")
            message = None
        except FabricStepError as exc:
            message = str(exc)
        out["starts"][name] = {
            "largest_accepted_step": h_max,
            "ratio_to_a_priori_bound": h_max / h_star,
            "refused_step": h,
            "FabricStepError": message,
            "plain_euler_eigenvalues": np.linalg.eigvalsh(A_plain),
            "plain_euler_trace_minus_1": float(np.trace(A_plain) - 1.0),
        }
    # plain Euler over strain 6 with a step beyond the limit, against the exact update
    strain_end = 6.0
    traj = {}
    for factor in (0.5, 1.2, 2.0):
        h = factor * out["starts"]["isotropic"]["largest_accepted_step"]
        n = int(math.ceil(strain_end / h))
        A = A_iso.copy()
        lmin, a11 = [np.linalg.eigvalsh(A)[0]], [A[0, 0]]
        refused_at = None
        Al = A_iso.copy()
        for k in range(n):
            A = A + h * fabric_rhs(A, L, lam, psi)
            lmin.append(np.linalg.eigvalsh(A)[0])
            a11.append(A[0, 0])
            if refused_at is None:
                try:
                    Al = advance_fabric(Al, L, h, lam, psi, method="euler")
                except FabricStepError:
                    refused_at = (k + 1) * h
            if not np.all(np.isfinite(A)) or abs(A[0, 0]) > 1e6:
                break
        traj[f"{factor:g}"] = {
            "step": h,
            "strain": np.arange(len(lmin)) * h,
            "min_eigenvalue": np.array(lmin),
            "A11": np.array(a11),
            "library_refused_at_strain": refused_at,
        }
    out["plain_euler_trajectories"] = traj
    out["exact_steady_A11"] = float(A_ss[0, 0])
    out["fe_channel"] = _fe_euler(quick, out["starts"]["isotropic"]["largest_accepted_step"])
    return out


def _fe_euler(quick: bool, h_max: float) -> dict:
    """The FE channel (linear start, homogeneous) with the Euler fabric integrator and large Δt."""
    from granular_fem.fem.transient import TimeStepping, TransientError
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    out = {}
    for dt in (0.5 * h_max, 1.5 * h_max, 3.0 * h_max) if not quick else (1.5 * h_max,):
        cfg = ShearChannel(r_g=0.5, ny=4, nx=1, start="linear")
        flow = build_shear_channel(cfg, TimeStepping(dt=dt, t_end=4.0, fabric_method="euler", max_halvings=6))
        ctx = quiet()
        try:
            flow.run(4.0)
            status, msg = "completed", None
        except TransientError as exc:
            status, msg = type(exc).__name__, str(exc)
        finally:
            ctx.__exit__(None, None, None)
        A = flow.fabric.values()
        out[f"{dt:.4g}"] = {
            "dt_over_largest_accepted_step": dt / h_max,
            "status": status,
            "error": msg,
            "halvings": [h.halvings for h in flow.history],
            "accepted_dt": [h.dt for h in flow.history],
            "final_A11": float(A[:, 0, 0].mean()),
            "min_eigenvalue_final": float(np.linalg.eigvalsh(A).min()),
            "finite": bool(np.all(np.isfinite(flow.w.x.array)) and np.all(np.isfinite(A))),
        }
    return out


def _bagnold(ny: int, delta: float, **options):
    """Bagnold flow down an incline from rest (:func:`granular_fem.verification.bagnold.bagnold_flow`)."""
    from granular_fem.verification.bagnold import H, bagnold_flow, u_exact

    problem = bagnold_flow(ny, delta=delta, initial_velocity=False, **options)
    return problem, float(u_exact(H))


def _top_velocity(res) -> float:
    X = res.velocity.function_space.tabulate_dof_coordinates()
    top = np.isclose(X[:, 1], 1.0)
    return float(res.velocity.x.array.reshape(-1, 2)[top, 0].mean())


def part_b(quick: bool) -> dict:
    """Newton at δ = 1e-8 from rest: direct failure, continuation, and a continuation that cannot help."""
    from granular_fem.fem import SolveError

    ny = 8 if quick else 16
    out = {"ny": ny, "delta": 1e-8}
    problem, u_exact = _bagnold(ny, 1e-8)
    before = problem.w.x.array.copy()
    try:
        its = problem.solver.solve()  # Newton alone, no continuation
        out["direct"] = {"status": "converged", "iterations": its}
    except SolveError as exc:
        out["direct"] = {
            "status": "SolveError",
            "error": str(exc),
            "reason": exc.reason,
            "iterations": exc.iterations,
            # NonlinearSolver.solve leaves u at the last Newton iterate on failure; SteadyFlow restores it
            "solution_unchanged": bool(np.array_equal(problem.w.x.array, before)),
            "solution_finite": bool(np.all(np.isfinite(problem.w.x.array))),
        }
    problem, _ = _bagnold(ny, 1e-8)
    t0 = time.perf_counter()
    res = problem.solve()
    u_top = _top_velocity(res)
    out["continuation"] = {
        "delta_path": res.delta_path,
        "newton_iterations": res.newton_iterations,
        "u_top": u_top,
        "u_top_exact": u_exact,
        "relative_error_u_top": abs(u_top - u_exact) / u_exact,
        "wall_time_s": round(time.perf_counter() - t0, 2),
        "finite": bool(np.all(np.isfinite(res.velocity.x.array))),
    }
    # a continuation that starts too close to the target to help: the error names both failures
    problem, _ = _bagnold(ny, 1e-8, continuation_start=1e-7)
    try:
        res = problem.solve()
        out["short_continuation"] = {"status": "converged", "delta_path": res.delta_path}
    except SolveError as exc:
        out["short_continuation"] = {
            "status": "SolveError",
            "error": str(exc),
            "finite": bool(np.all(np.isfinite(problem.w.x.array))),
        }
    return out


def _bdf_run(case: str, scheme: str, dt: float, t_end: float, ny: int):
    """The channel from rest; history per step. case: "power_law" (rate-dependent μ(I)) or "constant"."""
    from granular_fem.fem.transient import TimeStepping, TransientError
    from granular_fem.friction import PowerLawFriction
    from granular_fem.parameters import THESIS_ETA, THESIS_PHI_LIBRARY
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel
    from granular_fem.stress import StressLaw

    try:
        from stab_mesh import channel_flow
    except ImportError:
        from .stab_mesh import channel_flow

    stepping = TimeStepping(dt=dt, t_end=t_end, scheme=scheme)
    if case == "power_law":
        law = StressLaw.thesis_2d(
            PowerLawFriction(0.4, 1.0, 1.0), THESIS_PHI_LIBRARY, THESIS_ETA, d_g=0.1, delta=1e-3
        )
        flow = channel_flow(law, SHAPE, ny, 1, stepping, "rest")
    else:
        flow = build_shear_channel(ShearChannel(r_g=0.5, ny=ny, nx=1, start="rest"), stepping)
    rows = []

    def probe(f):
        v = f.velocity()
        X = v.function_space.tabulate_dof_coordinates()
        u = v.x.array.reshape(-1, 2)[:, 0]
        sel = np.isclose(X[:, 1], 0.25) & np.isclose(X[:, 0], X[:, 0].min())
        return float(u[sel].mean())

    def cb(f, info):
        rows.append(
            (
                f.t,
                abs(f.boundary_traction("top")[0]) / 0.1,
                probe(f),
                info.halvings,
                info.dt,
                info.newton_iterations,
            )
        )

    t0 = time.perf_counter()
    ctx = quiet()
    try:
        flow.run(t_end, callback=cb)
        status, msg = "completed", None
    except TransientError as exc:
        status, msg = type(exc).__name__, str(exc)
    finally:
        ctx.__exit__(None, None, None)
    r = np.array(rows) if rows else np.zeros((0, 6))
    return {
        "status": status,
        "error": msg,
        "t": r[:, 0],
        "wall_T12_over_P": r[:, 1],
        "v1_at_y_0.25": r[:, 2],
        "halvings": r[:, 3].astype(int),
        "dt_taken": r[:, 4],
        "newton": r[:, 5].astype(int),
        "finite": bool(np.all(np.isfinite(flow.w.x.array)) and np.all(np.isfinite(r))),
        "wall_time_s": round(time.perf_counter() - t0, 2),
    }


def _oscillation(t, y) -> int:
    """Number of sign changes of the increments of y (0 for a monotone history)."""
    d = np.diff(y)
    d = d[np.abs(d) > 1e-9 * max(1e-300, np.abs(y).max())]
    return int(np.sum(np.sign(d[1:]) != np.sign(d[:-1])))


def part_c(quick: bool) -> dict:
    """BDF1 and BDF2 at growing Δt on the channel from rest, for a rate-dependent and the constant μ."""
    ny = 8 if quick else 16
    t_end = 1.6 if quick else 3.2
    dts = (0.8,) if quick else (0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2)
    out = {"ny": ny, "t_end": t_end, "cases": {}}
    for case in ("power_law",) if quick else ("power_law", "constant"):
        ref = _bdf_run(case, "bdf2", 0.2 if quick else 0.025, t_end, ny)
        runs = {}
        for scheme in ("bdf1", "bdf2"):
            for dt in dts:
                r = _bdf_run(case, scheme, dt, t_end, ny)
                if len(r["t"]):
                    late = r["t"] >= 0.4 - 1e-12  # after the impulsive start's stress spike (∝ t^-1/2)
                    for key in ("wall_T12_over_P", "v1_at_y_0.25"):
                        ref_y = np.interp(r["t"], ref["t"], ref[key])
                        r[f"error_at_end_{key}"] = float(abs(r[key][-1] - ref[key][-1]))
                        r[f"max_error_{key}"] = float(np.max(np.abs(r[key] - ref_y)))
                        r[f"max_error_after_t0.4_{key}"] = float(np.max(np.abs(r[key] - ref_y)[late]))
                        r[f"overshoot_{key}"] = float(max(0.0, np.max(r[key]) - np.max(ref[key])))
                        r[f"undershoot_{key}"] = float(max(0.0, np.min(ref[key][1:]) - np.min(r[key])))
                        r[f"oscillations_{key}"] = _oscillation(r["t"], r[key])
                r["total_halvings"] = int(np.sum(r["halvings"]))
                runs[f"{scheme}/{dt:g}"] = r
        ref["dt"] = 0.2 if quick else 0.025
        ref["oscillations_wall_T12_over_P"] = _oscillation(ref["t"], ref["wall_T12_over_P"])
        ref["oscillations_v1_at_y_0.25"] = _oscillation(ref["t"], ref["v1_at_y_0.25"])
        out["cases"][case] = {"reference": ref, "runs": runs}
    return out


def part_d() -> dict:
    """A NaN in the solution is refused by the XDMF writer (nothing is written)."""
    from granular_fem.fem.output import XDMFSeries
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    flow = build_shear_channel(ShearChannel(r_g=0.5, ny=2, nx=1), TimeStepping(dt=0.1, t_end=0.1))
    with tempfile.TemporaryDirectory() as tmp:
        import ufl

        v, _ = ufl.split(flow.w)
        writer = XDMFSeries(f"{tmp}/nan.xdmf", flow.domain.mesh, {"velocity [m s^-1]": v})
        writer.write(0.0)
        flow.w.x.array[0] = np.nan
        try:
            writer.write(0.1)
            return {"refused": False}
        except FloatingPointError as exc:
            return {"refused": True, "error": str(exc), "steps_written": writer.steps_written}


def figure(res: dict, path) -> None:
    """Euler trajectories (a) and the BDF histories (c)."""
    pyplot = plt()
    fig, ax = pyplot.subplots(1, 3, figsize=(16, 4.6))
    a = res["a"]
    for f, tr in a["plain_euler_trajectories"].items():
        lab = f"plain Euler, h = {f} x largest accepted ({tr['step']:.3g})"
        if tr["library_refused_at_strain"] is not None:
            lab += f"; library refuses at strain {tr['library_refused_at_strain']:.3g}"
        ax[0].plot(tr["strain"], tr["min_eigenvalue"], "o-", ms=3, label=lab)
    ax[0].axhline(0, color="k", lw=0.6)
    ax[0].set(
        xlabel="strain",
        ylabel="smallest eigenvalue of A",
        title="explicit Euler for the fabric",
        ylim=(-1.0, 0.6),
    )
    titles = {"power_law": "channel from rest, power-law μ(I)", "constant": "channel from rest, constant μ"}
    for k, (case, c) in enumerate(res["c"]["cases"].items()):
        ref = c["reference"]
        key = "v1_at_y_0.25" if case == "power_law" else "wall_T12_over_P"
        ax[k + 1].plot(ref["t"], ref[key], "k-", lw=2, label="reference (BDF2, small Δt)")
        for name, r in c["runs"].items():
            scheme, dt = name.split("/")
            if float(dt) < 0.2:
                continue
            ls = "-" if scheme == "bdf2" else "--"
            ax[k + 1].plot(
                r["t"],
                r[key],
                ls,
                marker="o",
                ms=3,
                label=f"{scheme} Δt={dt} ({r['total_halvings']} halvings)",
            )
        ax[k + 1].set(xlabel="t", ylabel=key.replace("_", " "), title=titles[case])
    for x in ax:
        x.legend(fontsize=6)
        x.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    pyplot.close(fig)


def run(quick: bool, figures=FIGURES) -> dict:
    """Item 10 a-d and the chart stab_methods.png."""
    res = {"a": part_a(quick), "b": part_b(quick), "c": part_c(quick), "d": part_d()}
    figures.mkdir(parents=True, exist_ok=True)
    figure(res, figures / "stab_methods.png")
    return res

"""Mesh ladders of the anisotropic inclined layer (granular_fem.verification.inclined_layer).

Prints, per mesh, the errors against the 1-D solution (relative L2 of v and of
(T11, T22), L2 of A, relative error of the mean surface velocity), the observed
orders between successive rungs, the pseudo-time steps and strain, and the CPU
seconds. Used for docs/validation.md, "The anisotropic inclined layer on general
meshes (steady fabric)".

    PYTHONPATH=. python benchmarks/layer_ladder.py left 16 32 48 64
    PYTHONPATH=. python benchmarks/layer_ladder.py unstructured 32 --trace
    PYTHONPATH=. python benchmarks/layer_ladder.py unstructured 24 --fixed_dt 2e-3 --steps 150

``--trace`` prints every pseudo-time step (Δt, Newton iterations, coupling passes,
halvings, max |ΔA| and where, the cosine between successive ΔA, max |L|) and every
failed attempt. ``--fixed_dt`` marches the pseudo-time twin
(``pseudo_time.transient_twin``) from the exact state with a constant Δt, no step
control, and prints ‖Δv‖/(Δt‖v‖) and max|ΔA|/Δt: the growth of the transient.
"""

from __future__ import annotations

import argparse
import math
import time

KINDS = {
    "crossed": ("triangle", "crossed"),
    "right": ("triangle", "right"),
    "left": ("triangle", "left"),
    "quadrilateral": ("quadrilateral", "crossed"),
    "unstructured": ("unstructured", "crossed"),
}


def trace_steps() -> None:
    """Print every pseudo-time step: Δt, Newton iterations, coupling passes, halvings, max |ΔA|."""
    import numpy as np

    from granular_fem.fem.transient import TransientFlow

    step = TransientFlow.step
    last: list[np.ndarray] = []

    def traced(self, dt=None):
        A0 = self.fabric.values().copy()
        info = step(self, dt)
        d = (self.fabric.values() - A0).ravel()
        cos = float(d @ last[0] / (np.linalg.norm(d) * np.linalg.norm(last[0]) + 1e-300)) if last else 0.0
        last[:] = [d]
        i = int(np.abs(d).argmax()) // (d.size // self.fabric.values().shape[0])
        X = self.fabric.space.tabulate_dof_coordinates()[i]
        L = self.fabric.velocity_gradient()
        nL = np.sqrt(np.einsum("nij,nij->n", L, L))
        j = int(nL.argmax())
        XL = self.fabric.space.tabulate_dof_coordinates()[j]
        print(
            f"  step {self.step_count}: dt {info.dt:.3e} newton {info.newton_iterations} "
            f"passes {info.coupling_iterations} halvings {info.halvings} max|dA| {np.abs(d).max():.2e} "
            f"at ({X[0]:.3f}, {X[1]:.3f}) cos(dA_k, dA_k-1) {cos:+.3f} max|L| {nL[j]:.3g} "
            f"at ({XL[0]:.3f}, {XL[1]:.3f}) median|L| {np.median(nL):.3g}",
            flush=True,
        )
        return info

    TransientFlow.step = traced
    attempt = TransientFlow._attempt

    def attempt_traced(self, dt, A_n):
        try:
            return attempt(self, dt, A_n)
        except Exception as exc:
            print(f"    attempt dt {dt:.3e} failed: {str(exc)[:160]}", flush=True)
            raise

    TransientFlow._attempt = attempt_traced


def fixed_step_march(problem, args, ny: int) -> None:
    """March the pseudo-time twin with a constant Δt; print the rates of change every few steps."""
    import numpy as np

    from granular_fem import _compat as C
    from granular_fem.fem.pseudo_time import transient_twin
    from granular_fem.verification import inclined_layer as layer

    twin = transient_twin(problem, True, layer.A_SS)
    _, vmap = C.collapse(twin.W.sub(0))
    vmap = np.asarray(vmap)
    t = 0.0
    for k in range(1, args.steps + 1):
        v0, A0 = twin.w.x.array[vmap].copy(), twin.fabric.values()
        try:
            info = twin.step(args.fixed_dt)
        except Exception as exc:  # noqa: BLE001 - report where the march ends
            print(f"{args.mesh} {ny}: step {k} failed at t = {t:.4f}: {str(exc)[:200]}", flush=True)
            return
        t += info.dt
        dv = np.linalg.norm(twin.w.x.array[vmap] - v0) / (info.dt * np.linalg.norm(v0))
        dA = np.abs(twin.fabric.values() - A0).max() / info.dt
        if k % max(1, args.steps // 25) == 0 or k < 4:
            print(
                f"{args.mesh} {ny} dt {args.fixed_dt:g}: t {t:.4f} |dv/dt|/|v| {dv:.3e} "
                f"max|dA/dt| {dA:.3e} halvings {info.halvings}",
                flush=True,
            )


def main() -> None:
    import dataclasses

    from granular_fem.verification import inclined_layer as layer

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mesh", choices=sorted(KINDS))
    ap.add_argument("ny", type=int, nargs="+", help="cells across the depth (unstructured: h = 1/n)")
    ap.add_argument("--max_strain_step", type=float, default=None)
    ap.add_argument("--first_strain_step", type=float, default=None)
    ap.add_argument("--max_steps", type=int, default=None)
    ap.add_argument("--max_rising", type=int, default=None)
    ap.add_argument("--petsc", nargs="*", default=[], help="PETSc options of the pseudo-time twin, key=value")
    ap.add_argument("--fixed_dt", type=float, default=None, help="march the twin with this constant dt (s)")
    ap.add_argument("--steps", type=int, default=150, help="steps of the --fixed_dt march")
    ap.add_argument("--trace", action="store_true", help="print every pseudo-time step")
    args = ap.parse_args()
    if args.trace:
        trace_steps()
    cell, diagonal = KINDS[args.mesh]
    if args.fixed_dt is not None:
        for ny in args.ny:
            fixed_step_march(layer.build_layer(ny, cell=cell, diagonal=diagonal), args, ny)
        return
    prev = None
    for ny in args.ny:
        t0 = time.process_time()
        problem = layer.build_layer(ny, cell=cell, diagonal=diagonal)
        changes = {
            k: getattr(args, k)
            for k in ("max_strain_step", "first_strain_step", "max_steps", "max_rising")
            if getattr(args, k) is not None
        }
        if args.petsc:
            extra = dict(kv.split("=", 1) for kv in args.petsc)
            problem.options = dataclasses.replace(problem.options, petsc_options=extra)
        if changes:
            problem.pseudo_time = dataclasses.replace(problem.pseudo_time, **changes)
        try:
            res = problem.solve()
        except Exception as exc:  # noqa: BLE001 - a ladder reports the failure and goes on
            print(f"{args.mesh} {ny}: FAILED after {time.process_time() - t0:.0f} s: {exc}", flush=True)
            prev = None
            continue
        e = layer.layer_errors(problem, res)
        pt = res.pseudo_time
        row = " ".join(f"{k} {v:.3e}" for k, v in e.items())
        if prev is not None:
            rates = {k: math.log(prev[1][k] / e[k]) / math.log(ny / prev[0]) for k in e}
            row += " | orders " + " ".join(f"{k} {v:.2f}" for k, v in rates.items())
        print(
            f"{args.mesh} {ny}: {row} | steps {pt.steps} strain {pt.strain:.2f} "
            f"dv {pt.velocity_change:.1e} dA {pt.fabric_change:.1e} | CPU {time.process_time() - t0:.0f} s",
            flush=True,
        )
        prev = (ny, e)


if __name__ == "__main__":
    main()

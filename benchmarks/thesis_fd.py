"""The thesis's explicit finite-difference scheme for the shear channel, as a timing and accuracy baseline.

The scheme (thesis section 3.3.1.6) is :mod:`granular_fem.verification.thesis_fd`.
``python benchmarks/thesis_fd.py --cells 25 50 100`` prints, for each grid, the
largest stable step found by bisection and the run's cost (steps, wall time),
and its wall-stress error against the 1-D reference :mod:`granular_fem.channel1d`
(``--no-reference`` to skip it).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

if __package__ in (None, "") and str(Path(__file__).resolve().parents[1]) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script from a checkout

from granular_fem.friction import ConstantFriction, FrictionLaw, JopFriction, PowerLawFriction  # noqa: E402
from granular_fem.shape import GrainShape  # noqa: E402
from granular_fem.stress import StressLaw  # noqa: E402
from granular_fem.verification.thesis_fd import (  # noqa: E402
    FLUX_FORMS,
    STARTS,
    FDConfig,
    largest_stable_step,
    run_thesis_fd,
    step_for_accuracy,
    wall_stress_error,
)


def _law_from_args(args) -> tuple[StressLaw, GrainShape]:
    from granular_fem.channel1d import thesis_channel_law

    friction: FrictionLaw
    if args.friction == "constant":
        friction = ConstantFriction(0.4)
    elif args.friction == "power":
        friction = PowerLawFriction(0.4, args.mu_1, args.alpha)
    else:
        friction = JopFriction(0.4, args.mu_2, args.I_0)
    return thesis_channel_law(args.r_g, args.weight, friction=friction, delta=args.delta, d_g=args.d_g)


def _best_time(cfg: FDConfig, repeats: int) -> float:
    """Smallest wall time of ``repeats`` identical runs (the machine may be shared)."""
    return min(run_thesis_fd(cfg).wall_time for _ in range(repeats))


def main(argv: list[str] | None = None) -> int:
    """Print the largest stable step, its cost and its error for each grid (see the module docstring)."""
    from dataclasses import replace

    from granular_fem.channel1d import ChannelConfig, run_channel

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, nargs="+", default=[25, 50, 100, 200], help="grid intervals N")
    ap.add_argument("--r_g", type=float, default=0.5)
    ap.add_argument("--weight", choices=("unit", "rate"), default="unit")
    ap.add_argument("--friction", choices=("constant", "power", "jop"), default="constant")
    ap.add_argument("--mu_1", type=float, default=1.0, help="power law μ_1")
    ap.add_argument("--alpha", type=float, default=1.0, help="power law α")
    ap.add_argument("--mu_2", type=float, default=0.8, help="Jop μ_2")
    ap.add_argument("--I_0", type=float, default=0.3, help="Jop I_0")
    ap.add_argument("--d_g", type=float, default=0.1, help="grain size d_g")
    ap.add_argument("--delta", type=float, default=1e-6, help="δ of |D|_δ")
    ap.add_argument("--strain", type=float, default=6.0, help="final strain")
    ap.add_argument("--start", choices=STARTS, default="linear")
    ap.add_argument("--flux", choices=FLUX_FORMS, default="product")
    ap.add_argument(
        "--perturbation",
        type=float,
        default=1e-4,
        help="velocity perturbation of the start that seeds unstable modes",
    )
    ap.add_argument(
        "--target",
        type=float,
        default=None,
        help="also find the largest step with max |ΔT12|/P_wall <= target",
    )
    ap.add_argument("--ref-cells", type=int, default=0, help="reference grid (default: the FD grid N)")
    ap.add_argument("--repeats", type=int, default=3, help="timing: best of this many runs")
    ap.add_argument(
        "--skip",
        type=float,
        default=None,
        help="leave t < skip·t_end out of the error (default 0, or 0.1 from rest)",
    )
    ap.add_argument("--no-reference", action="store_true", help="skip the 1-D reference error")
    args = ap.parse_args(argv)

    law, shape = _law_from_args(args)
    t_end = args.strain / 2.0
    skip = (0.1 if args.start == "rest" else 0.0) if args.skip is None else args.skip
    t_min = skip * t_end
    print(
        f"thesis FD scheme: r_g = {args.r_g}, weight = {args.weight}, friction = {args.friction}, "
        f"start = {args.start}, flux = {args.flux}, strain {args.strain} (t_end = {t_end}), "
        f"perturbation {args.perturbation:g}"
    )
    # err: max |ΔT12|/P_wall (t >= skip t_end) against the reference, unperturbed start, at dt_max;
    # inhomog: max |v - v_linear| at the end of the perturbed stability probe
    head = f"{'N':>6} {'dt_max':>10} {'steps':>7} {'time[s]':>8} {'us/step':>8} {'err':>10} {'inhomog':>9}"
    if args.target is not None:
        head += f" | {'dt(err<=' + format(args.target, 'g') + ')':>16} {'steps':>7} {'time[s]':>8}"
    print(head)
    references: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for N in args.cells:
        base = FDConfig(
            law,
            shape,
            N,
            dt=1.0,
            t_end=t_end,
            start=args.start,
            flux_form=args.flux,
            perturbation=args.perturbation,
        )
        dt, probe = largest_stable_step(base)
        clean = replace(base, perturbation=0.0)  # accuracy and cost: the unperturbed start
        res = run_thesis_fd(replace(clean, dt=dt))
        for _ in range(30):  # near the limit the unperturbed run may still fail: back off
            if res.stable:
                break
            dt *= 0.95
            res = run_thesis_fd(replace(clean, dt=dt))
        wt = _best_time(replace(clean, dt=dt), args.repeats)
        err = math.nan
        t_ref = T_ref = None
        if not args.no_reference:
            n_ref = args.ref_cells or N
            if n_ref not in references:
                ref = run_channel(
                    ChannelConfig(
                        law, shape.fabric_model(), t_end=t_end, n_cells=n_ref, start=args.start, n_output=601
                    )
                )
                references[n_ref] = (ref.t, ref.T12_wall)
            t_ref, T_ref = references[n_ref]
            err = wall_stress_error(res, t_ref, T_ref, t_min)
        line = (
            f"{N:>6} {dt:>10.4g} {res.n_steps:>7} {wt:>8.4f} {1e6 * wt / max(res.n_steps, 1):>8.1f} "
            f"{err:>10.3e} {probe.homogeneity:>9.2e}"
        )
        if args.target is not None and t_ref is not None:
            try:
                dta, ra = step_for_accuracy(clean, t_ref, T_ref, args.target, dt, t_min=t_min)
                wta = _best_time(replace(clean, dt=dta), args.repeats)
                line += f" | {dta:>16.4g} {ra.n_steps:>7} {wta:>8.4f}"
            except RuntimeError as e:
                line += f" | {str(e)}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

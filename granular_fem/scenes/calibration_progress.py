"""The progress lines of the calibration scene (:mod:`granular_fem.scenes.calibration_box`).

One line per fitted shape and one per FE box: the fit with its standard errors,
the box's FE − 0-D stress, how its steady fabric was found, and the verdicts of
the fixed-point and transient stability probes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .calibration_box import BoxCase
    from .calibration_fit import ShapeFit

__all__ = ["fit_line", "case_line"]


def fit_line(r_g: float, s: ShapeFit) -> str:
    """The progress line of one shape's fit."""
    line = (
        f"r_g = {r_g:<5g} φ = {s.law.phi:.4f} ± {s.stderr[0]:.4f}  η = {s.law.eta:+.4f} ± {s.stderr[1]:.4f}"
    )
    line += f"  cost = {s.fit.cost:.2e}" + ("" if s.identifiable else "  (spheres: φ(1 + 2η/3), η = 0)")
    free = s.unconstrained
    if s.identifiable and free is not None and free is not s.fit:
        line += f"  [unconstrained: η = {free.eta:+.4f}, cost = {free.cost:.2e}]"
    f = s.n1_fit
    if f is not None:
        line += (
            f"; FE box law: {f.name} ({s.variant[1]}) φ = {f.phi:.4f} η = {f.eta:+.4f} ν = {f.nu:+.4f} "
            f"(AIC {f.aic:.1f}, N1 in 2σ at {f.n1_within}/{len(f.states)} states)"
        )
    return line


def case_line(case: BoxCase) -> str:
    """The progress line of one FE box."""
    fab = "" if case.fabric_difference is None else f", fabric {case.fabric_difference:.1e}"
    fp = ""
    if case.fixed_point_converged is False:
        fp = f"; steady fabric NOT CONVERGED ({case.fabric_failure}; stresses at the 0-D fabric)"
    elif case.fabric_method == "pseudo_time":
        fp = f"; local fixed point unsettled (changes {case.fabric_changes[0]:.1e} -> "
        fp += f"{case.fabric_changes[-1]:.1e}), pseudo-time converged in {case.pseudo_time_steps} steps"
    elif case.fabric_method == "local":
        fp = f"; local fixed point converged in {case.fabric_iterations} iterations"
    if case.fabric_method is not None:
        fp += f" (final |dA| {case.final_fabric_change:.1e})"
    if case.fixed_point_stable is not None:
        fp += (
            f"; fixed point {'stable' if case.fixed_point_stable else 'UNSTABLE'} "
            f"(gain {case.fixed_point_gain:.3g}, multiplier {case.fixed_point_multiplier:+.3g}, "
            f"{case.probe_iterations} probe iterations)"
        )
    if case.transient is not None:
        tp = case.transient
        if tp.failure is not None:
            fp += f"; transient probe FAILED, stability not decided ({tp.failure})"
        else:
            verdict = {True: "stable", False: "UNSTABLE", None: "undecided"}[tp.stable]
            fp += f"; homogeneous state {verdict} under the coupled transient (growth rate "
            fp += f"{tp.growth_rate:+.3g} ± {tp.uncertainty:.1g} per unit strain, "
            fp += f"strain step {tp.strain_step:g})"
    return (
        f"FE r_g = {case.r_g:<5g} I = {case.I:<6g} max|T_fe - T_0d| = {case.stress_difference:.1e}{fab} "
        f"(Newton {case.newton_iterations}, {case.dofs} dofs, {case.wall_time:.1f} s){fp}"
    )

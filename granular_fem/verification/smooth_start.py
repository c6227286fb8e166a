"""A smooth, well-posed inhomogeneous transient of the shear channel: the temporal-order reference.

Rate-dependent power-law μ(I) (μ = 0.4 + 0.6 I^0.5), the thesis's 2-D law at
r_g = 0.5 (Table 3.2: φ_thesis = 4.01, η = ν = -0.26), d_g = 0.05; a periodic
strip 0.25 x 2 with 1 x 8 cells, walls at ±1 m/s confined by -T22 = 0.1 Pa.
The initial velocity ``1 - y + 0.3 sin(π y)`` keeps every point flowing, so the
problem stays well-posed and BDFk shows its order in self-convergence against a
small-step run.

The initial data (the velocity profile, p = 0.1, the isotropic fabric) are not
in balance: near the walls, where the shear rate is smallest and the power-law
μ(I)'s tangent viscosity largest, they launch a stiff initial layer (the first
interior velocity node accelerates at about 1 m/s², the wall shear rate falls
from 0.041 to 0.025 in 5 ms); ``relaxed_from`` starts a run past that layer.

Finite-element code: dolfinx is imported when a function is called.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

import numpy as np

from ..parameters import THESIS_ETA, THESIS_PHI_LIBRARY

if TYPE_CHECKING:
    from ..fem.stepping import Scheme, StepInfo
    from ..fem.transient import TransientFlow

__all__ = ["smooth_start", "states_at"]


def smooth_start(
    scheme: Scheme,
    dt: float,
    t_end: float,
    relaxed_from: TransientFlow | None = None,
    callback: Callable[[TransientFlow, StepInfo], None] | None = None,
) -> TransientFlow:
    """Run the smooth start (module docstring) with BDF ``scheme`` and step dt to t_end.

    Args:
        scheme: the time scheme of :class:`~granular_fem.fem.transient.TimeStepping` ("bdf1", "bdf2").
        dt: time step (s).
        t_end: final time (s).
        relaxed_from: a flow of the same set-up (same mesh, spaces and DOF layout);
            the run starts from its state and time instead of the raw initial data.
        callback: ``callback(flow, info)`` after every step (as ``TransientFlow.run``).

    Returns:
        The :class:`~granular_fem.fem.transient.TransientFlow` at t_end.
    """
    from mpi4py import MPI

    from ..fem import NormalStress, Velocity, rectangle
    from ..fem.transient import TimeStepping, TransientFlow
    from ..friction import PowerLawFriction
    from ..shape import GrainShape
    from ..stress import StressLaw

    H, length = 2.0, 0.25
    dom = rectangle(MPI.COMM_WORLD, length, H, 1, 8)
    law = StressLaw.thesis_2d(PowerLawFriction(0.4, 0.6, 0.5), THESIS_PHI_LIBRARY, THESIS_ETA, d_g=0.05)
    walls = [Velocity("bottom", (1.0,), (0,)), Velocity("top", (-1.0,), (0,))]
    flow = TransientFlow(
        dom,
        law,
        walls + [NormalStress("bottom", 0.1), NormalStress("top", 0.1)],
        TimeStepping(dt=dt, t_end=t_end, scheme=scheme),
        shape=GrainShape(0.5),
        periodic=("right", "left", (-length, 0.0)),
    )
    flow.set_initial(
        velocity=lambda x: np.vstack([1 - x[1] + 0.3 * np.sin(np.pi * x[1]), 0 * x[0]]), pressure=0.1
    )
    if relaxed_from is not None:  # same mesh and spaces, so the same DOF layout
        for dst in (flow.w, flow.w_n, flow.w_nm1):
            dst.x.array[:] = relaxed_from.w.x.array
        # r_g = 0.5 is not a sphere: both flows have a fabric
        assert flow.fabric is not None and relaxed_from.fabric is not None
        flow.fabric.set(relaxed_from.fabric.values())
        flow.t = relaxed_from.t
    flow.run(callback=callback)
    return flow


def states_at(scheme: Scheme, dt: float, t_end: float, times: Iterable[float]) -> dict:
    """(velocity DOFs, fabric) of the smooth start at the given times, keyed by time.

    Raises:
        ValueError: a requested time is not on the step grid (within 1e-9 s).
    """
    times = tuple(times)
    out = {}

    def record(flow: TransientFlow, info: StepInfo) -> None:
        assert flow.fabric is not None  # the smooth start's grains are not spheres
        for t in times:
            if abs(flow.t - t) < 1e-9:
                out[t] = (flow.velocity().x.array.copy(), flow.fabric.values())

    smooth_start(scheme, dt, t_end, callback=record)
    missing = sorted(set(times) - set(out))
    if missing:
        raise ValueError(f"states_at: times {missing} are not on the step grid of dt = {dt:g}")
    return out

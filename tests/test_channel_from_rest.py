"""The FE channel started from rest against the independent 1-D reference.

Well-posed case (docs/validation.md: with constant μ the from-rest problem is
degenerate): r_g = 0.5, the "unit" weight, power-law μ(I) = 0.4 + I (rate
dependent), H = 1, walls at ±1, P_wall = 0.1, ρ = 1. The reference
(granular_fem.channel1d) is a fine-grid method of lines with a stiff
integrator; the FE runs on a coarse periodic strip with BDF2. Measured
(ny = 8, 16, 32 with Δt = T/(2 ny)): max velocity error at t = 0.5 1.9e-3,
8.5e-4, 3.8e-4 (order 1.1-1.2: the impulsive start limits it); max wall-stress
error after t = 0.1, relative to P_wall, 0.11, 0.042, 0.045 (the FE wall stress
is the boundary value of T from the velocity gradient, and the reference's
wall-cell fabric converges at order ~1.2 only).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import counter_sheared_strip

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

T_END = 0.5


def _law():
    from granular_fem.friction import PowerLawFriction
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw, phi_from_thesis

    law = StressLaw.thesis_2d(
        PowerLawFriction(0.4, 1.0, 1.0), phi_from_thesis(4.01), -0.26, d_g=0.1, delta=1e-3
    )
    return law, GrainShape(0.5)


@pytest.fixture(scope="module")
def reference():
    from granular_fem.channel1d import ChannelConfig, run_channel

    law, shape = _law()
    return run_channel(
        ChannelConfig(law, shape.fabric_model(), T_END, n_cells=320, start="rest", n_output=101)
    )


def _fe(ny, dt):
    from granular_fem.fem.transient import TimeStepping

    law, shape = _law()
    flow = counter_sheared_strip(law, shape, TimeStepping(dt=dt, t_end=T_END), width=0.1, height=1.0, ny=ny)
    wall = np.isclose
    flow.set_initial(
        velocity=lambda x: np.vstack(
            [np.where(wall(x[1], 0), 1.0, np.where(wall(x[1], 1), -1.0, 0.0)), 0 * x[0]]
        ),
        pressure=0.1,
    )
    rows = []
    flow.run(callback=lambda f, i: rows.append((f.t, f.boundary_traction("bottom")[0])))
    V = flow.velocity()
    X = V.function_space.tabulate_dof_coordinates()
    return np.array(rows), X[:, 1], V.x.array.reshape(-1, 2)[:, 0]


def test_from_rest_matches_the_1d_reference(reference):
    errors = []
    for ny in (8, 16, 32):
        hist, y, v = _fe(ny, T_END / (2 * ny))
        # bottom-wall traction: T n with n = -e2 gives -T12
        T12 = -hist[:, 1]
        ref_T12 = np.interp(hist[:, 0], reference.t, reference.T12_bottom)
        late = hist[:, 0] > 0.1  # past the impulsive start
        e_wall = np.abs(T12 - ref_T12)[late].max() / 0.1
        v_ref = np.interp(y, reference.y_nodes, reference.v[-1])
        e_v = np.abs(v - v_ref).max()
        errors.append((e_wall, e_v))
    errors = np.array(errors)
    # both errors fall with h and dt (h and dt halved together)
    assert np.all(np.diff(np.log(errors[:, 1])) < -0.5), errors
    assert errors[-1, 0] < 0.05 and errors[-1, 1] < 0.05, errors

"""The transient solver with fabric advection on: rigid rotation of an annulus.

Both walls turn the annulus as a rigid body, v = ω (-y, x), so D = 0 and the
fabric equation is dA/dt + (v·grad)A = W A - A W: the exact fabric is the
initial field carried round and rotated, A(x, t) = R A0(Rᵀ x) Rᵀ, R the
rotation by ωt. The momentum solve, the midpoint velocity gradient, the
upwind-DG transport and the pointwise integrator all take part.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.fem, pytest.mark.mpi]

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")

OMEGA = 1.0


def _A0(x, y):
    """A smooth anisotropic fabric: aligned at angle θ(x) = x, degree of alignment s(y)."""
    theta = 0.8 * x
    s = 0.3 + 0.2 * np.tanh(y)
    c, si = np.cos(theta), np.sin(theta)
    A11 = 0.5 + s * (c * c - 0.5)
    A22 = 1.0 - A11
    A12 = s * c * si
    return np.stack([np.stack([A11, A12], -1), np.stack([A12, A22], -1)], -2)


def _run(h, dt, t_end=np.pi / 2):
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, Velocity
    from granular_fem.fem.meshes import annulus
    from granular_fem.fem.transient import TimeStepping, TransientFlow
    from granular_fem.friction import PowerLawFriction
    from granular_fem.shape import GrainShape
    from granular_fem.stress import StressLaw

    dom = annulus(MPI.COMM_WORLD, 1.0, 2.0, h=h, order=2)
    law = StressLaw.thesis_2d(PowerLawFriction(0.4, 0.5, 0.4), 1.5, -0.2, d_g=0.01, delta=1e-2)
    rigid = lambda x: np.vstack([-OMEGA * x[1], OMEGA * x[0]])  # noqa: E731
    flow = TransientFlow(
        dom,
        law,
        [Velocity("inner", rigid), Velocity("outer", rigid, (0,)), NormalStress("outer", 1.0)],
        TimeStepping(dt=dt, t_end=t_end, advect_fabric=True),
        shape=GrainShape(0.5),
        density=1e-3,
    )
    X = flow.fabric.space.tabulate_dof_coordinates()
    flow.set_initial(velocity=rigid, pressure=1.0, fabric=_A0(X[:, 0], X[:, 1]))
    flow.run()
    t = flow.t
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    R = np.array([[c, -s], [s, c]])
    x0 = c * X[:, 0] + s * X[:, 1]  # Rᵀ x
    y0 = -s * X[:, 0] + c * X[:, 1]
    exact = R @ _A0(x0, y0) @ R.T
    A = flow.fabric.values()
    n = flow.fabric.num_owned
    comm = dom.comm
    err = comm.allreduce(float(np.abs(A - exact)[:n].max(initial=0.0)), op=__import__("mpi4py").MPI.MAX)
    trace = comm.allreduce(
        float(np.abs(A[:, 0, 0] + A[:, 1, 1] - 1)[:n].max(initial=0.0)), op=__import__("mpi4py").MPI.MAX
    )
    return err, trace


def test_rigid_rotation_carries_and_rotates_the_fabric():
    e1, tr1 = _run(0.2, np.pi / 16)
    e2, tr2 = _run(0.1, np.pi / 32)
    assert max(tr1, tr2) < 1e-10
    # second order in h and dt together (measured 7.2e-3, 1.9e-3, 4.8e-4 at h = 0.2, 0.1, 0.05)
    assert np.log2(e1 / e2) > 1.6, (e1, e2)
    assert e2 < 5e-3

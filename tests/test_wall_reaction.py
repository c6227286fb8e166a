"""Wall force and torque by the variational reaction (granular_fem.fem.fields), against exact balances.

The reaction R(w; φ) of a wall, φ its rigid motion at the wall's velocity
nodes and zero elsewhere, closes the discrete momentum balance: summed over
the walls, with the loads and the body force, it vanishes to solver tolerance
(the global rigid motions are test functions, and T : grad φ = 0 for a
rotation φ). So, exactly up to the solver's tolerance:

* annular cell (2-D and the README's 3-D cell), the inner wall driven by the
  traction τ_w e_θ under the pressure P, the outer wall at rest: the inner
  wall's moment on the grains is the imposed one, ∫ (x × t) ds, and the outer
  wall's is minus it; both are 2π R_i² τ_w (2-D) or 2π R_i² H τ_w (3-D) up to
  the curved mesh's geometric error;
* an inclined layer between a no-slip base and a confining lid, periodic in
  x: the base's force on the grains is minus the weight, plus the lid's load
  P L, steady and after a BDF1 step (then plus the layer's momentum change).

The stress integral ∫ T_h n ds, the method used before, misses these by the
discretisation error (26 % of the README cell's torque at h = 0.25).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

TOL = 1e-8  # relative: Newton's tolerances (snes_rtol 1e-9, snes_atol 1e-10) on O(1) loads


def _law():
    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw

    return StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.02, delta=1e-3)


def _imposed_moment(domain, t):
    """∫_inner (x × t)_z ds of the UFL traction t on the discrete inner wall."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    x = ufl.SpatialCoordinate(domain.mesh)
    local = fem.assemble_scalar(C.form((x[0] * t[1] - x[1] * t[0]) * domain.ds("inner")))
    return domain.comm.allreduce(local, op=MPI.SUM)


@pytest.mark.mpi
def test_annulus_torque_balance_2d():
    """2-D Couette cell: the reaction moments of both walls are the imposed 2π R_i² τ_w."""
    import ufl
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, SteadyFlow, Traction, Velocity, fields
    from granular_fem.fem.meshes import annulus

    R_i, R_o, P, tau_w = 1.0, 1.5, 1.0, 0.6
    domain = annulus(MPI.COMM_WORLD, R_i=R_i, R_o=R_o, h=0.25)

    def drive(x):
        return tau_w * ufl.as_vector([-x[1], x[0]]) / ufl.sqrt(x[0] ** 2 + x[1] ** 2)

    flow = SteadyFlow(
        domain, _law(), [NormalStress("inner", P), Traction("inner", drive), Velocity("outer", (0.0, 0.0))]
    )
    flow.solve()
    n = ufl.FacetNormal(domain.mesh)
    imposed = _imposed_moment(domain, drive(ufl.SpatialCoordinate(domain.mesh)) - P * n)
    exact = 2 * math.pi * R_i**2 * tau_w
    assert imposed == pytest.approx(exact, rel=1e-4)  # the order-2 mesh's geometric error
    inner = fields.boundary_torque(flow, "inner")
    outer = fields.boundary_torque(flow, "outer")
    assert inner == pytest.approx(imposed, rel=TOL)
    assert outer == pytest.approx(-imposed, rel=TOL)
    stress = fields.boundary_torque(flow, "inner", method="stress")
    assert abs(stress - exact) > 100 * abs(inner - exact)  # the stress integral is the inaccurate one
    diag = fields.diagnostics(flow)["boundaries"]
    assert (
        diag["inner"]["torque"] == pytest.approx(imposed, rel=TOL) and diag["inner"]["method"] == "reaction"
    )
    # the outer wall holds the cell: its force balances the inner wall's (no body force)
    assert np.allclose(np.add(diag["inner"]["force"], diag["outer"]["force"]), 0.0, atol=TOL * P * R_i)


def test_readme_3d_cell_torque():
    """The README's 3-D cell (h = 0.25): M_z = 0.471 on the inner wall, -0.471 on the outer one."""
    import ufl
    from mpi4py import MPI

    from granular_fem.fem import FreeSlip, NormalStress, SteadyFlow, Traction, Velocity, fields
    from granular_fem.fem.meshes import annular_cell_3d

    R_i, H, P, tau_w = 0.5, 0.5, 1.0, 0.6
    domain = annular_cell_3d(MPI.COMM_WORLD, R_i=R_i, R_o=1.0, height=H, h=0.25)

    def drive(x):
        r = ufl.sqrt(x[0] ** 2 + x[1] ** 2)
        return tau_w * ufl.as_vector([-x[1] / r, x[0] / r, 0.0])

    flow = SteadyFlow(
        domain,
        _law(),
        [
            NormalStress("inner", P),
            Traction("inner", drive),
            Velocity("outer", (0.0, 0.0, 0.0)),
            FreeSlip("bottom", axis=2),
            FreeSlip("top", axis=2),
        ],
    )
    flow.solve()
    n = ufl.FacetNormal(domain.mesh)
    imposed = _imposed_moment(domain, drive(ufl.SpatialCoordinate(domain.mesh)) - P * n)
    exact = 2 * math.pi * R_i**2 * H * tau_w  # 0.4712
    assert imposed == pytest.approx(exact, rel=1e-4)
    diag = fields.diagnostics(flow)["boundaries"]
    assert diag["inner"]["torque"][2] == pytest.approx(imposed, rel=TOL)
    assert diag["outer"]["torque"][2] == pytest.approx(-imposed, rel=TOL)
    # the stress integral gave 0.348 here
    assert fields.boundary_torque(flow, "inner", method="stress")[2] == pytest.approx(0.348, abs=5e-3)


THETA, RHO, G, L, H_LAYER, P_LID = 0.4, 2.0, 1.0, 0.5, 1.0, 0.5


def _inclined_layer(transient: bool):
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, SteadyFlow, Velocity, fields, rectangle
    from granular_fem.fem.transient import TimeStepping, TransientFlow

    domain = rectangle(MPI.COMM_WORLD, L, H_LAYER, 2, 6)
    g = (G * math.sin(THETA), -G * math.cos(THETA))
    conditions = [Velocity("bottom", (0.0, 0.0)), NormalStress("top", P_LID)]
    periodic = ("right", "left", (-L, 0.0))
    if transient:
        flow = TransientFlow(
            domain,
            _law(),
            conditions,
            TimeStepping(dt=0.05, t_end=0.1, scheme="bdf1"),
            density=RHO,
            body_force=g,
            periodic=periodic,
        )
        flow.set_initial(pressure=P_LID)
        flow.run()
    else:
        flow = SteadyFlow(domain, _law(), conditions, body_force=g, density=RHO, periodic=periodic)
        flow.solve()
    return flow, fields


@pytest.mark.mpi
@pytest.mark.parametrize("transient", [False, True])
def test_inclined_layer_wall_force_is_the_weight(transient):
    """Base force on the grains = -(weight) + P L e_y (+ the momentum change of a BDF1 step)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    flow, fields = _inclined_layer(transient)
    weight = RHO * G * L * H_LAYER * np.array([math.sin(THETA), -math.cos(THETA)])
    expected = -weight + np.array([0.0, P_LID * L])
    if transient:  # ρ ∫ (v - v_prev)/Δt dx of the last step
        v, _ = ufl.split(flow.w)
        v_prev, _ = ufl.split(flow.w_nm1)
        dv = [
            flow.domain.comm.allreduce(
                fem.assemble_scalar(C.form(RHO * (v[i] - v_prev[i]) / flow.history[-1].dt * ufl.dx)),
                op=MPI.SUM,
            )
            for i in range(2)
        ]
        assert abs(dv[0]) > 1e-3 * abs(weight[0])  # the layer is accelerating: the inertia term matters
        expected = expected + np.array(dv)
    force = fields.boundary_force(flow, "bottom")
    assert force == pytest.approx(expected, rel=TOL, abs=TOL * abs(weight[1]))
    # the lid's load is the imposed one: -P L e_y
    assert fields.boundary_force(flow, "top") == pytest.approx([0.0, -P_LID * L], abs=TOL * abs(weight[1]))
    diag = fields.diagnostics(flow)
    assert sorted(diag["boundaries"]) == ["bottom", "top"]  # no periodic side
    assert diag["boundaries"]["bottom"]["force"] == pytest.approx(force.tolist(), rel=1e-12, abs=1e-14)
    with pytest.raises(ValueError, match="periodic side"):
        fields.boundary_force(flow, "left")


def test_unknown_method_is_refused_and_the_cache_lets_the_problem_go():
    import gc
    import weakref

    flow, fields = _inclined_layer(False)
    with pytest.raises(ValueError, match="method"):
        fields.boundary_force(flow, "bottom", method="traction")
    fields.diagnostics(flow)
    alive = weakref.ref(flow)
    del flow
    gc.collect()
    assert alive() is None

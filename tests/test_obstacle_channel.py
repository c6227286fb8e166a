"""The towed cylinder with fabric advection (scenes/obstacle_channel.py): mesh, invariants, the wake, MPI.

In the cylinder's frame the grains arrive as an isotropic plug, shear round
the cylinder and leave as a plug again (D = 0 away from the cylinder). With
the transport term the fabric acquired round the cylinder is carried
downstream unchanged: a wake of flow-aligned fabric reaches the outlet, and
the fabric upstream stays nearly isotropic. Without it the fabric can only
change where D ≠ 0: the downstream plug keeps A = 1/2, and the fabric just
ahead of and just behind the cylinder becomes alike (the flow is nearly
fore-aft symmetric). The tests assert the first picture and, as a control,
the second.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")

QUICK_T_END = 2.0  # the wake reaches the outlet (L - x_c = 1.4 at U = 1) and settles there


def _stepping(advect: bool = True, t_end: float = QUICK_T_END):
    from granular_fem.fem.transient import TimeStepping

    return TimeStepping(dt=0.1, t_end=t_end, convection=True, advect_fabric=advect, coupling="lagged")


def _run(advect: bool = True, t_end: float = QUICK_T_END, comm=None, writer_path=None):
    import time

    from mpi4py import MPI

    from granular_fem.scenes.obstacle_channel import ObstacleChannel, run_obstacle_channel

    t0 = time.perf_counter()
    run, flow = run_obstacle_channel(
        ObstacleChannel(),
        _stepping(advect, t_end),
        comm=comm or MPI.COMM_WORLD,
        writer_path=writer_path,
        write_every=10,
    )
    run.wall_time = time.perf_counter() - t0
    return run, flow


@pytest.fixture(scope="module")
def advected(tmp_path_factory):
    """The quick scene with fabric advection (serial; the XDMF written to a temporary folder)."""
    from mpi4py import MPI

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("serial fixture")
    path = tmp_path_factory.mktemp("obstacle") / "fields.xdmf"
    run, flow = _run(writer_path=path)
    return run, flow, path


def test_mesh_has_the_named_groups_and_a_curved_cylinder():
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.meshes import obstacle_channel

    comm = MPI.COMM_WORLD
    errors = {}
    for order in (1, 2):
        dom = obstacle_channel(
            comm,
            length=2.0,
            height=1.0,
            centre=(0.6, 0.5),
            radius=0.1,
            h=0.1,
            h_obstacle=0.03,
            order=order,
            periodic=False,
        )
        assert set(dom.boundaries) == {"bottom", "top", "left", "right", "obstacle"}
        one = fem.Constant(dom.mesh, C.ScalarType(1.0))

        def measure(m, one=one):
            return comm.allreduce(fem.assemble_scalar(C.form(one * m)), op=MPI.SUM)

        lengths = {name: measure(dom.ds(name)) for name in dom.boundaries}
        assert lengths["bottom"] == pytest.approx(2.0, rel=1e-12)
        assert lengths["top"] == pytest.approx(2.0, rel=1e-12)
        assert lengths["left"] == pytest.approx(1.0, rel=1e-12)
        assert lengths["right"] == pytest.approx(1.0, rel=1e-12)
        area = comm.allreduce(fem.assemble_scalar(C.form(one * ufl.dx(domain=dom.mesh))), op=MPI.SUM)
        errors[order] = (
            abs(lengths["obstacle"] / (2 * np.pi * 0.1) - 1),
            abs(area / (2.0 - np.pi * 0.01) - 1),
        )
    print("relative errors of the circle's length and the area, straight / curved:", errors)
    # second-order geometry: the chord error θ²/24 (3e-3 here) becomes O(θ⁴)
    assert errors[2][0] < 3e-5 and errors[1][0] > 100 * errors[2][0]
    assert errors[2][1] < 1e-6


def test_a_mesh_without_the_cylinder_is_refused_by_name():
    from mpi4py import MPI

    from granular_fem.fem import rectangle
    from granular_fem.scenes.obstacle_channel import ObstacleChannel, build_obstacle_channel, channel_material

    dom = rectangle(MPI.COMM_WORLD, 2.0, 1.0, 4, 2)
    cfg = ObstacleChannel()
    with pytest.raises(KeyError, match="obstacle"):
        build_obstacle_channel(cfg, channel_material(cfg), _stepping(), domain=dom)


def test_invalid_configuration_is_refused():
    from granular_fem.scenes.obstacle_channel import ObstacleChannel

    with pytest.raises(ValueError, match="5 radii"):
        ObstacleChannel(centre_x=0.2)
    with pytest.raises(ValueError, match="U"):
        ObstacleChannel(U=0.0)
    with pytest.raises(ValueError, match="eta"):
        ObstacleChannel(eta=0.3)


def test_convergence_flags_name_what_was_measured():
    """The summary's "converged in h" flags: the measured ladders' verdicts, else "not checked"."""
    from dataclasses import replace

    from granular_fem.friction import BarkerGrayFriction
    from granular_fem.scenes.obstacle_channel import (
        FRICTIONS,
        ObstacleChannel,
        channel_material,
        convergence_in_h,
    )

    default = ObstacleChannel()
    flags = convergence_in_h(default, channel_material(default))
    assert flags["drag"].startswith("not converged") and flags["wake_S"] == "not checked"
    # the stress-integral drag is a diagnostic for every law, measured or not
    assert flags["traction_drag"].startswith("not converged (a diagnostic")
    # the demo's full channel (longer, finer) has the same grains and cross-section
    full = ObstacleChannel(length=3.0, centre_x=0.8, h=0.05, h_obstacle=0.015)
    assert convergence_in_h(full, channel_material(full))["drag"] == flags["drag"]
    bg = ObstacleChannel(friction=BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069))
    assert bg == ObstacleChannel(friction=FRICTIONS["barker-gray"])  # the demo's --friction barker-gray
    flags = convergence_in_h(bg, channel_material(bg))
    # the drag converges, to a limit this mesh is not at; the wake's fabric at t = 2 is a transient
    assert flags["drag"].startswith("converging, not converged on this mesh") and "3.35" in flags["drag"]
    assert flags["wake_S"].startswith("not converged")
    assert flags["outlet_S"] == "not checked"
    # other grains, or a material passed beside the configuration: nothing was measured
    other = replace(default, eta=-0.2)
    for flags in (
        convergence_in_h(other, channel_material(other)),
        convergence_in_h(default, channel_material(other)),
    ):
        assert flags.pop("traction_drag").startswith("not converged (a diagnostic")
        assert set(flags.values()) == {"not checked"}


def test_steady_test_states_its_window_and_tolerance():
    from granular_fem.scenes.verdict import steady_test

    t = np.linspace(0.0, 2.0, 21)
    settled = steady_test(t, {"F": 8.0 + 1e-6 * t, "S": 0.36 + 0.0 * t}, window=0.5, tol=1e-3)
    assert settled["reached"] and settled["window"] == [1.5, 2.0]
    assert settled["relative_variation"]["F"] == pytest.approx(0.5e-6 / 8.0, rel=1e-6)
    drifting = steady_test(t, {"F": 8.0 + t}, window=0.5, tol=1e-3)
    assert not drifting["reached"] and drifting["relative_variation"]["F"] == pytest.approx(0.5 / 10.0)
    short = steady_test(t[:3], {"F": t[:3]}, window=0.5, tol=1e-3)
    assert not short["reached"] and short["reason"] == "history shorter than the window"


def _potential_flow_transport(h: float) -> tuple[float, float]:
    """Steady upwind-DG transport round the cylinder with exact inflow data: (L2 error, trace defect).

    The potential flow past a cylinder, v = ∇⊥ψ with ψ = U y' (1 - R²/r²)
    (x' = x - x_c, y' = y - y_c, r = |x'|), is divergence free and tangential
    on the cylinder; v·∇A = 0 is solved by any A = G(ψ), constant along the
    streamlines. The fabric entering (on the left, and on the stretches of the
    walls that v crosses inwards) is G(ψ), a fabric of varying degree and
    direction of alignment; BDF1 with Δt = 10⁸ is the steady DG problem K A = f.
    """
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem.advection import FabricAdvection
    from granular_fem.fem.fabric_field import FabricField
    from granular_fem.fem.meshes import obstacle_channel

    R, xc, yc, U = 0.1, 0.6, 0.5, 1.0
    dom = obstacle_channel(
        MPI.COMM_WORLD,
        length=2.0,
        height=1.0,
        centre=(xc, yc),
        radius=R,
        h=h,
        h_obstacle=h / 3,
        periodic=False,
    )
    msh = dom.mesh

    def velocity(x):
        xp, yp = x[0] - xc, x[1] - yc
        r2 = xp**2 + yp**2
        return np.vstack([U * (1 - R**2 * (xp**2 - yp**2) / r2**2), -2 * U * R**2 * xp * yp / r2**2])

    x = ufl.SpatialCoordinate(msh)
    xp, yp = x[0] - xc, x[1] - yc
    psi = U * yp * (1 - R**2 / (xp**2 + yp**2))
    a, theta = 0.4 + 0.3 * ufl.sin(6 * psi), 3.0 * psi
    c2, s2 = ufl.cos(2 * theta), ufl.sin(2 * theta)
    exact = 0.5 * ufl.Identity(2) + 0.5 * a * ufl.as_matrix([[c2, s2], [s2, -c2]])
    v = fem.Function(C.functionspace(msh, C.element("Lagrange", msh, 2, (2,))))
    v.interpolate(velocity)
    fabric = FabricField(msh, 1)
    adv = FabricAdvection(fabric, v, 1e8, scheme="bdf1", inflow=exact)
    defect = adv.apply()["trace_defect"]
    adv.destroy()
    e = fabric.A - exact
    dx = ufl.dx(domain=msh, metadata={"quadrature_degree": 6})
    err = np.sqrt(msh.comm.allreduce(fem.assemble_scalar(C.form(ufl.inner(e, e) * dx)), op=MPI.SUM))
    return err, defect


def test_inflow_fabric_is_carried_round_the_cylinder_at_second_order():
    hs = [0.2, 0.1, 0.05]
    runs = [_potential_flow_transport(h) for h in hs]
    errors = [r[0] for r in runs]
    rates = np.diff(np.log(errors)) / np.diff(np.log(hs))
    # measured: errors 3.4e-2, 9.1e-3, 2.3e-3 (and 5.4e-4 at h = 0.025), rates 1.89, 2.00 (2.05)
    print("steady transport round the cylinder: errors", errors, "rates", rates)
    assert np.all(rates > 1.8), (errors, rates)
    assert max(r[1] for r in runs) < 1e-12  # tr A = 1 from the unit-trace inflow alone


def test_quick_scene_runs_and_keeps_the_fabric_invariants(advected):
    run, flow, _ = advected
    s = run.summary()
    print("quick obstacle channel:", {k: v for k, v in s.items() if not k.endswith("_A")})
    print(f"wall time {run.wall_time:.1f} s")
    assert run.status == "completed"
    assert flow.t == pytest.approx(QUICK_T_END)
    assert s["trace_defect"] < 1e-12  # tr A = 1 at every node
    assert s["min_eigenvalue"] > -1e-12  # A PSD at every node (DG1: then in every cell)
    A = flow.fabric.values()
    assert np.allclose(A, np.swapaxes(A, 1, 2), rtol=0, atol=0)
    assert s["min_dissipation"] >= 0.0
    # the drag points downstream and the flow is symmetric about the centre line (F_y ≈ 0)
    Fx, Fy = s["drag_N_per_m"]
    assert Fx > 0 and abs(Fy) < 0.01 * Fx
    # the verdicts: no state criterion fired, the drag passes the steady test (measured relative
    # variation 4e-5 over the last 0.5 s) and is flagged as not converged in h (an ill-posed law)
    assert s["breakdown"] is None and s["events"] == []
    assert s["steady_state"]["drag"]["reached"], s["steady_state"]
    assert s["steady_state"]["drag"]["relative_variation"]["drag_x"] < 1e-3
    assert s["converged_in_h"]["drag"].startswith("not converged")
    assert s["values_are"] == (
        "steady (by the stated test)" if s["steady_state"]["reached"] else "NOT steady: at t_end"
    )


def test_drag_closes_the_momentum_balance(advected):
    """The reaction drag equals the tractions on the outer boundaries (less ρ (v·∇)v), near steady state.

    ∫_∂Ω T n ds = ∫ ρ Dv/Dt dx, so the force on the cylinder, -∫_obstacle T n ds,
    is the x-traction on left, right, bottom and top minus the convective
    momentum (∂v/∂t ≈ 0 here). Measured on the quick mesh: 7.99 against 8.12
    (1.6 %; 1.1 % at h = 0.05); the stress integrated on the cylinder gives 7.25.
    """
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    run, flow, _ = advected
    msh = flow.domain.mesh
    n = ufl.FacetNormal(msh)
    v, _ = ufl.split(flow.w)

    def total(expr):
        return msh.comm.allreduce(fem.assemble_scalar(C.form(expr)), op=MPI.SUM)

    t = ufl.dot(flow.stress, n)
    outer = sum(total(t[0] * flow.domain.ds(b)) for b in ("left", "right", "bottom", "top"))
    inertia = total(run.config.density * (ufl.grad(v) * v)[0] * flow.dx)
    Fx = run.drag[-1][0]
    print(
        f"drag: reaction {Fx:.4f}, outer tractions - inertia {outer - inertia:.4f}, stress on the "
        f"cylinder {run.traction_drag[0]:.4f}"
    )
    assert Fx == pytest.approx(outer - inertia, rel=0.03)
    assert run.traction_drag[0] == pytest.approx(Fx, rel=0.15)


def test_fabric_wake_is_carried_downstream(advected):
    run, _, _ = advected
    w = run.final
    # isotropic inflow, and the plug ahead of the cylinder does not shear it
    assert w["inlet"]["S"] < 0.01
    # ahead of the cylinder the grains are compressed along the flow: aligned across it
    assert abs(np.degrees(w["upstream"]["theta"])) > 60.0
    # behind it they have been sheared round the cylinder: a wake of flow-aligned fabric,
    # far more anisotropic than the mirror window upstream (measured ratio 8.7)
    assert w["wake"]["S"] > 4.0 * w["upstream"]["S"]
    assert abs(np.degrees(w["wake"]["theta"])) < 10.0
    # the plug carries it unchanged to the outlet (measured S 0.36 in the wake and at the outlet)
    assert w["outlet"]["S"] > 0.2
    assert w["outlet"]["S"] == pytest.approx(w["wake"]["S"], rel=0.1)
    assert abs(np.degrees(w["outlet"]["theta"])) < 10.0
    # and the window means have settled: steady over the last half second
    for name in ("upstream", "wake", "outlet"):
        S = np.asarray(run.S[name])
        assert abs(S[-1] - S[-6]) < 0.01 * max(S[-1], 0.05), (name, S[-6:])


def test_without_advection_there_is_no_wake():
    # the control: the same run with the transport term off (a comparison the scene warns about)
    with pytest.warns(RuntimeWarning, match="advect_fabric is off"):
        run, _ = _run(advect=False)
    w = run.final
    assert w["outlet"]["S"] < 0.01  # the downstream plug never shears: A stays 1/2
    assert w["wake"]["S"] < 1.5 * w["upstream"]["S"]  # ahead and behind alike (measured ratio 1.1)
    assert abs(np.degrees(w["wake"]["theta"])) > 60.0  # behind: stretched across the flow, not along it


def test_xdmf_holds_the_named_fields(advected):
    h5py = pytest.importorskip("h5py")
    _, _, path = advected
    with h5py.File(path.with_suffix(".h5"), "r") as f:
        names = set(f["Function"].keys())
        steps = {name: sorted(f["Function"][name].keys()) for name in names}
        A = np.asarray(f["Function"]["fabric A [1]"][steps["fabric A [1]"][-1]])
    for name in (
        "velocity [m s^-1]",
        "pressure [Pa]",
        "fabric A [1]",
        "fabric eigenvalues [1]",
        "fabric principal direction [1]",
        "stress T [Pa]",
    ):
        assert name in names, (name, sorted(names))
        assert len(steps[name]) == 3  # t = 0, 1, 2 (every 10th step)
    A = A.reshape(-1, 3, 3)
    assert np.abs(A[:, 0, 0] + A[:, 1, 1] - 1.0).max() < 1e-12


@pytest.mark.mpi
def test_two_ranks_equal_one():
    """1 and 2 ranks give the same drag and window means (to solver tolerance)."""
    from mpi4py import MPI

    t_end = 0.6
    world, _ = _run(t_end=t_end, comm=MPI.COMM_WORLD)
    serial, _ = _run(t_end=t_end, comm=MPI.COMM_SELF)
    print(f"{MPI.COMM_WORLD.size} ranks: wall time {world.wall_time:.1f} s; serial {serial.wall_time:.1f} s")
    Fw, Fs = np.asarray(world.drag), np.asarray(serial.drag)
    print("drag", Fw[-1], Fs[-1], "max difference", np.abs(Fw - Fs).max())
    assert np.abs(Fw - Fs).max() < 1e-7 * np.abs(Fs[-1, 0])
    for name in world.final:
        a, b = world.final[name], serial.final[name]
        print(name, "S", a["S"], b["S"], "difference", abs(a["S"] - b["S"]))
        assert a["S"] == pytest.approx(b["S"], rel=1e-7, abs=1e-10)
        assert np.abs(a["A"] - b["A"]).max() < 1e-9
    assert world.newton == serial.newton


@pytest.mark.slow
def test_demo_writes_its_outputs(tmp_path):
    """demos/obstacle_channel.py --quick runs and writes the XDMF, the fabric PNG and summary.json."""
    import json
    import os
    import pathlib
    import subprocess
    import sys

    from mpi4py import MPI

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("the demo is started as a serial subprocess")
    demo = pathlib.Path(__file__).resolve().parents[1] / "demos" / "obstacle_channel.py"
    root = str(demo.parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    proc = subprocess.run(
        [sys.executable, str(demo), "--quick", "--quiet", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["quick"]
    assert summary["outlet_S"] > 0.2 and summary["inlet_S"] < 0.01
    assert summary["converged_in_h"]["drag"].startswith("not converged") and "steady_state" in summary
    assert (tmp_path / "fields.xdmf").is_file() and (tmp_path / "fields.h5").is_file()
    import matplotlib.image

    image = matplotlib.image.imread(tmp_path / "fabric.png")
    assert image.ndim == 3 and image.shape[0] > 200 and image.std() > 0.05  # a picture, not a blank

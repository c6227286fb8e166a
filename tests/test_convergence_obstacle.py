"""Mesh convergence of the towed cylinder's drag (scenes/obstacle_channel.py, fabric advected).

The scene's default law (r_g = 0.5, η = ν = -0.26, φ = 1/(1 + η), power-law
μ = 0.4 + 0.5 I^0.4, δ = 0.05) is ill-posed at fixed fabric in parts of the
flow it reaches: at small I where the pressure is high ahead of the cylinder
(the power law's rate sensitivity I μ'/μ vanishes as I -> 0, Barker et al.
2015) and at I > 1 where the pressure falls behind it. With Barker & Gray's
regularised μ(I) (the OpenFOAM-muI values) the same grains are well-posed at
every state the run reaches. The drag ladders of both laws (benchmarks/convergence.py)
are in docs/validation.md: the default law's differences do not contract; the
Barker-Gray law's drag converges. The test ladder here refines the cylinder more
(h on the cylinder 0.15 h instead of the scene's 0.3 h), which brings the coarse
meshes into the range where the differences contract, at about a quarter of the
cost of the 0.3 h ladder's five meshes.
"""

from __future__ import annotations

import math
import pathlib
import runpy
from types import SimpleNamespace

import numpy as np
import pytest

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "convergence.py"


def _bench():
    """benchmarks/convergence.py's namespace (the ladders' runners and the well-posed friction)."""
    return SimpleNamespace(**runpy.run_path(str(_PATH), run_name="convergence_bench"))


def _scene_law(friction=None):
    from granular_fem.scenes.obstacle_channel import ObstacleChannel, channel_laws

    cfg = ObstacleChannel() if friction is None else ObstacleChannel(friction=friction)
    return channel_laws(cfg)[0]


@pytest.mark.parametrize("p, I", [(40.0, 1e-3), (1.0, 3.0)])
def test_default_law_is_ill_posed_at_high_pressure_small_I_and_at_large_I(p, I):
    """Plane shear at the steady fabric: ill-posed ahead of the cylinder (p = 40 P, I = 1e-3) and at I = 3."""
    from granular_fem.fabric.steady import steady_fabric
    from granular_fem.shape import GrainShape
    from granular_fem.wellposed import short_wave_stability

    law = _scene_law()
    gd = I * math.sqrt(p / law.rho_s) / law.d_g
    L = np.array([[0.0, gd], [0.0, 0.0]])
    shape = GrainShape(0.5)
    A = steady_fabric(L, shape.lam, shape.psi)
    s = short_wave_stability(law, L, A, p, n_directions=180)
    assert not s.well_posed, s.reason
    bench = _bench()
    wp = _scene_law(bench.WELL_POSED_FRICTION)
    assert short_wave_stability(wp, L, A, p, n_directions=180).well_posed


@pytest.mark.fem
def test_the_default_law_reaches_ill_posed_states_and_barker_gray_does_not():
    """h = 0.1: the default run has ill-posed shearing cells, the Barker-Gray run none; both drags steady."""
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    bench = _bench()
    default = bench.run_obstacle(0.1, 0.03, dt=0.1, t_end=T_END)
    regular = bench.run_obstacle(0.1, 0.03, dt=0.1, t_end=T_END, friction=bench.WELL_POSED_FRICTION)
    for r in (default, regular):
        print({k: r[k] for k in ("status", "drag_x", "drag_x_previous_step", "cpu_s", "verdict")})
        assert r["status"] == "completed", r["status"]
        # the drag has settled: the last step changed it by less than 1e-4 relatively
        assert abs(r["drag_x"] - r["drag_x_previous_step"]) < 1e-4 * r["drag_x"]
    assert default["verdict"]["ill_posed_fraction"] > 0.0, default["verdict"]
    assert default["verdict"]["ill_posed_I"][1] > 1.0  # behind the cylinder, where p falls
    assert regular["verdict"]["ill_posed_fraction"] == 0.0, regular["verdict"]


T_END = 2.0


#: The well-posed test ladder: h = 0.2, 0.1, 0.05 (refined by 2), h on the cylinder 0.15 h.
LADDER = (0.2, 0.1, 0.05)
CYLINDER_RATIO = 0.15
#: The gmsh meshes are not nested, and the drag carries a mesh noise (σ ≈ 0.01 at h = 0.1, 0.005 at
#: h = 0.05: its spread over meshes of h ± 0.2 %, docs/validation.md). Each rung is the mean over
#: two meshes, h and 1.002 h; refinements by 2 make the differences several times the noise.
MESH_SAMPLES = (1.0, 1.002)
KEYS = ("drag_x_start", "drag_x")


@pytest.fixture(scope="module")
def barker_gray_ladder():
    """The Barker-Gray cylinder to t = 2 on :data:`LADDER` × :data:`MESH_SAMPLES` (serial; ~50 CPU s)."""
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    from mpi4py import MPI

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("serial ladder")
    bench = _bench()
    rungs = []
    for k, h in enumerate(LADDER):
        runs = []
        for j, factor in enumerate(MESH_SAMPLES):
            finest = k == len(LADDER) - 1 and j == 0
            runs.append(
                bench.run_obstacle(
                    factor * h,
                    factor * CYLINDER_RATIO * h,
                    dt=0.1,
                    t_end=T_END,
                    comm=MPI.COMM_SELF,
                    verdict=finest,
                    friction=bench.WELL_POSED_FRICTION,
                )
            )
            print({key: runs[-1][key] for key in ("h", "status", *KEYS, "traction_drag_x", "cpu_s")})
        rung = {key: float(np.mean([r[key] for r in runs])) for key in KEYS}
        rung["spread"] = {key: float(np.ptp([r[key] for r in runs])) for key in KEYS}
        rungs.append((rung, runs))
    return bench, rungs


@pytest.mark.fem
@pytest.mark.parametrize(
    "key",
    [
        # the steady start: the fresh (isotropic) grains' steady flow, t = 0
        "drag_x_start",
        # the fabric advected to t = 2, where the drag is steady
        "drag_x",
    ],
)
def test_barker_gray_drag_converges_under_refinement(barker_gray_ladder, key):
    """The reaction drag converges: differences contract (order >= 1/2), the limit within 3 % of the finest.

    On three rungs refined by 2 (each the mean over two meshes) the observed order
    p = log2(|Q_1 - Q_2|/|Q_2 - Q_3|) is at least 1/2, the Richardson limit
    Q_∞ = Q_3 + (Q_3 - Q_2)/(2^p - 1) is within 3 % of the finest rung (its error
    estimate |Q_∞ - Q_3|), and the finest rung's two meshes differ by less than
    the last refinement changes the drag (the convergence is resolved above the
    mesh noise). A grid-dependent drag (the default law's differences 0.080, 0.124,
    0.043 on h = 0.1 … 0.035) fails; on these meshes the default law's steady start
    does not even converge at h = 0.05. Measured (docs/validation.md): start 4.5944,
    4.4099, 4.3208 (order 1.05, limit 4.237 ± 0.083); t = 2: 3.5820, 3.4465, 3.3840
    (order 1.12, limit 3.331 ± 0.053); finest-rung spreads 0.005, 0.006.
    """
    from granular_fem.scenes.obstacle_channel import STEADY_TOL

    bench, rungs = barker_gray_ladder
    for _, runs in rungs:
        for r in runs:
            assert r["status"] == "completed", r["status"]
            # the drag at t = 2 has settled: the last step changed it by less than the scene's steady
            # tolerance (measured: at most 2.6e-4 relatively, on the coarsest mesh)
            assert abs(r["drag_x"] - r["drag_x_previous_step"]) < STEADY_TOL["drag"] * r["drag_x"]
    assert rungs[-1][1][0]["verdict"]["ill_posed_fraction"] == 0.0, rungs[-1][1][0]["verdict"]
    rows = [rung for rung, _ in rungs]
    o = bench.observed_orders(rows, [key], ratio=2.0)[key]
    limit = bench.richardson(rows, key, 2.0)
    spread = [rung["spread"][key] for rung in rows]
    print(key, "values", o["values"], "differences", o["differences"], "order", o["order"])
    print("mesh spread per rung", spread, "Richardson", limit)
    assert o["order"][0] >= 0.5, o
    assert limit["error_estimate"] <= 0.03 * rows[-1][key], (rows[-1][key], limit)
    assert spread[-1] < o["differences"][-1], (spread, o["differences"])


@pytest.mark.mpi
@pytest.mark.fem
def test_barker_gray_cylinder_on_two_ranks_equals_serial():
    """The well-posed cylinder (h = 0.1, 0.015 on the cylinder) to t = 0.5: 1 and N ranks agree."""
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    from mpi4py import MPI

    bench = _bench()
    kw = dict(dt=0.1, t_end=0.5, verdict=False, friction=bench.WELL_POSED_FRICTION)
    world = bench.run_obstacle(0.1, 0.1 * CYLINDER_RATIO, comm=MPI.COMM_WORLD, **kw)
    serial = bench.run_obstacle(0.1, 0.1 * CYLINDER_RATIO, comm=MPI.COMM_SELF, **kw)
    print(
        f"{MPI.COMM_WORLD.size} ranks:",
        {k: (world[k], serial[k]) for k in ("drag_x_start", "drag_x", "wake_S")},
    )
    assert world["status"] == serial["status"] == "completed"
    for key in ("drag_x_start", "drag_x", "drag_x_previous_step", "traction_drag_x"):
        assert world[key] == pytest.approx(serial[key], rel=1e-7), key
    assert abs(world["drag_y"] - serial["drag_y"]) < 1e-7 * serial["drag_x"]
    assert world["wake_S"] == pytest.approx(serial["wake_S"], rel=1e-7, abs=1e-10)

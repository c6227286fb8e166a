"""Mesh convergence of the towed cylinder's drag (scenes/obstacle_channel.py, fabric advected).

The scene's default law (r_g = 0.5, η = ν = -0.26, φ = 1/(1 + η), power-law
μ = 0.4 + 0.5 I^0.4, δ = 0.05) is ill-posed at fixed fabric in parts of the
flow it reaches: at small I where the pressure is high ahead of the cylinder
(the power law's rate sensitivity I μ'/μ vanishes as I -> 0, Barker et al.
2015) and at I > 1 where the pressure falls behind it. With Barker & Gray's
regularised μ(I) (the OpenFOAM-muI values) the same grains are well-posed at
every state the run reaches. The drag ladders of both laws (h = 0.1 … 0.035,
benchmarks/convergence.py) are in docs/validation.md: the default law's
differences grow with refinement; the Barker-Gray law's do not grow but have
not started to contract on these meshes.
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

"""The shear channel with the 2-D DEM calibration's parameters (``ShearChannel(parameters="calibrated")``).

The set is ``granular_fem.parameters.CALIBRATED_2D`` (φ, η = ν per r_g) with the DEM
disks' μ(I) (``CALIBRATED_2D_FRICTION[0.5]``); with it the linear start of r_g = 0.5 stays
homogeneous and reaches the 1-D reference's steady wall stress (docs/validation.md).
"""

from __future__ import annotations

import pytest

from granular_fem.friction import PowerLawFriction
from granular_fem.parameters import CALIBRATED_2D, CALIBRATED_2D_FRICTION
from granular_fem.scenes.shear_channel import ShearChannel, channel_law


def test_calibrated_law_is_the_stored_set():
    law, shape = channel_law(ShearChannel(r_g=0.5, parameters="calibrated"))
    phi, eta, nu = CALIBRATED_2D[0.5]
    assert (law.phi, law.eta, law.nu) == (phi, eta, nu)
    assert law.friction == PowerLawFriction(*CALIBRATED_2D_FRICTION[0.5])
    assert law.d_g == 0.01 and shape.r_g == 0.5
    spheres, _ = channel_law(ShearChannel(r_g=0.0, parameters="calibrated"))
    assert spheres.is_isotropic and spheres.friction == law.friction
    thesis, _ = channel_law(ShearChannel(r_g=0.5))
    assert thesis.phi != phi and thesis.d_g == 1.0  # the default is unchanged


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"r_g": 0.5, "parameters": "calibrated", "phi": 1.0, "eta": 0.0}, "sets phi and eta"),
        ({"r_g": 0.3, "parameters": "calibrated"}, "no calibrated 2-D parameters for r_g = 0.3"),
        ({"r_g": 0.5, "parameters": "fitted"}, "parameters"),
        ({"r_g": 0.5, "parameters": "calibrated", "d_g": 0.0}, "d_g"),
    ],
)
def test_calibrated_config_refuses_what_it_cannot_be(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ShearChannel(**kwargs)


@pytest.mark.fem
def test_calibrated_linear_start_follows_the_1d_reference():
    pytest.importorskip("dolfinx")
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import reference_1d, run_channel, summarise

    strain = 3.0
    cfg = ShearChannel(r_g=0.5, parameters="calibrated", ny=8)
    run = run_channel(cfg, TimeStepping(dt=0.1, t_end=1.0), strain)
    s = summarise(run)
    assert s["breakdown"] is None, s["breakdown"]
    fe = run.arrays()["wall_T12"][-1] / cfg.P_wall
    ref = reference_1d(cfg, strain)["wall_T12_over_P"]
    assert abs(fe - ref) < 1e-6 * abs(ref), (fe, ref)  # homogeneous: both are the 0-D model (8e-10 measured)

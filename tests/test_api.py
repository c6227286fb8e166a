"""The curated public API: every name resolves, and the mesh-free floor needs no dolfinx."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_every_public_name_resolves():
    import granular_fem

    for name in granular_fem.__all__:
        assert getattr(granular_fem, name) is not None, name


def test_mesh_free_modules_import_no_dolfinx_or_petsc():
    code = (
        "import sys, granular_fem\n"
        "from granular_fem import backend, kinematics, shape, friction, stress, fabric, homogeneous, "
        "calibration, wellposed, validate, channel1d, confinement, parameters\n"
        "from granular_fem.verification import (annular_couette, bagnold, smooth_start, synthetic_dem, "
        "thesis_fd)\n"
        "bad = [m for m in ('dolfinx', 'petsc4py', 'ufl') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_fe_layer_exports_its_public_names():
    pytest.importorskip("dolfinx")
    import granular_fem.fem as fe
    from granular_fem.fem import probes

    for name in fe.__all__:
        assert getattr(fe, name) is not None, name
    wanted = {"SteadyFlow", "TransientFlow", "TimeStepping", "XDMFSeries", "SolverOptions", "fields"}
    wanted |= {"boundary_force", "boundary_torque", "diagnostics", "nodal_values", "sample"}
    assert wanted | set(probes.__all__) <= set(fe.__all__)

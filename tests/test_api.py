"""The curated public API: every name resolves, and the mesh-free floor needs no dolfinx."""

from __future__ import annotations

import subprocess
import sys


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

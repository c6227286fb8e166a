"""granular_fem: dense flow of non-spherical grains with FEniCSx.

Incompressible momentum with an anisotropic μ(I) stress, coupled to the
evolution of the fabric tensor A (Nadler, Guillard & Einav 2018), after the
thesis "Anisotropic Rheology of Non-spherical Grains"; ``MODEL.md`` is the
specification.

The mesh-free physics (kinematics, shape, friction, stress, fabric, the 0-D
model, calibration, well-posedness) imports without dolfinx; the
finite-element layer lives in :mod:`granular_fem.fem` and the scene builders
in :mod:`granular_fem.scenes`.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it (imported on first use, so that
# ``import granular_fem`` stays cheap and needs no dolfinx)
_API = {
    "NUMPY": "backend",
    "UFL": "backend",
    "GrainShape": "shape",
    "strain_rate": "kinematics",
    "spin": "kinematics",
    "regularised_norm": "kinematics",
    "shear_rate": "kinematics",
    "inertial_number": "kinematics",
    "simple_shear_gradient": "kinematics",
    "ConstantFriction": "friction",
    "JopFriction": "friction",
    "PowerLawFriction": "friction",
    "TrulssonFriction": "friction",
    "BarkerGrayFriction": "friction",
    "friction_law": "friction",
    "StressLaw": "stress",
    "deviatoric_stress": "stress",
    "cauchy_stress": "stress",
    "dissipation_density": "stress",
    "stress_over_pressure": "stress",
    "phi_from_thesis": "stress",
    "fabric_rhs": "fabric",
    "advance_fabric": "fabric",
    "steady_fabric": "fabric",
    "check_fabric": "fabric",
    "FABRIC_METHODS": "fabric",
    "FabricModel": "fabric",
    "NadlerFabric": "fabric",
    "RateFactorFabric": "fabric",
    "fabric_model": "fabric",
    "HomogeneousConfig": "homogeneous",
    "SimpleShear": "homogeneous",
    "ShearReversal": "homogeneous",
    "PlanarExtension": "homogeneous",
    "RigidRotation": "homogeneous",
    "CustomFlow": "homogeneous",
    "run_homogeneous": "homogeneous",
    "load_dem_csv": "calibration",
    "fit_parameters": "calibration",
    "fit_by_shape": "calibration",
    "is_well_posed": "wellposed",
    "well_posed_window": "wellposed",
    "shear_rate_sensitivity": "wellposed",
    "short_wave_stability": "wellposed",
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    try:
        module = _API[name]
    except KeyError:
        raise AttributeError(f"module 'granular_fem' has no attribute {name!r}") from None
    return getattr(importlib.import_module(f".{module}", __name__), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

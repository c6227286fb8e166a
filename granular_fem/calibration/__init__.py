"""Steady calibration of the stress law: fit φ, η (optionally ν) to DEM stresses (thesis 2.3, 3.2).

Each DEM state is a steady simple shear of grains of shape r_g, its stresses
normalised by |T22|. The law's stress at the state (its fabric measured or the
steady one, μ at the state's inertial number) is normalised the same way, so
that model and data are compared at the same confining stress, and φ, η (ν)
minimise the thesis's cost (2.34) over the states, weighted by the data's
standard errors where they are given.

Modules, in the order the data flow:

- :mod:`~granular_fem.calibration.dem`: the DEM states (:class:`DemState`),
  their CSV schema and :func:`load_dem_csv`;
- :mod:`~granular_fem.calibration.model`: the law's stress at a state,
  normalised like the data (:func:`model_stress`);
- :mod:`~granular_fem.calibration.law_fit`: the fit of φ, η (ν) by the cost
  (2.34) (:func:`fit_parameters`, :func:`fit_by_shape`, :class:`FitResult`);
- :mod:`~granular_fem.calibration.mu_of_I`: μ(I) = μ_s + μ_1 I^α
  (:func:`fit_mu_of_I`);
- :mod:`~granular_fem.calibration.fabric_fit`: λ, ψ of the fabric equation
  fitted to measured steady fabrics (:func:`fit_fabric_parameters`);
- :mod:`~granular_fem.calibration.relaxation`: the strain scale of a
  transient (:func:`fit_relaxation`);
- :mod:`~granular_fem.calibration.transient_fit`: λ, ψ and a rate factor k of
  the fabric equation fitted to steady fabrics and transients together
  (:func:`fit_transient_parameters`).
"""

from __future__ import annotations

from .dem import (
    DATA_DIR,
    DEM_CSV_COLUMNS,
    DEM_SE_COLUMNS,
    FABRIC_COLUMNS,
    FABRIC_INDEX,
    TRULSSON_2018,
    DemState,
    load_dem_csv,
    stresses_from_ratios,
)
from .fabric_fit import FabricFit, fit_fabric_parameters
from .law_fit import FitResult, fit_by_shape, fit_parameters
from .model import Normalisation, model_stress
from .mu_of_I import MuIFit, fit_mu_of_I, reference_friction
from .relaxation import RelaxationFit, fit_relaxation
from .transient_fit import FabricTransient, TransientFit, fit_transient_parameters, load_dem_transients

__all__ = [
    "DemState",
    "FitResult",
    "DATA_DIR",
    "TRULSSON_2018",
    "DEM_CSV_COLUMNS",
    "DEM_SE_COLUMNS",
    "FABRIC_COLUMNS",
    "FABRIC_INDEX",
    "Normalisation",
    "load_dem_csv",
    "stresses_from_ratios",
    "model_stress",
    "fit_parameters",
    "fit_by_shape",
    "MuIFit",
    "fit_mu_of_I",
    "reference_friction",
    "FabricFit",
    "fit_fabric_parameters",
    "RelaxationFit",
    "fit_relaxation",
    "FabricTransient",
    "TransientFit",
    "fit_transient_parameters",
    "load_dem_transients",
]

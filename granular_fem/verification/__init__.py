"""Verification references: exact, semi-analytic and independent solutions that tests and benchmarks share.

Each module holds one reference and, where it has one, the finite-element
problem that must reproduce it:

* :mod:`~granular_fem.verification.bagnold`: Bagnold flow down an incline (analytic profile);
* :mod:`~granular_fem.verification.annular_couette`: annular Couette flow (semi-analytic, shooting);
* :mod:`~granular_fem.verification.smooth_start`: a smooth, well-posed transient of the
  shear channel (the temporal-order reference);
* :mod:`~granular_fem.verification.thesis_fd`: the thesis's explicit finite-difference
  scheme for the channel (section 3.3.1.6);
* :mod:`~granular_fem.verification.synthetic_dem`: the SYNTHETIC 3-D DEM data set of the
  calibration scene, from stated parameters.

The references themselves import no dolfinx; the functions that build a
finite-element problem import it when called. Nothing is imported here, so
``import granular_fem.verification.thesis_fd`` costs only NumPy.
"""

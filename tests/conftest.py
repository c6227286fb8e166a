"""Shared fixtures: MPI-safe temporary directories."""

from __future__ import annotations

import pathlib
import tempfile

import pytest


@pytest.fixture
def mpi_tmp_path():
    """A temporary directory made on rank 0 and shared by every rank."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    path = tempfile.mkdtemp(prefix="granular_fem_") if comm.rank == 0 else None
    path = comm.bcast(path, root=0)
    yield pathlib.Path(path)
    comm.barrier()
    if comm.rank == 0:
        import shutil

        shutil.rmtree(path, ignore_errors=True)

"""XDMFSeries: constant cost per write, kill-safe, append after a restart, read back by meshio and pyvista.

The fields are closed-form expressions of x and of a Constant c changed
between writes, so the values in the file are checked against the exact
Functions: P1 node values against f(node), DG0 cell values against f at the
cell's centroid.
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
h5py = pytest.importorskip("h5py")

ROOT = pathlib.Path(__file__).resolve().parents[1]


def series(path, n=4, append_from=None):
    """A series of three closed-form fields of x and of a Constant c (returned to set before a write)."""
    import ufl
    from dolfinx import fem, mesh
    from mpi4py import MPI

    from granular_fem.fem.output import XDMFSeries

    m = mesh.create_unit_square(MPI.COMM_WORLD, n, n)
    x = ufl.SpatialCoordinate(m)
    c = fem.Constant(m, 0.0)
    fields = {
        "velocity [m s^-1]": ufl.as_vector([x[0] + c, x[0] * x[1]]),
        "pressure [Pa]": x[1] ** 2 + c,
        "stress T [Pa]": ufl.as_matrix([[x[0] + c, x[1]], [2 * x[1], x[0] * c]]),
    }
    return XDMFSeries(path, m, fields, append_from=append_from), c


def _write(out, c, times):
    for t in times:
        c.value = 10 * t
        out.write(t)


def _check_against_exact(path, times):
    """Every step of the file read by meshio equals the exact fields at c = 10 t."""
    meshio = pytest.importorskip("meshio")
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        points, cells = reader.read_points_cells()
        assert reader.num_steps == len(times)
        centroid = points[cells[0].data].mean(axis=1)
        for k, t_expected in enumerate(times):
            t, point_data, cell_data = reader.read_data(k)
            assert t == t_expected
            c = 10 * t
            x, y = points[:, 0], points[:, 1]
            v = point_data["velocity [m s^-1]"]
            assert v.dtype == np.float64 and v.shape == (len(points), 3)
            np.testing.assert_allclose(v[:, 0], x + c, atol=1e-13)
            np.testing.assert_allclose(v[:, 1], x * y, atol=1e-13)
            assert np.all(v[:, 2] == 0)
            np.testing.assert_allclose(point_data["pressure [Pa]"][:, 0], y**2 + c, atol=1e-13)
            T = cell_data["stress T [Pa]"][0].reshape(-1, 3, 3)
            xc, yc = centroid[:, 0], centroid[:, 1]
            np.testing.assert_allclose(T[:, 0, 0], xc + c, atol=1e-13)
            np.testing.assert_allclose(T[:, 0, 1], yc, atol=1e-13)
            np.testing.assert_allclose(T[:, 1, 0], 2 * yc, atol=1e-13)
            np.testing.assert_allclose(T[:, 1, 1], xc * c, atol=1e-12)
            assert np.all(T[:, 2, :] == 0) and np.all(T[:, :, 2] == 0)


@pytest.mark.mpi
def test_meshio_reads_every_step_equal_to_the_functions(mpi_tmp_path):
    from mpi4py import MPI

    path = mpi_tmp_path / "series.xdmf"
    out, c = series(path)
    _write(out, c, [0.0, 0.1, 0.25])
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:
        _check_against_exact(path, [0.0, 0.1, 0.25])
        text = path.read_text()
        assert 'Format="HDF"' in text and text.count("<DataItem") == text.count('Precision="8"')
        with h5py.File(path.with_suffix(".h5"), "r") as h5:  # dolfinx's layout, for h5py users
            assert sorted(h5["Function"]["pressure [Pa]"].keys(), key=float) == [
                "0",
                "0.10000000000000001",
                "0.25",
            ]
            assert h5["Mesh/mesh/geometry"].shape[0] == h5["Function/pressure [Pa]/0.25"].shape[0]


@pytest.mark.slow
def test_the_cost_of_a_write_does_not_grow_with_the_steps_written(tmp_path):
    # dolfinx's XDMFFile in append mode parses and rewrites its whole XML at every write
    # (measured on main: 24 ms per write at step 10, 28 at 200, 156 at 600). Here the heavy data
    # of a step are written once, to a file of their own; the only part rewritten is the XML
    # index, whose size per step is fixed (asserted in bytes, not in seconds: a timed assertion
    # fails on a loaded machine; benchmarks measure time)
    out, c = series(tmp_path / "long.xdmf")
    index_size = []
    for k in range(600):
        c.value = k
        out.write(0.01 * k)
        index_size.append((tmp_path / "long.xdmf").stat().st_size)
        if k == 20:
            first = (tmp_path / "long_data" / "step000000.h5").stat()
    per_step = np.diff(index_size)
    assert per_step.max() - per_step.min() < 64, per_step  # a fixed number of index bytes per step
    assert per_step.mean() < 2048  # about 0.4 kB per field per step (3 fields)
    # the data of a step, once written, are never touched again
    assert (tmp_path / "long_data" / "step000000.h5").stat().st_mtime_ns == first.st_mtime_ns
    data = sorted((tmp_path / "long_data").glob("step*.h5"))
    sizes = {p.stat().st_size for p in data}
    assert len(data) == 600 and max(sizes) - min(sizes) < 1024  # each step's file the same size


_KILLED_WRITER = f"""
import sys
from mpi4py import MPI  # first: the dolfinx wheel loads libmpi through mpi4py
sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r})
from test_xdmf_series import series
out, c = series(sys.argv[1], n=24)
k = 0
while True:
    c.value = 10 * 0.01 * k
    out.write(0.01 * k)
    print("written", out.steps_written, flush=True)
    k += 1
"""


@pytest.mark.parametrize("delay", [0.0, 0.013, 0.031])
def test_a_kill_during_a_write_leaves_a_readable_series(tmp_path, delay):
    # the child does nothing but write, so the kill lands inside a write
    script = tmp_path / "writer.py"
    script.write_text(_KILLED_WRITER)
    path = tmp_path / "killed.xdmf"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path)], stdout=subprocess.PIPE, text=True, env=env, cwd=tmp_path
    )
    written = 0
    try:
        for line in proc.stdout:
            written = int(line.split()[1])
            if written >= 6:
                break
        time.sleep(delay)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    meshio = pytest.importorskip("meshio")
    with meshio.xdmf.TimeSeriesReader(path) as reader:
        steps = reader.num_steps
    assert steps >= written
    _check_against_exact(path, [0.01 * k for k in range(steps)])


@pytest.mark.mpi
def test_a_restarted_run_appends_and_drops_the_later_steps(mpi_tmp_path):
    from mpi4py import MPI

    comm = MPI.COMM_WORLD

    def check(path, times, n_files):
        comm.barrier()
        if comm.rank == 0:
            _check_against_exact(path, times)
            assert len(list(path.with_name(path.stem + "_data").glob("step*.h5"))) == n_files
            with h5py.File(path.with_suffix(".h5"), "r") as h5:
                assert len(h5["Function"]["pressure [Pa]"]) == n_files

    path = mpi_tmp_path / "restart.xdmf"
    out, c = series(path)
    _write(out, c, [0.0, 0.1, 0.2, 0.3, 0.4])
    # the run is restarted from a checkpoint at t = 0.2: 0.3 and 0.4 are dropped, then written again
    out, c = series(path, append_from=0.2)
    _write(out, c, [0.3, 0.4, 0.5])
    check(path, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], 6)
    # dropping without writing again leaves no file behind
    series(path, append_from=0.1)
    check(path, [0.0, 0.1], 2)
    # no series there: a new one; another mesh: refused on every rank
    out, c = series(mpi_tmp_path / "fresh.xdmf", append_from=1.0)
    _write(out, c, [1.5])
    check(mpi_tmp_path / "fresh.xdmf", [1.5], 1)
    with pytest.raises(ValueError, match="mesh"):
        series(path, n=5, append_from=0.1)


def test_pyvista_reads_the_fields_as_float64(tmp_path):
    path = tmp_path / "pv.xdmf"
    out, c = series(path)
    _write(out, c, [0.0, 0.5])
    probe = textwrap.dedent(
        f"""
        import pyvista as pv
        reader = pv.XdmfReader(r"{path}")
        print("times", reader.time_values)
        reader.set_active_time_value(reader.time_values[-1])
        blocks = reader.read()
        grid = blocks[blocks.keys().index("fields")] if hasattr(blocks, "keys") else blocks
        for name in grid.point_data.keys():
            values = grid.point_data[name].reshape(grid.n_points, -1)
            print("node", name, values.dtype, float(values[:, 0].max()))
        for name in grid.cell_data.keys():
            print("cell", name, grid.cell_data[name].dtype)
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=False
    )
    if "No module named 'pyvista'" in proc.stderr or "No module named 'vtk" in proc.stderr:
        pytest.skip("pyvista is not installed")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "times [0.0, 0.5]"
    assert "node velocity [m s^-1] float64 6.0" in lines  # max of x + c at c = 5
    assert "node pressure [Pa] float64 6.0" in lines
    assert "cell stress T [Pa] float64" in lines

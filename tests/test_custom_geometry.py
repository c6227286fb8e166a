"""demos/custom_geometry.py, the template for a new geometry: it runs, and its outputs are readable and right.

The demo (quick mode) runs once serially in a child process; its XDMF files
are read back with h5py (field names with units, finite values, one step per
written time), its inertial-number field is checked against the law through
the other written fields, and a run on 2 ranks (its own ``mpirun``) gives
the serial diagnostics.

The check of I uses only the file: for the isotropic law (c = sqrt(2), φ = 1)
τ = sqrt(2) p μ(I) D/|D|_δ and the dissipation density is
T:D = sqrt(2) p μ(I) |D|²/|D|_δ, so |τ|²/(T:D) = sqrt(2) p μ/|D|_δ, and with
|D|_δ = I sqrt(p/ρ_s)/(sqrt(2) d_g) from the definition of I:

    μ(I) = |τ|² I sqrt(p/ρ_s) / (2 d_g p T:D).

The friction law μ(I) of the demo must come out of the written I, τ, T:D and
p in every flowing cell; an I with another factor of sqrt(2), without δ, or
with another pressure would not satisfy it.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")
h5py = pytest.importorskip("h5py")

DEMO = pathlib.Path(__file__).resolve().parents[1] / "demos" / "custom_geometry.py"
STEADY_FIELDS = ("velocity", "pressure", "stress", "dissipation", "inertial_number")
TRANSIENT_FIELDS = STEADY_FIELDS + ("fabric", "fabric_eigenvalues", "fabric_direction")


def run_demo(out: pathlib.Path, ranks: int = 1, extra: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(DEMO), "--quick", "--out", str(out), *extra]
    root = str(DEMO.parents[1])  # the package from this checkout, installed or not
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    if ranks > 1:
        beside = pathlib.Path(sys.executable).parent / "mpiexec"  # the wheel lane's own MPICH launcher
        mpiexec = os.environ.get("GRANULAR_FEM_MPIEXEC") or (str(beside) if beside.is_file() else None)
        mpiexec = mpiexec or shutil.which("mpirun")
        if not mpiexec:
            pytest.skip("no MPI launcher")
        cmd = [mpiexec, "-n", str(ranks), sys.executable, "-m", "mpi4py", *cmd[1:]]
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("custom_geometry")
    proc = run_demo(out)
    return out, proc


def fields_of(h5_path) -> dict:
    """Field name -> list of arrays, one per written time (in time order)."""
    with h5py.File(h5_path, "r") as h5:
        return {
            name: [group[k][()] for k in sorted(group.keys(), key=float)]
            for name, group in h5["Function"].items()
        }


def test_the_demo_writes_its_outputs(serial):
    from granular_fem.fem import quicklook

    out, proc = serial
    summary = json.loads((out / "summary.json").read_text())
    for name in ("steady.xdmf", "steady.h5", "transient.xdmf", "transient.h5", "transient_history.png"):
        assert (out / name).is_file(), name
    assert set(summary) >= {"mesh", "steady_spheres", "transient_rods", "history", "fields", "outputs"}
    assert summary["mesh"]["boundaries"] == ["inner", "outer"]
    steady = summary["steady_spheres"]
    assert steady["fabric_mean"] is None and steady["boundaries"]["inner"]["torque"] > 0
    rods = summary["transient_rods"]
    assert rods["steps"] == 2 and rods["t"] == pytest.approx(0.2)
    assert np.array(rods["fabric_mean"]).shape == (2, 2)
    # the inner wall is driven forward: it turns in the direction of the imposed torque
    assert all(w > 0 for w in summary["history"]["inner wall ω [rad/s]"])
    # two steps are no steady state, and the rods' numbers are flagged as not converged in h
    assert rods["steady_state"]["reached"] is False and rods["events"] == []
    assert rods["grid_dependent_from_t"] is None
    assert summary["converged_in_h"]["transient_rods"].startswith("not converged")
    assert summary["converged_in_h"]["steady_spheres"].startswith("omega 0.131 within 0.3 %")
    # the well-posed rods' exact steady state (annulus1d), with its error estimate
    rods_1d = summary["steady_rods_1d"]
    assert rods_1d["converged"].startswith("yes") and rods_1d["inner_wall_angular_velocity_error"] < 1e-4
    assert rods_1d["inner_wall_angular_velocity"] > 0 and rods_1d["fabric_polar"]["A_rtheta"] < 0
    if quicklook.available() is None:
        import matplotlib.image

        assert summary["quicklook"] == "rendered"
        for name in ("steady_inertial_number.png", "transient_speed.png", "transient_fabric.png"):
            img = matplotlib.image.imread(str(out / name))[..., :3]
            assert img.std() > 0.05, name
    else:
        assert summary["quicklook"] == quicklook.available()
    assert "quick-looks skipped" in proc.stdout or summary["quicklook"] == "rendered"


def test_the_xdmf_files_hold_the_named_fields(serial):
    from granular_fem.fem.output import FIELD_NAMES

    out, _ = serial
    for name, keys, steps in (("steady", STEADY_FIELDS, 1), ("transient", TRANSIENT_FIELDS, 3)):
        data = fields_of(out / f"{name}.h5")
        assert set(data) == {FIELD_NAMES[k] for k in keys}, (name, sorted(data))
        for field, values in data.items():
            assert len(values) == steps, (name, field)
            assert all(np.all(np.isfinite(v)) for v in values), (name, field)
        xdmf = (out / f"{name}.xdmf").read_text()
        assert all(FIELD_NAMES[k] in xdmf for k in keys)
    # fabric of the transient: unit trace and eigenvalues in [0, 1] at every written time
    data = fields_of(out / "transient.h5")
    for A in data[FIELD_NAMES["fabric"]]:
        A = A.reshape(-1, 3, 3)
        assert np.allclose(A[:, 0, 0] + A[:, 1, 1], 1.0, atol=1e-10)
    for lam in data[FIELD_NAMES["fabric_eigenvalues"]]:
        assert lam.min() >= -1e-12 and lam.max() <= 1 + 1e-12


def test_the_inertial_number_field_is_the_laws(serial):
    """μ(I) from the written I, stress, dissipation and pressure is the demo's friction law."""
    from granular_fem.fem.output import FIELD_NAMES
    from granular_fem.friction import PowerLawFriction

    out, _ = serial
    data = fields_of(out / "steady.h5")
    I = data[FIELD_NAMES["inertial_number"]][-1].ravel()
    T = data[FIELD_NAMES["stress"]][-1].reshape(-1, 3, 3)
    Dd = data[FIELD_NAMES["dissipation"]][-1].ravel()
    with h5py.File(out / "steady.h5", "r") as h5:
        cells = h5["Mesh"]["mesh"]["topology"][()]  # 6-node triangles, the 3 vertices first
    assert len(I) == len(T) == len(Dd) == len(cells)  # one value per cell
    assert np.all(T[:, 2, :] == 0) and np.all(T[:, :, 2] == 0)  # a 2-D tensor as 3 x 3
    # the P1 pressure at a cell's midpoint is the mean of its vertex values (written at the nodes)
    p = data[FIELD_NAMES["pressure"]][-1].ravel()[cells[:, :3]].mean(axis=1)
    tau = T[:, :2, :2] + p[:, None, None] * np.eye(2)
    d_g, rho_s = 0.04, 1.0  # the demo's grains
    flowing = I > 0.2 * I.max()
    assert flowing.sum() > 20
    tau2 = np.einsum("nij,nij->n", tau, tau)
    mu_file = tau2 * I * np.sqrt(p / rho_s) / (2 * d_g * p * Dd)
    mu_law = PowerLawFriction(0.4, 0.5, 0.4).mu(I)
    assert np.allclose(mu_file[flowing], mu_law[flowing], rtol=1e-9), np.abs(mu_file / mu_law - 1)[
        flowing
    ].max()
    # an I without the sqrt(2) of γ̇ = sqrt(2)|D|_δ fails the same check
    J = I / math.sqrt(2)
    mu_wrong = tau2 * J * np.sqrt(p / rho_s) / (2 * d_g * p * Dd)
    assert not np.allclose(mu_wrong[flowing], PowerLawFriction(0.4, 0.5, 0.4).mu(J)[flowing], rtol=1e-2)


def test_two_ranks_give_the_serial_diagnostics(serial, tmp_path):
    out, _ = serial
    run_demo(tmp_path, ranks=2)
    one = json.loads((out / "summary.json").read_text())
    two = json.loads((tmp_path / "summary.json").read_text())
    assert two["mesh"]["ranks"] == 2 and two["mesh"]["cells"] == one["mesh"]["cells"]
    for part in ("steady_spheres", "transient_rods"):
        for key in ("max_speed", "pressure_mean", "inertial_number_max", "dissipation_total"):
            assert two[part][key] == pytest.approx(one[part][key], rel=1e-7, abs=1e-12), (part, key)
        assert two[part]["boundaries"]["inner"]["torque"] == pytest.approx(
            one[part]["boundaries"]["inner"]["torque"], rel=1e-7
        )
    assert np.allclose(
        two["history"]["inner wall ω [rad/s]"], one["history"]["inner wall ω [rad/s]"], rtol=1e-7
    )


def test_the_demo_reads_a_users_mesh_file(serial, tmp_path):
    """--mesh FILE: the annulus written by meshes/annulus.py and read by load_gmsh gives the same run."""
    out, _ = serial
    msh = tmp_path / "my_annulus.msh"
    script = DEMO.parents[1] / "meshes" / "annulus.py"
    make = subprocess.run(
        [sys.executable, str(script), "--h", "0.2", "--R_o", "1.5", "-o", str(msh)],
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, PYTHONPATH=str(DEMO.parents[1])),
    )
    assert make.returncode == 0 and msh.is_file(), make.stderr[-2000:]
    run_demo(tmp_path / "run", extra=("--mesh", str(msh), "--no-png"))
    one = json.loads((out / "summary.json").read_text())
    mine = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert mine["mesh"]["cells"] == one["mesh"]["cells"] and mine["mesh"]["boundaries"] == ["inner", "outer"]
    assert mine["quicklook"] == "--no-png"
    for key in ("max_speed", "inertial_number_max", "dissipation_total"):
        assert mine["steady_spheres"][key] == pytest.approx(one["steady_spheres"][key], rel=1e-8), key


def test_the_iterative_solver_reaches_both_problems_and_agrees(serial, tmp_path):
    """--linear-solver iterative --petsc-option ...: every linear solve is a Krylov solve, same answer."""
    import re

    out, _ = serial
    flags = ("--linear-solver", "iterative", "--petsc-option", "ksp_rtol=1e-10")
    proc = run_demo(tmp_path, extra=(*flags, "--petsc-option", "ksp_converged_reason", "--no-png"))
    solves = re.findall(r"Linear (\S+) solve converged due to (\w+) iterations (\d+)", proc.stdout)
    prefixes = {prefix for prefix, _, _ in solves}
    assert len(prefixes) == 2, prefixes  # the steady and the transient problem, each its own prefix
    assert all(reason in ("CONVERGED_RTOL", "CONVERGED_ATOL") and int(n) > 1 for _, reason, n in solves)
    one = json.loads((out / "summary.json").read_text())
    it = json.loads((tmp_path / "summary.json").read_text())
    for part in ("steady_spheres", "transient_rods"):
        for key in ("max_speed", "pressure_mean", "inertial_number_max", "dissipation_total"):
            assert it[part][key] == pytest.approx(one[part][key], rel=1e-8), (part, key)
    assert np.allclose(
        it["history"]["inner wall ω [rad/s]"], one["history"]["inner wall ω [rad/s]"], rtol=1e-8
    )

"""A first run is quiet: no form-compiler log lines, Python warnings shown as warnings.

Each case runs in a fresh interpreter with an empty form-compiler cache
(``XDG_CACHE_HOME`` in a temporary folder), so the JIT really compiles.
"""

import os
import pathlib
import subprocess
import sys
import textwrap

import pytest

pytestmark = [pytest.mark.fem, pytest.mark.slow]

ROOT = pathlib.Path(__file__).resolve().parents[1]

COMPILE = """
import warnings
from mpi4py import MPI
import ufl
from dolfinx import mesh
from granular_fem import _compat as C

m = mesh.create_unit_square(MPI.COMM_WORLD, 2, 2)
V = C.functionspace(m, C.element("Lagrange", m, 1))
u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
C.form(u * v * ufl.dx)
warnings.warn("probe warning", UserWarning)
"""


def _process(argv: list[str], tmp_path: pathlib.Path, **env: str) -> subprocess.CompletedProcess:
    """Run ``argv`` in ``tmp_path`` with this tree first on the path, one thread, and ``env`` added."""
    return subprocess.run(
        argv,
        cwd=tmp_path,
        env=dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", **env),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _run(script: str, tmp_path: pathlib.Path) -> str:
    proc = _process(
        [sys.executable, "-c", textwrap.dedent(script)], tmp_path, XDG_CACHE_HOME=str(tmp_path / "cache")
    )
    assert proc.returncode == 0, proc.stderr
    assert list((tmp_path / "cache").glob("**/*.so")), "the forms were not compiled afresh"
    return proc.stdout + proc.stderr


def test_first_compile_prints_no_log_lines_and_warnings_stay_warnings(tmp_path):
    out = _run(COMPILE, tmp_path)
    assert "INFO" not in out, out
    assert "py.warnings" not in out, out
    assert "UserWarning: probe warning" in out, out


def test_user_logging_still_shown_while_the_build_log_is_dropped(tmp_path):
    # a research script that configures logging at INFO itself: its own lines stay, the compiler's go
    script = (
        "import logging\n"
        "logging.basicConfig(level=logging.INFO)\n"
        + COMPILE
        + "logging.info('user root line')\nlogging.getLogger('mine').info('user named line')\n"
    )
    out = _run(script, tmp_path)
    assert "INFO:root:user root line" in out, out
    assert "INFO:mine:user named line" in out, out
    info_lines = [line for line in out.splitlines() if line.startswith("INFO")]
    assert len(info_lines) == 2, out


def test_rate_independence_warning_is_shown_once_per_process(tmp_path):
    # two reference channels (constant μ) in one process, with a catch_warnings block between them
    # (which resets Python's per-module "default" registry): the notice is printed once
    script = """
import warnings
from granular_fem.fem.transient import TimeStepping
from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

cfg = ShearChannel(r_g=0.5, ny=2, nx=1)
build_shear_channel(cfg, TimeStepping(dt=0.1, t_end=0.1))
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
build_shear_channel(cfg, TimeStepping(dt=0.1, t_end=0.1))
"""
    out = _run(script, tmp_path)
    assert out.count("is rate-independent") == 1, out
    assert "Jop, power law, Barker-Gray" in out  # says what to change


def test_importing_and_plotting_change_no_process_state(tmp_path):
    # under 2 ranks (where the old import installed an excepthook); plots draw outside pyplot
    import shutil

    mpiexec = os.environ.get("GRANULAR_FEM_MPIEXEC") or shutil.which("mpirun")
    if not mpiexec:
        pytest.skip("no MPI launcher")
    script = tmp_path / "imports.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import sys
            import numpy as np
            import granular_fem.fem
            import granular_fem.scenes.calibration_box, granular_fem.scenes.obstacle_channel
            from granular_fem import plots
            assert sys.excepthook is sys.__excepthook__, "sys.excepthook replaced at import"
            plots.history_chart(np.arange(3.0), {{"y": np.arange(3.0)}}, r"{tmp_path}/chart.png")
            assert "matplotlib.pyplot" not in sys.modules, "pyplot (a backend) selected by a chart"
            print("unchanged")
            """
        )
    )
    proc = _process(
        [mpiexec, "-n", "2", sys.executable, str(script)],  # the launchers pass the environment on
        tmp_path,
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
        OMPI_MCA_rmaps_base_oversubscribe="1",
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("unchanged") == 2

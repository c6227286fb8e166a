"""Checkpoint and restart of the transient solver reproduce the uninterrupted run."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.fem, pytest.mark.mpi]

pytest.importorskip("dolfinx")


def _flow():
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=8, nx=1, start="rest")
    return build_shear_channel(cfg, TimeStepping(dt=0.05, t_end=0.6))


def test_restart_equals_uninterrupted_run(mpi_tmp_path):
    full = _flow()
    full.run()
    first = _flow()
    first.run(0.3)
    first.save_checkpoint(mpi_tmp_path / "ck")
    second = _flow()
    second.load_checkpoint(mpi_tmp_path / "ck")
    assert second.t == pytest.approx(0.3)
    second.run()
    assert second.step_count == full.step_count
    # to round-off (the interrupted run's clock, 6 x 0.05, lands on 0.3 within 1 ulp)
    assert np.abs(second.w.x.array - full.w.x.array).max() < 1e-12
    assert np.abs(second.fabric.A.x.array - full.fabric.A.x.array).max() < 1e-12


def test_progress_line_prints_the_step(capsys):
    from granular_fem.fem.output import ProgressLine

    flow = _flow()
    flow.run(0.1, progress=ProgressLine(0.1, strain_rate=1.0, verbose=True))
    out = capsys.readouterr().out
    if flow.domain.comm.rank == 0:
        assert "step     2" in out and "newton" in out and "min T:D" in out and "left" in out


def test_missing_checkpoint_is_a_clear_error(mpi_tmp_path):
    flow = _flow()
    with pytest.raises(FileNotFoundError, match="no complete checkpoint"):
        flow.load_checkpoint(mpi_tmp_path / "nothing")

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


# -- a damaged, mixed or foreign checkpoint is refused on every rank before any value is loaded --------


def _small_flow(length: float = 0.25):
    from granular_fem.fem.transient import TimeStepping
    from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel

    cfg = ShearChannel(r_g=0.5, ny=4, nx=1, start="rest", length=length)
    return build_shear_channel(cfg, TimeStepping(dt=0.05, t_end=0.1))


def _piece_of_last_rank(path):
    """The file that holds the last rank's data (any file format: rank<r>.npz or <token>.rank<r>.npz)."""
    from mpi4py import MPI

    r = MPI.COMM_WORLD.size - 1
    (piece,) = sorted(path.glob(f"*rank{r}.npz"))
    return piece


def _state(flow):
    arrays = [flow.w.x.array, flow.w_n.x.array, flow.w_nm1.x.array, flow.fabric.A.x.array]
    return [a.copy() for a in arrays], flow.t, flow.step_count


def _unchanged(flow, before) -> bool:
    arrays, t, steps = _state(flow)
    return (
        t == before[1]
        and steps == before[2]
        and all(np.array_equal(a, b) for a, b in zip(arrays, before[0], strict=True))
    )


def test_pieces_from_different_steps_are_refused(mpi_tmp_path):
    """A kill between the ranks' writes used to leave rank files of two steps, loaded as one state."""
    from mpi4py import MPI

    flow = _small_flow()
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "step1")
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "step2")
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:  # the last rank's piece of step 2 replaced by its piece of step 1
        _piece_of_last_rank(mpi_tmp_path / "step2").write_bytes(
            _piece_of_last_rank(mpi_tmp_path / "step1").read_bytes()
        )
    MPI.COMM_WORLD.barrier()
    fresh = _small_flow()
    before = _state(fresh)
    with pytest.raises(RuntimeError, match="from step 1 .*not 2.*different saves"):
        fresh.load_checkpoint(mpi_tmp_path / "step2")
    assert _unchanged(fresh, before)


def test_a_truncated_piece_is_refused(mpi_tmp_path):
    """A truncated piece used to raise a raw BadZipFile."""
    from mpi4py import MPI

    flow = _small_flow()
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:
        piece = _piece_of_last_rank(mpi_tmp_path / "ck")
        piece.write_bytes(piece.read_bytes()[: piece.stat().st_size // 2])
    MPI.COMM_WORLD.barrier()
    fresh = _small_flow()
    before = _state(fresh)
    with pytest.raises(RuntimeError, match="truncated or damaged"):
        fresh.load_checkpoint(mpi_tmp_path / "ck")
    assert _unchanged(fresh, before)


def test_a_missing_piece_is_refused(mpi_tmp_path):
    from mpi4py import MPI

    flow = _small_flow()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:
        _piece_of_last_rank(mpi_tmp_path / "ck").unlink()
    MPI.COMM_WORLD.barrier()
    with pytest.raises(RuntimeError, match="is missing its piece of rank"):
        _small_flow().load_checkpoint(mpi_tmp_path / "ck")


def test_pieces_without_their_manifest_are_no_checkpoint(mpi_tmp_path):
    """A writer killed before its first manifest leaves pieces that must not be read."""
    from mpi4py import MPI

    flow = _small_flow()
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:
        (mpi_tmp_path / "ck" / "manifest.json").unlink(missing_ok=True)
    MPI.COMM_WORLD.barrier()
    with pytest.raises(FileNotFoundError, match="no complete checkpoint.*writer was interrupted"):
        _small_flow().load_checkpoint(mpi_tmp_path / "ck")


def test_a_foreign_mesh_is_refused(mpi_tmp_path):
    """Same cell and dof counts, other coordinates: used to load silently."""
    flow = _small_flow(length=0.25)
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    other = _small_flow(length=0.3)
    before = _state(other)
    with pytest.raises(RuntimeError, match="written for another mesh"):
        other.load_checkpoint(mpi_tmp_path / "ck")
    assert _unchanged(other, before)


def test_a_new_save_replaces_the_last_and_removes_its_files(mpi_tmp_path):
    from mpi4py import MPI

    flow = _small_flow()
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    names = sorted(p.name for p in (mpi_tmp_path / "ck").iterdir())
    assert len(names) == MPI.COMM_WORLD.size + 1 and "manifest.json" in names
    fresh = _small_flow()
    fresh.load_checkpoint(mpi_tmp_path / "ck")
    assert fresh.step_count == 2 and fresh.t == flow.t
    assert np.array_equal(fresh.w.x.array, flow.w.x.array)
    assert np.array_equal(fresh.fabric.A.x.array, flow.fabric.A.x.array)


def test_another_dof_order_within_cells_is_refused(mpi_tmp_path):
    """Rows whose dof order is not the reader's give a shared dof two values: refused, not loaded."""
    import hashlib
    import io
    import json

    from mpi4py import MPI

    flow = _small_flow()
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "ck")
    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:  # swap the first and last dof of every cell's w row, checksums kept right
        ck = mpi_tmp_path / "ck"
        manifest = json.loads((ck / "manifest.json").read_text())
        for entry in manifest["pieces"]:
            with np.load(ck / entry[0]) as z:
                arrays = {k: z[k] for k in z.files}
            arrays["f:w"][:, [0, -1]] = arrays["f:w"][:, [-1, 0]]
            buffer = io.BytesIO()
            np.savez(buffer, **arrays)
            data = buffer.getvalue()
            (ck / entry[0]).write_bytes(data)
            entry[1:] = [len(data), hashlib.sha256(data).hexdigest()]
        (ck / "manifest.json").write_text(json.dumps(manifest))
    MPI.COMM_WORLD.barrier()
    fresh = _small_flow()
    before = _state(fresh)
    with pytest.raises(RuntimeError, match="one dof two values"):
        fresh.load_checkpoint(mpi_tmp_path / "ck")
    assert _unchanged(fresh, before)

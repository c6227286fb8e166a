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


def _saved(path, steps: int = 1, length: float = 0.25):
    """A small channel advanced ``steps`` steps and checkpointed to ``path``."""
    flow = _small_flow(length)
    for _ in range(steps):
        flow.step()
    flow.save_checkpoint(path)
    return flow


def _on_rank_0(damage) -> None:
    """Run ``damage()`` on rank 0 alone, every rank waiting before and after."""
    from mpi4py import MPI

    MPI.COMM_WORLD.barrier()
    if MPI.COMM_WORLD.rank == 0:
        damage()
    MPI.COMM_WORLD.barrier()


def _assert_refused(path, error, match: str, reader=None) -> None:
    """Loading ``path`` into ``reader`` (default: a new small channel) raises and changes nothing."""
    fresh = _small_flow() if reader is None else reader
    before = _state(fresh)
    with pytest.raises(error, match=match):
        fresh.load_checkpoint(path)
    assert _unchanged(fresh, before)


def test_pieces_from_different_steps_are_refused(mpi_tmp_path):
    """A kill between the ranks' writes used to leave rank files of two steps, loaded as one state."""
    flow = _saved(mpi_tmp_path / "step1")
    flow.step()
    flow.save_checkpoint(mpi_tmp_path / "step2")
    # the last rank's piece of step 2 replaced by its piece of step 1
    _on_rank_0(
        lambda: _piece_of_last_rank(mpi_tmp_path / "step2").write_bytes(
            _piece_of_last_rank(mpi_tmp_path / "step1").read_bytes()
        )
    )
    _assert_refused(mpi_tmp_path / "step2", RuntimeError, "from step 1 .*not 2.*different saves")


def test_a_truncated_piece_is_refused(mpi_tmp_path):
    """A truncated piece used to raise a raw BadZipFile."""
    _saved(mpi_tmp_path / "ck")

    def truncate():
        piece = _piece_of_last_rank(mpi_tmp_path / "ck")
        piece.write_bytes(piece.read_bytes()[: piece.stat().st_size // 2])

    _on_rank_0(truncate)
    _assert_refused(mpi_tmp_path / "ck", RuntimeError, "truncated or damaged")


def test_a_missing_piece_is_refused(mpi_tmp_path):
    _saved(mpi_tmp_path / "ck", steps=0)
    _on_rank_0(lambda: _piece_of_last_rank(mpi_tmp_path / "ck").unlink())
    _assert_refused(mpi_tmp_path / "ck", RuntimeError, "is missing its piece of rank")


def test_pieces_without_their_manifest_are_no_checkpoint(mpi_tmp_path):
    """A writer killed before its first manifest leaves pieces that must not be read."""
    _saved(mpi_tmp_path / "ck")
    _on_rank_0(lambda: (mpi_tmp_path / "ck" / "manifest.json").unlink(missing_ok=True))
    _assert_refused(mpi_tmp_path / "ck", FileNotFoundError, "no complete checkpoint.*writer was interrupted")


def test_a_foreign_mesh_is_refused(mpi_tmp_path):
    """Same cell and dof counts, other coordinates: used to load silently."""
    _saved(mpi_tmp_path / "ck", length=0.25)
    _assert_refused(mpi_tmp_path / "ck", RuntimeError, "written for another mesh", _small_flow(length=0.3))


def test_a_new_save_replaces_the_last_and_removes_its_files(mpi_tmp_path):
    from mpi4py import MPI

    flow = _saved(mpi_tmp_path / "ck")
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

    ck = mpi_tmp_path / "ck"
    _saved(ck)

    def swap_first_and_last_dof():  # of every cell's w row, the checksums kept right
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

    _on_rank_0(swap_first_and_last_dof)
    _assert_refused(ck, RuntimeError, "one dof two values")

"""Checkpoint and restart of a transient flow, independent of the mesh partition.

A checkpoint is a directory holding one consistent step:

* one piece per writing rank, ``<token>.rank<r>.npz``: for each cell the rank
  owns, the cell's index in the mesh as it was input (dolfinx's
  ``original_cell_index``, :func:`granular_fem._compat.original_cell_index`)
  and, per field, the values of the cell's dofs in the cell's own dof order
  (one row per cell). The input cell numbering and the dof order within a
  cell do not depend on the partition, so the rows are keyed by a global,
  partition-independent number and the checkpoint can be read on any number
  of ranks (a dof shared by several cells appears in each of their rows with
  the same value);
* ``manifest.json``, written last and renamed into place (an atomic step):
  format, step, time, the writing rank count, a fingerprint of the mesh
  (global cell and vertex counts, cell type and a partition-independent
  checksum of the cell coordinates), the fields and their row widths, the
  scalar state (clock, previous Δt, wall loads) and the name, size and
  SHA-256 of every piece.

Writing is collective: each rank writes its piece under a token that is new
for every save, then rank 0 writes the manifest that names the pieces and
deletes the files of earlier saves. A job killed at any point leaves either
the previous manifest with its pieces or the new one with its pieces: a
restart reads the last complete checkpoint. Loading checks, on every rank and
before any value is set, that the manifest exists and is whole, that every
piece is there with its recorded size and checksum and belongs to the
manifest's step, that the mesh is the one written for and the problem has
the same fields; a failure on any rank raises :class:`CheckpointError` with
the cause on every rank (docs/reliability.md, "Faults during a run").

Each rank reads every piece when loading (memory: the global state per rank),
which is what lets a run restart on a different number of ranks.

Fault injection for the tests: the environment variable
``GRANULAR_FEM_CHECKPOINT_FAULT = "<stage>:<rank>:<n>"`` makes rank ``<rank>``
end its process (``os._exit``) at the ``<n>``-th save of the process, at
``<stage>``: ``piece`` (before writing its piece, i.e. between the ranks'
writes), ``mid-piece`` (half-way through writing its piece) or ``manifest``
(rank 0, half-way through writing the manifest).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pathlib
import re
import uuid
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from dolfinx import fem

from .. import _compat as C

if TYPE_CHECKING:
    from .transient import TransientFlow

__all__ = [
    "CheckpointError",
    "CheckpointNotFoundError",
    "MeshFingerprint",
    "Manifest",
    "mesh_fingerprint",
    "save_checkpoint",
    "load_checkpoint",
    "read_checkpoint",
]

FORMAT = "granular_fem-checkpoint/2"
MANIFEST = "manifest.json"
FAULT_ENV = "GRANULAR_FEM_CHECKPOINT_FAULT"
_FAULT_EXIT_CODE = 86
_DOC = "docs/reliability.md, 'Faults during a run'"
#: The files a save writes (pieces, temporary names): the only files it deletes.
_OWN_FILE = re.compile(r"^(\.?\d{8,}-[0-9a-f]{12}\.rank\d+\.npz(\.tmp)?|\.manifest\.json\.tmp)$")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be loaded: incomplete, damaged, or written for another mesh or problem."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """No complete checkpoint at the path (no manifest)."""


@dataclass(frozen=True)
class MeshFingerprint:
    """What identifies a mesh independently of its partition.

    Attributes:
        cells: global number of cells.
        vertices: global number of vertices.
        cell_type: the cell type's name.
        coordinates: checksum (hex) of every cell's node coordinates keyed by
            its input index, quantised to 2⁻³⁰ of the mesh's extent (so it
            survives round-off in how a mesh generator computes coordinates).
    """

    cells: int
    vertices: int
    cell_type: str
    coordinates: str


@dataclass(frozen=True)
class Manifest:
    """The description of one checkpoint, written last (``manifest.json``).

    Attributes:
        format: the format tag (:data:`FORMAT`).
        token: the save's unique name, the prefix of its pieces.
        step: the number of steps taken.
        t: the time reached (s).
        ranks: the number of ranks that wrote it.
        mesh: the mesh's fingerprint.
        fields: field name -> values per cell (row width).
        scalars: the clock and the other scalar state (``dt_prev``, ``min_roughness``, ``load:<name>``).
        pieces: per piece: [file name, size in bytes, SHA-256 hex].
    """

    format: str
    token: str
    step: int
    t: float
    ranks: int
    mesh: MeshFingerprint
    fields: dict
    scalars: dict
    pieces: list

    def to_json(self) -> str:
        """The manifest as JSON (floats as their shortest exact repr)."""
        return json.dumps(asdict(self), indent=1, sort_keys=True)

    @staticmethod
    def from_json(text: str) -> Manifest:
        """Parse a manifest written by :meth:`to_json`."""
        d = json.loads(text)
        d["mesh"] = MeshFingerprint(**d["mesh"])
        return Manifest(**d)


# -- the state of a flow, by cell -------------------------------------------------------------


def _functions(flow: TransientFlow) -> dict[str, fem.Function]:
    """The functions a restart restores, by name (the mixed state with its BDF history, fabric, wall data)."""
    out = {"w": flow.w, "w_n": flow.w_n, "w_nm1": flow.w_nm1}
    if flow.fabric is not None:  # a problem with fabric (flow.has_fabric)
        out["fabric"] = flow.fabric.A
    for name, holder in flow.boundary.velocity_values.items():
        out[f"bc:{name}"] = holder
    return out


def _scalars(flow: TransientFlow) -> dict:
    out = {
        "dt_prev": flow._dt_prev,
        "min_roughness": flow._diag.min_roughness,
    }
    for name, const in flow.boundary.loads.items():
        out[f"load:{name}"] = np.atleast_1d(np.asarray(const.value, dtype=float)).tolist()
    return out


def _dof_index(f: fem.Function, cells: np.ndarray) -> np.ndarray:
    """Indices into ``f.x.array`` of each listed local cell's dofs: shape (len(cells), dofs_per_cell * bs)."""
    V = f.function_space
    bs = V.dofmap.bs
    blocks = C.cell_dofs(V)[cells]
    return (blocks[:, :, None] * bs + np.arange(bs)).reshape(len(cells), blocks.shape[1] * bs)


def _width(f: fem.Function) -> int:
    """Values per cell of ``f``: the element's dofs times the block size."""
    dofmap = f.function_space.dofmap
    return int(dofmap.dof_layout.num_dofs * dofmap.bs)


def _num_cells(msh: Any) -> tuple[int, int]:
    im = msh.topology.index_map(msh.topology.dim)
    return im.size_local, im.size_local + im.num_ghosts


def _input_cells(msh: Any) -> np.ndarray:
    """The input index of every local cell (owned, then ghosts), checked to exist."""
    n_own, _ = _num_cells(msh)
    index = C.original_cell_index(msh)
    if index.size < n_own:  # ghosts may lack it (then they are filled by a scatter)
        raise CheckpointError(
            "checkpoint: this mesh carries no input cell numbering (original_cell_index), which "
            "checkpoints are keyed by; build the mesh with dolfinx's create_mesh or a mesh generator"
        )
    return index


def mesh_fingerprint(msh: Any) -> MeshFingerprint:
    """The partition-independent fingerprint of a mesh (collective)."""
    comm = msh.comm
    n_own, _ = _num_cells(msh)
    tdim = msh.topology.dim
    cells = _input_cells(msh)[:n_own].astype(np.uint64)
    x = msh.geometry.x[C.geometry_dofs(msh)[:n_own]]  # (n, nodes, 3)
    lo = np.min(comm.allgather(np.min(msh.geometry.x, axis=0, initial=np.inf)), axis=0)
    hi = np.max(comm.allgather(np.max(msh.geometry.x, axis=0, initial=-np.inf)), axis=0)
    extent = float(np.max(hi - lo)) or 1.0
    q = np.rint((x - lo) / extent * 2.0**30).astype(np.int64)
    q = q.reshape(q.shape[0], q.shape[1] * q.shape[2]).view(np.uint64)
    with np.errstate(over="ignore"):
        h = (cells + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
        for k in range(q.shape[1]):
            h = (h ^ q[:, k]) * np.uint64(0x100000001B3)
            h ^= h >> np.uint64(29)
        local = int(np.sum(h, dtype=np.uint64))
    total = sum(comm.allgather(local)) % 2**64
    return MeshFingerprint(
        cells=int(msh.topology.index_map(tdim).size_global),
        vertices=int(msh.topology.index_map(0).size_global),
        cell_type=str(C.basix_cell(msh).name),
        coordinates=f"{total:016x}",
    )


# -- collective error handling ----------------------------------------------------------------


def _agree(comm: Any, error: BaseException | None) -> None:
    """Raise the first rank's error on every rank (so no rank is left waiting in a collective call)."""
    messages = comm.allgather(None if error is None else (type(error).__name__, str(error)))
    failed = [(r, m) for r, m in enumerate(messages) if m is not None]
    if not failed:
        return
    rank, (name, text) = failed[0]
    if isinstance(error, CheckpointError):
        raise error
    if name == CheckpointNotFoundError.__name__:
        raise CheckpointNotFoundError(text) from error
    if name == CheckpointError.__name__:
        raise CheckpointError(text) from error
    raise CheckpointError(f"{text} ({name} on rank {rank})") from error


def _fault(stage: str, rank: int, count: int) -> bool:
    spec = os.environ.get(FAULT_ENV, "")
    if not spec:
        return False
    where, who, n = spec.split(":")
    return where == stage and int(who) == rank and int(n) == count


def _fsync_dir(path: pathlib.Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_atomic(target: pathlib.Path, data: bytes, fault: bool = False) -> None:
    """Write ``data`` to a temporary name, flush it to disk and rename it to ``target``."""
    tmp = target.with_name(f".{target.name}.tmp")
    with open(tmp, "wb") as fh:
        if fault:
            fh.write(data[: len(data) // 2])
            fh.flush()
            os.fsync(fh.fileno())
            os._exit(_FAULT_EXIT_CODE)
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, target)


# -- save -------------------------------------------------------------------------------------

_save_count = 0


def save_checkpoint(flow: TransientFlow, path: str | os.PathLike[str]) -> Manifest:
    """Write the flow's full state to the checkpoint directory ``path`` as one consistent step (collective).

    The state: the mixed field w with its BDF history (w_n, w_nm1), the fabric,
    the wall velocities and loads, the clock (t, step count, previous Δt) and
    the smallest roughness so far. The previous checkpoint at ``path`` stays
    valid until the new manifest replaces it; its files are then deleted.
    Returns the manifest written.
    """
    global _save_count
    _save_count += 1
    comm = flow.domain.comm
    msh = flow.domain.mesh
    path = pathlib.Path(path)
    token = comm.bcast(f"{flow.step_count:08d}-{uuid.uuid4().hex[:12]}" if comm.rank == 0 else None, root=0)
    error = None
    if comm.rank == 0:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            error = exc
    _agree(comm, error)

    fingerprint = mesh_fingerprint(msh)
    n_own, _ = _num_cells(msh)
    cells = np.arange(n_own, dtype=np.int32)
    functions = _functions(flow)
    arrays = {"cells": _input_cells(msh)[:n_own].astype(np.int64)}
    for name, f in functions.items():
        f.x.scatter_forward()  # ghosts equal to their owners', so a dof shared by cells has one value
        arrays[f"f:{name}"] = f.x.array[_dof_index(f, cells)].reshape(n_own, _width(f))
    meta = {"token": token, "step": int(flow.step_count), "t": float(flow.t), "rank": comm.rank}
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    data = buffer.getvalue()
    name = f"{token}.rank{comm.rank}.npz"
    error = None
    try:
        if _fault("piece", comm.rank, _save_count):
            os._exit(_FAULT_EXIT_CODE)
        _write_atomic(path / name, data, fault=_fault("mid-piece", comm.rank, _save_count))
    except OSError as exc:
        error = exc
    _agree(comm, error)
    gathered = comm.gather([name, len(data), hashlib.sha256(data).hexdigest()], root=0)
    pieces: list = gathered if gathered is not None else []  # the list on rank 0, None elsewhere

    manifest = Manifest(
        format=FORMAT,
        token=token,
        step=int(flow.step_count),
        t=float(flow.t),
        ranks=comm.size,
        mesh=fingerprint,
        fields={f"f:{name}": _width(f) for name, f in functions.items()},
        scalars=_scalars(flow),
        pieces=pieces if comm.rank == 0 else [],
    )
    error = None
    if comm.rank == 0:
        try:
            _fsync_dir(path)  # the pieces' renames reach the disk before the manifest that names them
            _write_atomic(
                path / MANIFEST, manifest.to_json().encode(), fault=_fault("manifest", 0, _save_count)
            )
            _fsync_dir(path)
            keep = {p[0] for p in pieces} | {MANIFEST}
            for old in path.iterdir():
                if old.name not in keep and _OWN_FILE.match(old.name):
                    old.unlink(missing_ok=True)
        except OSError as exc:
            error = exc
    _agree(comm, error)
    return comm.bcast(manifest, root=0)


# -- read and load ----------------------------------------------------------------------------


def _read_manifest(path: pathlib.Path) -> Manifest:
    file = path / MANIFEST
    if not file.is_file():
        stray = len(list(path.glob("*.npz"))) if path.is_dir() else 0
        if stray:
            raise CheckpointNotFoundError(
                f"no complete checkpoint at {str(path)!r}: it has {stray} piece file(s) but no {MANIFEST}, "
                f"which is written last: the "
                f"writer was interrupted, or the files are of an older format; restart from an earlier "
                f"checkpoint ({_DOC})"
            )
        raise CheckpointNotFoundError(f"no complete checkpoint at {str(path)!r} (no {MANIFEST})")
    try:
        manifest = Manifest.from_json(file.read_text())
    except (ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(f"the checkpoint manifest {str(file)!r} is damaged ({exc}); {_DOC}") from exc
    if manifest.format != FORMAT:
        raise CheckpointError(
            f"the checkpoint at {str(path)!r} has format {manifest.format!r}; this version reads {FORMAT!r}"
        )
    return manifest


def _read_pieces(path: pathlib.Path, manifest: Manifest) -> dict[str, np.ndarray]:
    """Every piece, checked against the manifest, as global arrays sorted by input cell index."""
    parts = []
    for rank, (file_name, size, digest) in enumerate(manifest.pieces):
        file = path / file_name
        piece = f"its piece of rank {rank} (of {manifest.ranks})"
        if not file.is_file():
            raise CheckpointError(
                f"the checkpoint at {str(path)!r} (step {manifest.step}) is missing {piece}: files were "
                f"deleted or not copied whole; {_DOC}"
            )
        data = file.read_bytes()
        if len(data) != size or hashlib.sha256(data).hexdigest() != digest:
            other = ""
            try:
                with np.load(io.BytesIO(data), allow_pickle=False) as z:
                    meta = json.loads(str(z["meta"]))
                if meta["step"] != manifest.step or meta["token"] != manifest.token:
                    other = f": it is from step {meta['step']} (t = {meta['t']:.6g}), not {manifest.step}"
            except Exception:  # noqa: BLE001  (any failure to parse means a damaged file)
                other = f": {len(data)} bytes of {size}, truncated or damaged"
            raise CheckpointError(
                f"the checkpoint at {str(path)!r} (step {manifest.step}): {piece} is not the one its "
                f"manifest recorded{other or ' (checksum differs)'}; the pieces come from "
                f"different saves or a file was damaged: restart from another checkpoint; {_DOC}"
            )
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            parts.append({k: z[k] for k in z.files if k != "meta"})
    cells = np.concatenate([p["cells"] for p in parts])
    order = np.argsort(cells, kind="stable")
    if not np.array_equal(cells[order], np.arange(manifest.mesh.cells)):
        raise CheckpointError(
            f"the checkpoint at {str(path)!r} does not hold every cell exactly once "
            f"({cells.size} rows for {manifest.mesh.cells} cells); {_DOC}"
        )
    out = {"cells": cells[order]}
    for name in manifest.fields:
        out[name[2:]] = np.concatenate([p[name] for p in parts])[order]
    return out


def read_checkpoint(path: str | os.PathLike[str]) -> tuple[Manifest, dict[str, np.ndarray]]:
    """Read a checkpoint without a flow: the manifest and each field's values per input cell (local, serial).

    Row i of a field holds the dofs of input cell i, so two checkpoints of the
    same mesh compare row by row whatever their partitions were.
    """
    path = pathlib.Path(path)
    manifest = _read_manifest(path)
    return manifest, _read_pieces(path, manifest)


def load_checkpoint(flow: TransientFlow, path: str | os.PathLike[str]) -> Manifest:
    """Restore a state written by :func:`save_checkpoint`, on any number of ranks (collective).

    Every check (manifest, pieces, mesh, fields) passes on every rank before
    any value of the flow is changed; otherwise :class:`CheckpointError` (or
    :class:`CheckpointNotFoundError`) names the cause on every rank.
    """
    comm = flow.domain.comm
    msh = flow.domain.mesh
    path = pathlib.Path(path)
    functions = _functions(flow)
    fingerprint = mesh_fingerprint(msh)
    manifest: Manifest | None = None
    values: dict[str, np.ndarray] | None = None
    error: Exception | None = None
    try:
        manifest = _read_manifest(path)
        if manifest.mesh != fingerprint:
            raise CheckpointError(
                f"the checkpoint at {str(path)!r} was written for another mesh ({_describe(manifest.mesh)}); "
                f"this mesh has {_describe(fingerprint)}: restart on the mesh it was written for"
            )
        expected = {f"f:{name}": _width(f) for name, f in functions.items()}
        if manifest.fields != expected:
            raise CheckpointError(
                f"the checkpoint at {str(path)!r} holds fields {_fields(manifest.fields)}, this problem has "
                f"{_fields(expected)}: it was written for another problem (degree, fabric or wall conditions)"
            )
        missing = sorted(set(_scalars(flow)) - set(manifest.scalars))
        if missing:
            raise CheckpointError(f"the checkpoint at {str(path)!r} lacks the wall data {missing}")
        values = _read_pieces(path, manifest)
    except CheckpointError as exc:
        error = exc
    except Exception as exc:  # noqa: BLE001  (reported on every rank, with its type)
        error = exc
    _agree(comm, error)
    assert manifest is not None and values is not None  # _agree raised otherwise

    # Place the rows into copies first: a dof shared by several cells must get the same value from
    # each (else the dof order within a cell is not the writer's), checked before the flow changes.
    _, n_local = _num_cells(msh)
    index = _input_cells(msh)
    cells = np.arange(min(n_local, index.size), dtype=np.int32)
    placed, consistent = {}, True
    for name, f in functions.items():
        dofs, rows = _dof_index(f, cells), values[name][index[: cells.size]]
        new = f.x.array.copy()
        new[dofs] = rows
        consistent &= bool(np.array_equal(new[dofs], rows))
        placed[name] = new
    if not all(comm.allgather(consistent)):
        raise CheckpointError(
            f"the checkpoint at {str(path)!r} gives one dof two values: the order of the dofs within a "
            "cell differs from the writer's (another element or dolfinx version); nothing was loaded"
        )
    for name, f in functions.items():
        f.x.array[:] = placed[name]
        f.x.scatter_forward()
    for name, const in flow.boundary.loads.items():
        const.value = np.asarray(manifest.scalars[f"load:{name}"]).reshape(np.shape(const.value))
    flow.t, flow.step_count = manifest.t, manifest.step
    flow._dt_prev = manifest.scalars["dt_prev"]
    flow._diag.min_roughness = manifest.scalars["min_roughness"]
    return manifest


def _describe(m: MeshFingerprint) -> str:
    return f"{m.cells} {m.cell_type} cells, {m.vertices} vertices, coordinates checksum {m.coordinates}"


def _fields(fields: dict) -> str:
    return ", ".join(f"{k[2:]} ({v} per cell)" for k, v in sorted(fields.items()))

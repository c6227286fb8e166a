"""XDMF time series that open in ParaView and meshio, with named fields and units in the names.

Continuous fields are written at the geometry nodes (velocity and pressure
interpolated into Lagrange of the geometry's degree: P1 on straight-edged
meshes, P2 on curved ones); tensors and pointwise fields (fabric, stress,
dissipation density, inertial number) as cell values (DG0); 2-D vectors with
a zero third component and 2-D tensors as 3 x 3 with a zero third row and
column (the layouts ParaView reads). Every array is float64 and says so
(``Precision="8"``: without it XDMF readers such as pyvista's take float32).

The files of a series ``out.xdmf``:

* ``out.xdmf``: the XML index, one temporal collection whose step grids hold
  all fields (the layout meshio's ``TimeSeriesReader`` and ParaView's
  Xdmf3ReaderT read);
* ``out_data/mesh.h5`` (written once by dolfinx) and ``out_data/stepNNNNNN.h5``
  (one per written step, never modified once written);
* ``out.h5``: HDF5 external links in dolfinx's own layout
  (``Mesh/mesh/geometry``, ``Function/<name>/<t>``), for h5py users; updated
  after the index, and made again from it if a kill damaged it.

A write costs the same at step 10 and at step 10,000: the step's data go
into a new file (written under a temporary name, closed, then renamed), and
only then the XML index is replaced atomically (a few hundred bytes per step
are rewritten), so a run killed at any moment leaves an index that names
only complete data. ``XDMFSeries(..., append_from=t)`` reopens such a series
after a restart, drops its steps later than t and continues it.

:func:`output_fields` gives the standard set for a :class:`SteadyFlow` or a
:class:`TransientFlow` (velocity, pressure, stress, fabric with its
eigenvalues and principal direction, dissipation density, inertial number),
so a research script needs only ``XDMFSeries(path, mesh, output_fields(flow))``.
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import statistics
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TextIO
from xml.sax.saxutils import quoteattr, unescape

import numpy as np
import ufl
from dolfinx import fem, io

from .. import _compat as C
from ..backend import UFL
from ..n1_stress import AnyStressLaw, N1StressLaw, law_dissipation_density
from ..stress import inertial_number_of
from . import forms

if TYPE_CHECKING:
    from .problem import FlowProblem
    from .stepping import StepInfo
    from .transient import TransientFlow

__all__ = [
    "XDMFSeries",
    "FIELD_NAMES",
    "fabric_fields",
    "inertial_number_field",
    "dissipation_field",
    "output_fields",
    "ProgressLine",
]

#: Output names: field -> name in the file (units in brackets; no '/' or ':').
FIELD_NAMES = {
    "velocity": "velocity [m s^-1]",
    "pressure": "pressure [Pa]",
    "fabric": "fabric A [1]",
    "fabric_eigenvalues": "fabric eigenvalues [1]",
    "fabric_direction": "fabric principal direction [1]",
    "stress": "stress T [Pa]",
    "dissipation": "dissipation density [W m^-3]",
    "inertial_number": "inertial number I [1]",
}

_XDMF_HEAD = (
    '<?xml version="1.0"?>\n<Xdmf Version="3.0" xmlns:xi="http://www.w3.org/2001/XInclude">\n  <Domain>\n'
)
#: values per row in the file: 2-D vectors padded to 3, 2-D tensors to 3 x 3 (ParaView's layouts)
_WIDTH = {(): 1, (2,): 3, (3,): 3, (2, 2): 9, (3, 3): 9}
_MESH_REF = "xpointer(/Xdmf/Domain/Grid[@GridType='Uniform'][1]/*[self::Topology or self::Geometry])"
_STEP_FILE = re.compile(r'Format="HDF">([^:<]+/step(\d+)\.h5):')
_STEP_TIME = re.compile(r'<Time Value="([^"]+)"')


@dataclass(frozen=True)
class _Field:
    """One output field: its sampling Function, the rows this rank writes, and its XDMF layout."""

    name: str
    function: fem.Function
    sampler: object  # a Function (interpolated from) or a compiled Expression
    rows: np.ndarray  # the Function's block index of each owned geometry node or cell
    shape: tuple[int, ...]
    center: str  # "Node" or "Cell"

    def values(self) -> np.ndarray:
        """This rank's rows, padded to the 3-D layout (n, 1), (n, 3) or (n, 9)."""
        bs = int(np.prod(self.shape)) if self.shape else 1
        a = self.function.x.array.reshape(-1, bs)[self.rows]
        if self.shape == (2,):
            a = np.hstack([a, np.zeros((len(a), 1))])
        elif self.shape == (2, 2):
            b = np.zeros((len(a), 3, 3))
            b[:, :2, :2] = a.reshape(-1, 2, 2)
            a = b.reshape(-1, 9)
        return np.ascontiguousarray(a, dtype=np.float64)

    @property
    def attribute_type(self) -> str:
        return {0: "Scalar", 1: "Vector", 2: "Tensor"}[len(self.shape)]


class XDMFSeries:
    """A time series of named fields: an XDMF index, one HDF5 file per step (see the module notes).

    Args:
        path: the .xdmf file (its ``<stem>_data`` folder and ``<stem>.h5`` beside it).
        mesh: the dolfinx mesh.
        fields: output name -> a Function or a UFL expression to sample.
            Names starting with "velocity" or "pressure" go to the geometry
            nodes, everything else to DG0 (cell values).
        append_from: None to start a new series (an old one at ``path`` is
            replaced); a time t to continue the series at ``path`` after a
            restart: its steps later than t are dropped (a new series is
            started if there is none).
    """

    def __init__(
        self, path: str | pathlib.Path, mesh: Any, fields: dict, append_from: float | None = None
    ) -> None:
        self.path = pathlib.Path(path)
        self.mesh = mesh
        self.data_dir = self.path.with_name(self.path.stem + "_data")
        self.index_path = self.path.with_suffix(".h5")
        tdim = mesh.topology.dim
        nodes, cells = C.geometry_index_map(mesh), mesh.topology.index_map(tdim)
        n_nodes, n_cells = nodes.size_local, cells.size_local
        self._n_global = (nodes.size_global, cells.size_global)
        geometry_nodes = C.cell_nodes(mesh)
        self._fields: list[_Field] = []
        for name, source in fields.items():
            if "/" in name or ":" in name:
                raise ValueError(f"XDMFSeries: field name {name!r} contains '/' or ':'; rename it")
            shape = tuple(source.ufl_shape)
            if shape not in _WIDTH:
                raise ValueError(f"XDMFSeries: field {name!r} has shape {shape}; allowed: {list(_WIDTH)}")
            continuous = name.startswith(("velocity", "pressure"))
            family, degree = ("Lagrange", C.geometry_degree(mesh)) if continuous else ("DG", 0)
            V = C.functionspace(mesh, C.element(family, mesh, degree, shape))
            f = fem.Function(V)
            f.name = name
            if isinstance(source, fem.Function) and continuous:
                sampler = source
            else:
                sampler = C.expression(source, C.interpolation_points(V), mesh)
            dofs = C.cell_nodes(mesh, V)
            if continuous:  # the same reference ordering: column j of both lists is one node
                node_dof = np.empty(mesh.geometry.x.shape[0], dtype=np.int32)
                node_dof[geometry_nodes.ravel()] = dofs.ravel()
                rows = node_dof[:n_nodes]
            else:
                rows = dofs[:n_cells, 0]
            self._fields.append(_Field(name, f, sampler, rows, shape, "Node" if continuous else "Cell"))
        self._steps: list[tuple[float, int]] = []  # (time, step file number) in the index
        self._step_xml: list[str] = []
        opened = self._reopen(append_from) if append_from is not None else False
        if not opened:
            self._start()
        self.steps_written = 0

    # -- files ---------------------------------------------------------------
    def _start(self) -> None:
        """A new series: the mesh written once (by dolfinx), an empty index."""
        comm = self.mesh.comm
        if comm.rank == 0:
            shutil.rmtree(self.data_dir, ignore_errors=True)
            self.data_dir.mkdir(parents=True)
        comm.barrier()
        with io.XDMFFile(comm, str(self.data_dir / "mesh.xdmf"), "w") as xdmf:
            xdmf.write_mesh(self.mesh)
        if comm.rank == 0:
            self._mesh_xml = self._mesh_grid()
            (self.data_dir / "mesh.xdmf").unlink()
            self._write_index_h5()
            self._write_xml()
        comm.barrier()

    def _mesh_grid(self) -> str:
        """Dolfinx's mesh Grid, with the data paths made relative to the index and the precision stated."""
        import h5py

        text = (self.data_dir / "mesh.xdmf").read_text()
        grid = "    " + text[text.index("<Grid") : text.index("</Grid>") + len("</Grid>")]
        with h5py.File(self.data_dir / "mesh.h5", "r") as h5:

            def typed(match: re.Match) -> str:
                dtype = h5[match.group(2)].dtype
                kind = "Float" if dtype.kind == "f" else "Int"
                return (
                    f'<DataItem Dimensions="{match.group(1)}" NumberType="{kind}" '
                    f'Precision="{dtype.itemsize}" Format="HDF">'
                    f"{self.data_dir.name}/mesh.h5:{match.group(2)}</DataItem>"
                )

            grid = re.sub(r'<DataItem Dimensions="([^"]*)"[^>]*>mesh\.h5:([^<]+)</DataItem>', typed, grid)
        return grid + "\n"

    def _write_xml(self) -> None:
        """Replace the XML index atomically (rank 0)."""
        text = "".join(
            [
                _XDMF_HEAD,
                self._mesh_xml,
                '    <Grid Name="fields" GridType="Collection" CollectionType="Temporal">\n',
                *self._step_xml,
                "    </Grid>\n  </Domain>\n</Xdmf>\n",
            ]
        )
        tmp = self.path.with_name(f".{self.path.name}.tmp")
        tmp.write_text(text)  # no fsync: a killed process loses nothing the page cache holds
        os.replace(tmp, self.path)

    def _write_index_h5(self) -> None:
        """Rebuild ``<stem>.h5``: external links to the mesh and to every step's datasets (rank 0)."""
        import h5py

        tmp = self.index_path.with_name(f".{self.index_path.name}.tmp")
        with h5py.File(tmp, "w") as h5:
            for key in ("geometry", "topology"):
                h5[f"Mesh/mesh/{key}"] = h5py.ExternalLink(
                    f"{self.data_dir.name}/mesh.h5", f"/Mesh/mesh/{key}"
                )
            for t, k in self._steps:
                self._link_step(h5, t, k)
        os.replace(tmp, self.index_path)

    def _link_step(self, h5: Any, t: float, k: int) -> None:
        import h5py

        for field in self._fields:
            key = f"Function/{field.name}/{t:.17g}"
            if key in h5:
                del h5[key]
            h5[key] = h5py.ExternalLink(f"{self.data_dir.name}/step{k:06d}.h5", "/" + field.name)

    def _step_grid(self, t: float, k: int) -> str:
        lines = [
            f'      <Grid Name="step {k}" GridType="Uniform">\n',
            f'        <xi:include xpointer="{_MESH_REF}"/>\n',
            f'        <Time Value="{t!r}"/>\n',
        ]
        for field in self._fields:
            n = self._n_global[0] if field.center == "Node" else self._n_global[1]
            width = _WIDTH[field.shape]
            lines += [
                f"        <Attribute Name={quoteattr(field.name)} AttributeType="
                f'"{field.attribute_type}" Center="{field.center}">\n',
                f'          <DataItem Dimensions="{n} {width}" NumberType="Float" Precision="8" '
                f'Format="HDF">{self.data_dir.name}/step{k:06d}.h5:/{field.name}</DataItem>\n',
                "        </Attribute>\n",
            ]
        lines.append("      </Grid>\n")
        return "".join(lines)

    def _reopen(self, t_from: float) -> bool:
        """Continue the series at ``path``: keep its steps up to t_from (True), or False if there is none."""
        comm = self.mesh.comm
        error, found = None, False
        if comm.rank == 0:
            try:
                found = self._read_existing(t_from)
            except (OSError, ValueError) as exc:
                error = (
                    f"XDMFSeries: cannot continue {self.path}: {exc}; start a new series (append_from=None)"
                )
        error, found = comm.bcast((error, found), root=0)
        if error:
            raise ValueError(error)
        return found

    def _read_existing(self, t_from: float) -> bool:
        if not self.path.is_file():
            return False
        text = self.path.read_text()
        if '<Grid Name="fields"' not in text or not (self.data_dir / "mesh.h5").is_file():
            raise ValueError("it was not written by XDMFSeries (no step collection or mesh file)")
        self._mesh_xml = (
            text[text.index('    <Grid Name="mesh"') : text.index("</Grid>") + len("</Grid>")] + "\n"
        )
        topology = re.search(r'<Topology[^>]*>\s*<DataItem Dimensions="(\d+)', self._mesh_xml)
        geometry = re.search(r'<Geometry[^>]*>\s*<DataItem Dimensions="(\d+)', self._mesh_xml)
        if topology is None or geometry is None:
            raise ValueError("its mesh block has no Topology or Geometry data item")
        sizes = (int(geometry.group(1)), int(topology.group(1)))
        if sizes != self._n_global:
            raise ValueError(f"its mesh has {sizes} (nodes, cells), this one {self._n_global}")
        tol = 1e-12 * max(1.0, abs(t_from))
        dropped = []
        for grid in text.split('      <Grid Name="step ')[1:]:
            time_match, file_match = _STEP_TIME.search(grid), _STEP_FILE.search(grid)
            if time_match is None or file_match is None:
                raise ValueError("a step of its collection has no time or no HDF5 file")
            t = float(time_match.group(1))
            k = int(file_match.group(2))
            names = re.findall(r"<Attribute Name=(\"[^\"]*\"|'[^']*')", grid)
            names = [unescape(n[1:-1], {"&quot;": '"', "&apos;": "'"}) for n in names]
            if names != [f.name for f in self._fields]:
                raise ValueError(f"its fields {names} differ from {[f.name for f in self._fields]}")
            if t <= t_from + tol:
                self._steps.append((t, k))
                self._step_xml.append(self._step_grid(t, k))
            else:
                dropped.append(self.data_dir / f"step{k:06d}.h5")
        self._write_xml()  # the index first: it never names a deleted file
        self._write_index_h5()
        for path in dropped:
            path.unlink(missing_ok=True)
        return True

    # -- writing -------------------------------------------------------------
    def write(self, t: float) -> None:
        """Sample every field and append it at time t (collective); see the module notes for the order."""
        comm = self.mesh.comm
        for field in self._fields:
            field.function.interpolate(field.sampler)
        bad = [f.name for f in self._fields if not np.all(np.isfinite(f.function.x.array))]
        bad = sorted(set(sum(comm.allgather(bad), [])))
        if bad:
            raise FloatingPointError(
                f"XDMFSeries: fields {bad} have non-finite values at t = {t:g}; nothing was written"
            )
        gathered = [comm.gather(field.values(), root=0) for field in self._fields]
        error = None
        if comm.rank == 0:
            try:
                self._write_step(float(t), [np.concatenate(parts) for parts in gathered])
            except OSError as exc:
                error = f"XDMFSeries: writing {self.path} at t = {t:g} failed: {exc}"
        error = comm.bcast(error, root=0)
        if error:
            raise OSError(error)
        self.steps_written += 1

    def _write_step(self, t: float, values: list[np.ndarray]) -> None:
        import h5py

        k = self._steps[-1][1] + 1 if self._steps else 0
        final = self.data_dir / f"step{k:06d}.h5"
        tmp = final.with_name(f".{final.name}.tmp")
        with h5py.File(tmp, "w") as h5:  # data first, complete and closed ...
            for field, data in zip(self._fields, values, strict=True):
                h5.create_dataset(field.name, data=data)
        os.replace(tmp, final)
        self._steps.append((t, k))
        self._step_xml.append(self._step_grid(t, k))
        self._write_xml()  # ... then the index that names them
        try:
            with h5py.File(self.index_path, "a") as h5:
                self._link_step(h5, t, k)
        except OSError:  # the h5py links (a convenience) damaged by a kill: made again
            self._write_index_h5()


def fabric_fields(A: Any) -> dict:
    """The fabric's eigen-decomposition for output: largest eigenvalue's direction and both extremes.

    2-D closed forms: λ± = tr/2 ± sqrt(((A11 - A22)/2)² + A12²) and the principal
    direction at angle θ = atan2(2 A12, A11 - A22)/2.
    """
    if A.ufl_shape != (2, 2):
        return {}
    half = 0.5 * (A[0, 0] - A[1, 1])
    r = ufl.sqrt(half**2 + A[0, 1] ** 2)
    m = 0.5 * (A[0, 0] + A[1, 1])
    theta = 0.5 * C.atan2(2 * A[0, 1], A[0, 0] - A[1, 1] + 1e-300)
    return {
        FIELD_NAMES["fabric_eigenvalues"]: ufl.as_vector([m + r, m - r]),
        FIELD_NAMES["fabric_direction"]: ufl.as_vector([ufl.cos(theta), ufl.sin(theta)]),
    }


def inertial_number_field(
    law: AnyStressLaw, v: Any, p: Any, delta: Any | None = None, p_min: Any = 1e-12
) -> Any:
    """The inertial number I = γ̇ d_g/sqrt(p/ρ_s), γ̇ = sqrt(2)|D|_δ, as a UFL expression for output.

    It is the law's own inertial number (:func:`granular_fem.stress.inertial_number_of`
    with the regularised γ̇ and the pressure p₊ = max(p, p_min) the forms use), so
    the field is the I that enters μ(I). Where p <= p_min (no contact pressure:
    a free surface, or grains in tension) I is undefined; there the field is 0
    (not the huge γ̇ d_g sqrt(ρ_s/p_min) the floor would give), so it stays finite
    and the colour range is that of the grains in contact; mask with the pressure
    field (p > 0) to hide those cells.

    Args:
        law: the StressLaw or N1StressLaw (its base law's δ, d_g, ρ_s).
        v: the velocity (Function or UFL).
        p: the pressure (Function or UFL).
        delta: δ of |D|_δ (a float or the problem's ``fem.Constant``); default law.delta.
        p_min: the pressure floor (float or Constant), as ``SolverOptions.p_min``.
    """
    if delta is not None:
        law = forms.law_with_constant_delta(law, delta)
    if isinstance(law, N1StressLaw):
        law = law.base
    I = inertial_number_of(law, ufl.grad(v), forms.positive_pressure(p, p_min), xp=UFL)
    return ufl.conditional(ufl.gt(p, p_min), I, 0.0)


def dissipation_field(
    law: AnyStressLaw, v: Any, p: Any, A: Any | None, delta: Any | None = None, p_min: Any = 1e-12
) -> Any:
    """The dissipation density T:D (W/m³), UFL: :func:`~granular_fem.n1_stress.law_dissipation_density`."""
    if delta is not None:
        law = forms.law_with_constant_delta(law, delta)
    return law_dissipation_density(law, ufl.grad(v), A, forms.positive_pressure(p, p_min), xp=UFL)


def output_fields(flow: FlowProblem, include: tuple[str, ...] | None = None) -> dict:
    """The standard output fields of a SteadyFlow or TransientFlow: file name -> source.

    Velocity and pressure, the Cauchy stress T, the fabric A with its
    eigenvalues and principal direction (2-D; when grains are elongated), the
    dissipation density T:D and the inertial number I
    (:func:`inertial_number_field`), each named as in :data:`FIELD_NAMES`.
    The sources are UFL expressions of the problem's current state, so one
    ``XDMFSeries(path, mesh, output_fields(flow))`` written after every step
    (or after the steady solve) follows the solution.

    Args:
        flow: a :class:`~granular_fem.fem.steady.SteadyFlow` or
            :class:`~granular_fem.fem.transient.TransientFlow`.
        include: keys of :data:`FIELD_NAMES` to keep (default all that apply).
    """
    unknown = sorted(set(include or ()) - set(FIELD_NAMES))
    if unknown:
        raise KeyError(f"output_fields: unknown fields {unknown}; the fields are {sorted(FIELD_NAMES)}")
    v, p = ufl.split(flow.w)
    A = flow.fabric.A if flow.fabric is not None else None
    fields = {
        "velocity": v,
        "pressure": p,
        "stress": flow.stress,
        "dissipation": dissipation_field(flow.law, v, p, A, flow.delta, flow.p_min),
        "inertial_number": inertial_number_field(flow.law, v, p, flow.delta, flow.p_min),
    }
    if A is not None:
        fields["fabric"] = A
        eig = fabric_fields(A)
        for key in ("fabric_eigenvalues", "fabric_direction"):
            if FIELD_NAMES[key] in eig:
                fields[key] = eig[FIELD_NAMES[key]]
    keep = [k for k in FIELD_NAMES if k in fields and (include is None or k in include)]
    return {FIELD_NAMES[k]: fields[k] for k in keep}


class ProgressLine:
    """A progress line per step: time, strain, Newton iterations, residual, dissipation, timing.

    Use as ``flow.run(progress=ProgressLine(t_end, strain_rate))``. Printed on
    rank 0 only: the first step, then every ``every``-th step, and any step
    that ends more than ``max_silence`` seconds after the last line; a halved
    step prints a line at once (:meth:`halved`, which ``TransientFlow.run``
    calls through ``flow.on_halving``). The time left is the simulated time
    left divided by the median rate (simulated seconds per wall second) of
    the last ``window`` steps, so one slow step (the form compilation in the
    first, a storm of halvings) does not distort it for long; :meth:`phase`
    announces a long phase without steps. ``quiet`` prints nothing,
    ``verbose`` adds the coupling passes and roughness.

    Args:
        t_end: end time (s), for the estimate of the remaining time.
        strain_rate: the scene's strain rate (1/s), to print the strain; None omits it.
        every: print every n-th step.
        quiet: print nothing.
        verbose: print more.
        stream: where to print (default sys.stdout).
        max_silence: longest wall time (s) between two lines while steps are taken.
        window: number of recent steps the rate is the median of.
    """

    def __init__(
        self,
        t_end: float,
        strain_rate: float | None = None,
        every: int = 1,
        quiet: bool = False,
        verbose: bool = False,
        stream: TextIO | None = None,
        max_silence: float = 15.0,
        window: int = 10,
    ) -> None:
        self.t_end, self.rate, self.every = t_end, strain_rate, max(1, int(every))
        self.quiet, self.verbose = quiet, verbose
        self.stream = stream
        self.max_silence, self.window = max_silence, max(1, int(window))
        self._t0 = time.perf_counter()
        self._last_call: float | None = None  # wall time of the previous step's end
        self._last_line = self._t0
        self._rates: list[float] = []  # simulated seconds per wall second, recent steps

    def _print(self, flow: TransientFlow, text: str) -> None:
        if self.quiet or flow.domain.comm.rank != 0:
            return
        print(text, file=self.stream or sys.stdout, flush=True)
        self._last_line = time.perf_counter()

    def remaining(self, t: float) -> float:
        """Estimated wall time (s) to reach t_end from t: (t_end - t) / the median recent rate."""
        if not self._rates:
            return float("nan")
        return max(self.t_end - t, 0.0) / statistics.median(self._rates[-self.window :])

    def phase(self, text: str, comm: Any = None) -> None:
        """Print the start of a long phase that takes no steps (a steady start, the plots), rank 0 only."""
        if self.quiet or (comm is not None and comm.rank != 0):
            return
        line = f"{text}  elapsed {time.perf_counter() - self._t0:7.1f} s"
        print(line, file=self.stream or sys.stdout, flush=True)
        self._last_line = time.perf_counter()

    def halved(self, flow: TransientFlow, dt: float, error: Exception) -> None:
        """Print that the step from flow.t is retried with the halved step dt, and why."""
        cause = str(error).splitlines()[0] if str(error) else type(error).__name__
        cause = cause if len(cause) <= 100 else cause[:97] + "..."
        elapsed = time.perf_counter() - self._t0
        self._print(
            flow,
            f"step {flow.step_count + 1:5d}  t {flow.t:9.4g}  halved: retrying with dt {dt:.3g} "
            f"({cause})  elapsed {elapsed:7.1f} s",
        )

    def __call__(self, flow: TransientFlow, info: StepInfo) -> None:
        """Record the step just taken; print its line when due (the ``progress`` hook of run)."""
        now = time.perf_counter()
        wall = info.elapsed if self._last_call is None else now - self._last_call
        self._last_call = now
        if wall > 0 and info.dt > 0:
            self._rates.append(info.dt / wall)
            del self._rates[: -self.window]
        due = (
            len(self._rates) == 1
            or flow.step_count % self.every == 0
            or now - self._last_line > self.max_silence
            or flow.t >= self.t_end * (1 - 1e-12)
        )
        if not due:
            return
        residual = flow.solver.history[-1] if flow.solver.history else float("nan")
        parts = [f"step {flow.step_count:5d}", f"t {flow.t:9.4g}"]
        if self.rate is not None:
            parts.append(f"strain {abs(self.rate) * flow.t:7.3f}")
        parts += [
            f"newton {info.newton_iterations:3d}",
            f"res {residual:8.2e}",
            f"min T:D {info.min_dissipation:+9.2e}",
            f"elapsed {now - self._t0:7.1f} s",
            f"left {self.remaining(flow.t):7.1f} s",
        ]
        if info.halvings or self.verbose:
            parts.append(f"halvings {info.halvings}")
        if self.verbose:
            parts += [f"passes {info.coupling_iterations}", f"rough {info.roughness:.1e}"]
        self._print(flow, "  ".join(parts))

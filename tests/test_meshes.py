"""The gmsh geometries (fem/geometries.py, meshes/), their named boundaries, periodic meshing, file loading.

* each geometry builds (gmsh on rank 0) into a Domain with its named
  boundaries, whose measures are the exact lengths/areas (second-order
  geometry makes the curved ones exact to O(h⁴));
* the obstacle channel's left/right sides are meshed periodically: the
  periodic constraint pairs every dof, and without gmsh's periodic meshing
  the graded mesh does not match;
* a boundary a problem needs but the mesh lacks, or a wrong builder
  parameter, raises a clear error on every rank (no rank waits);
* the scripts of meshes/ write the package's geometries (the same .msh as
  write_msh of the builder), and the package builds them without the
  repository's meshes/ folder (a non-editable install has none);
* a mesh written as .msh by a script's __main__ loads back (load_gmsh, and
  load_mesh through meshio), and converted by meshio to .vtu/.xdmf it loads
  with the same boundaries; a file without tagged facets is refused with an
  error naming what is missing.
"""

from __future__ import annotations

import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")

REPO = pathlib.Path(__file__).resolve().parents[1]


def measures(domain):
    """(volume, {boundary: measure}) summed over the ranks."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    one = fem.Constant(domain.mesh, C.ScalarType(1.0))
    comm = domain.comm

    def total(form):
        return comm.allreduce(fem.assemble_scalar(C.form(form)), op=MPI.SUM)

    return total(one * ufl.dx), {name: total(one * domain.ds(name)) for name in domain.boundaries}


def global_cells(domain):
    return domain.comm.allreduce(domain.mesh.topology.index_map(domain.dim).size_local)


def taylor_hood(domain):
    from granular_fem import _compat as C

    msh = domain.mesh
    return C.functionspace(
        msh,
        C.mixed_element([C.element("Lagrange", msh, 2, (domain.dim,)), C.element("Lagrange", msh, 1)]),
    )


@pytest.mark.mpi
def test_annulus_has_named_curved_walls():
    from mpi4py import MPI

    from granular_fem.fem.meshes import annulus

    R_i, R_o = 1.0, 2.0
    domain = annulus(MPI.COMM_WORLD, R_i=R_i, R_o=R_o, h=0.2)
    assert set(domain.boundaries) == {"inner", "outer"}
    assert domain.dim == 2
    area, length = measures(domain)
    assert area == pytest.approx(math.pi * (R_o**2 - R_i**2), rel=1e-5)
    assert length["inner"] == pytest.approx(2 * math.pi * R_i, rel=1e-5)
    assert length["outer"] == pytest.approx(2 * math.pi * R_o, rel=1e-5)


def test_second_order_geometry_is_more_accurate():
    """Perimeter error: O(h²) with straight edges, O(h⁴) with curved P2 edges."""
    from mpi4py import MPI

    from granular_fem.fem.meshes import annulus

    errors = {}
    for order in (1, 2):
        for h in (0.2, 0.1):
            _, length = measures(annulus(MPI.COMM_WORLD, R_i=1.0, R_o=2.0, h=h, order=order))
            errors[order, h] = abs(length["inner"] / (2 * math.pi) - 1)
    rate = {o: math.log2(errors[o, 0.2] / errors[o, 0.1]) for o in (1, 2)}
    assert 1.7 < rate[1] < 2.3, (errors, rate)
    assert rate[2] > 3.5, (errors, rate)
    assert errors[2, 0.1] < 1e-2 * errors[1, 0.1]


@pytest.mark.mpi
def test_obstacle_channel_has_named_boundaries_and_periodic_sides():
    from mpi4py import MPI

    from granular_fem.fem import PeriodicConstraint
    from granular_fem.fem.meshes import obstacle_channel

    L, H, a = 2.0, 1.0, 0.2
    # an off-centre obstacle with a graded mesh: the two sides differ unless meshed periodically
    domain = obstacle_channel(
        MPI.COMM_WORLD, length=L, height=H, centre=(0.5, 0.45), radius=a, h=0.15, h_obstacle=0.04
    )
    assert set(domain.boundaries) == {"bottom", "top", "left", "right", "obstacle"}
    area, length = measures(domain)
    assert area == pytest.approx(L * H - math.pi * a**2, rel=1e-6)
    for name, exact in (("bottom", L), ("top", L), ("left", H), ("right", H), ("obstacle", 2 * math.pi * a)):
        assert length[name] == pytest.approx(exact, rel=1e-5), name
    W = taylor_hood(domain)
    constraint = PeriodicConstraint(domain, W, "right", "left", (-L, 0.0))
    # every dof of the right side is a slave: 2 (2 n + 1) velocity and n + 1 pressure dofs on n edges
    n_edges = domain.comm.allreduce(
        int(np.sum(domain.facets("right") < domain.mesh.topology.index_map(1).size_local))
    )
    assert constraint.num_slaves == 2 * (2 * n_edges + 1) + n_edges + 1


def test_channel_without_periodic_meshing_does_not_match():
    """gmsh's periodic meshing is what makes the sides match (one-rank meshes: the
    constraint's mismatch error is raised on the rank that finds it)."""
    from mpi4py import MPI

    from granular_fem.fem import PeriodicConstraint
    from granular_fem.fem.meshes import obstacle_channel

    domain = obstacle_channel(
        MPI.COMM_SELF, length=2.0, centre=(0.5, 0.45), radius=0.2, h=0.15, h_obstacle=0.04, periodic=False
    )
    with pytest.raises(ValueError, match="must match under the translation"):
        PeriodicConstraint(domain, taylor_hood(domain), "right", "left", (-2.0, 0.0))


@pytest.mark.mpi
def test_annular_cell_3d_has_named_walls():
    from mpi4py import MPI

    from granular_fem.fem.meshes import annular_cell_3d

    R_i, R_o, Hz = 0.5, 1.0, 0.5
    domain = annular_cell_3d(MPI.COMM_WORLD, R_i=R_i, R_o=R_o, height=Hz, h=0.25)
    assert set(domain.boundaries) == {"inner", "outer", "bottom", "top"}
    assert domain.dim == 3
    volume, area = measures(domain)
    assert volume == pytest.approx(math.pi * (R_o**2 - R_i**2) * Hz, rel=1e-4)
    assert area["inner"] == pytest.approx(2 * math.pi * R_i * Hz, rel=1e-4)
    assert area["outer"] == pytest.approx(2 * math.pi * R_o * Hz, rel=1e-4)
    for name in ("bottom", "top"):
        assert area[name] == pytest.approx(math.pi * (R_o**2 - R_i**2), rel=1e-4)


@pytest.mark.mpi
def test_missing_boundary_is_a_clear_key_error():
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, SteadyFlow, Velocity
    from granular_fem.fem.meshes import annulus
    from granular_fem.friction import ConstantFriction
    from granular_fem.stress import StressLaw

    domain = annulus(MPI.COMM_WORLD, h=0.3, order=1)
    with pytest.raises(KeyError, match=r"lacks the boundaries \['top'\].*\['inner', 'outer'\]"):
        domain.require(["inner", "top"])
    with pytest.raises(KeyError, match="no boundary named 'wall'.*'inner', 'outer'"):
        domain.ds("wall")
    law = StressLaw.isotropic(ConstantFriction(0.4))
    with pytest.raises(KeyError, match=r"\['bottom'\]"):
        SteadyFlow(domain, law, [Velocity("bottom", (0.0, 0.0)), NormalStress("outer", 1.0)])


@pytest.mark.mpi
def test_builder_errors_reach_every_rank():
    """gmsh runs on rank 0 only; its errors are raised on every rank, with their type."""
    import gmsh
    from mpi4py import MPI

    from granular_fem.fem.meshes import annulus, gmsh_domain

    with pytest.raises(ValueError, match="0 < R_i < R_o"):
        annulus(MPI.COMM_WORLD, R_i=2.0, R_o=1.0)
    with pytest.raises(ValueError, match="mesh size h"):
        annulus(MPI.COMM_WORLD, h=-1.0)

    def unnamed_square():
        gmsh.model.add("square")
        square = gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [square], 1)
        gmsh.model.addPhysicalGroup(1, [abs(c) for _, c in gmsh.model.getBoundary([(2, square)])], 7)
        gmsh.model.mesh.generate(2)

    with pytest.raises(ValueError, match=r"physical groups \[7\] have no name"):
        gmsh_domain(unnamed_square, MPI.COMM_WORLD, gdim=2)


def on_rank_zero(comm, work):
    """Run ``work()`` on rank 0 only; its failure is raised on every rank (none waits)."""
    error = None
    if comm.rank == 0:
        try:
            work()
        except Exception as exc:  # re-raised below on every rank
            error = f"{type(exc).__name__}: {exc}"
    error = comm.bcast(error, root=0)
    if error:
        raise RuntimeError(f"rank 0 failed: {error}")


def run_script(name, *args):
    """Run meshes/<name>.py as a script (its __main__ writes the .msh), in this process."""
    import runpy

    script = REPO / "meshes" / f"{name}.py"
    argv = sys.argv
    sys.argv = [str(script), *map(str, args)]
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        sys.argv = argv


def write_annulus_msh(path, order):
    run_script("annulus", "--h", 0.3, "--order", order, "-o", path)
    assert path.is_file()


@pytest.mark.parametrize(
    "name, args, params",
    [
        ("annulus", ("--h", 0.4, "--R_o", 2.0), dict(h=0.4, R_o=2.0)),
        (
            "obstacle_channel",
            ("--h", 0.3, "--h-obstacle", 0.1, "--centre", 1.0, 0.4, "--no-periodic"),
            dict(h=0.3, h_obstacle=0.1, centre=(1.0, 0.4), periodic=False),
        ),
        ("annular_cell_3d", ("--h", 0.4, "--height", 0.3, "--order", 1), dict(h=0.4, height=0.3, order=1)),
    ],
)
def test_scripts_write_the_package_geometries(tmp_path, name, args, params):
    """Each meshes/ script is the command line of a package builder: the same .msh, byte for byte."""
    from granular_fem.fem import geometries
    from granular_fem.fem.meshes import write_msh

    assert name in geometries.MESH_SCRIPTS
    run_script(name, *args, "-o", tmp_path / "script.msh")
    builder = getattr(geometries, f"{name}_model")
    write_msh(builder, tmp_path / "package.msh", **params)
    assert (tmp_path / "script.msh").read_bytes() == (tmp_path / "package.msh").read_bytes()


def test_geometries_need_no_repository(tmp_path):
    """The package alone (a copy without the repository's meshes/ beside it) builds every geometry."""
    import shutil

    from mpi4py import MPI

    from granular_fem.fem import meshes

    shutil.copytree(
        REPO / "granular_fem", tmp_path / "granular_fem", ignore=shutil.ignore_patterns("__pycache__")
    )
    (tmp_path / "build.py").write_text(
        "from mpi4py import MPI\n"
        "from granular_fem.fem import meshes as m\n"
        f"assert m.__file__.startswith({str(tmp_path)!r}), m.__file__\n"
        "c = MPI.COMM_SELF\n"
        "domains = m.annulus(c, h=0.4), m.obstacle_channel(c, h=0.4), m.annular_cell_3d(c, h=0.4, order=1)\n"
        "for d in domains:\n"
        "    print(d.mesh.topology.index_map(d.dim).size_local)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    env.pop("GRANULAR_FEM_MESHES", None)
    run = subprocess.run(
        [sys.executable, "build.py"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    comm = MPI.COMM_SELF
    here = (
        meshes.annulus(comm, h=0.4),
        meshes.obstacle_channel(comm, h=0.4),
        meshes.annular_cell_3d(comm, h=0.4, order=1),
    )
    assert run.stdout.split() == [str(d.mesh.topology.index_map(d.dim).size_local) for d in here]


@pytest.mark.mpi
def test_msh_from_script_round_trip(mpi_tmp_path):
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.meshes import annulus, load_mesh

    comm = MPI.COMM_WORLD
    path = mpi_tmp_path / "annulus.msh"
    on_rank_zero(comm, lambda: write_annulus_msh(path, order=2))
    built = annulus(comm, h=0.3, order=2)  # the script's and the function's defaults are one
    expected = measures(built)
    for domain in (load_gmsh(path, comm, gdim=2), load_mesh(path, comm)):
        assert domain.boundaries == built.boundaries
        assert global_cells(domain) == global_cells(built)
        area, length = measures(domain)
        assert area == pytest.approx(expected[0], rel=1e-12)
        for name in built.boundaries:
            assert length[name] == pytest.approx(expected[1][name], rel=1e-12)


def test_annulus_defaults_are_the_demos(tmp_path):
    """meshes/annulus.py's command line, the builder and meshes.annulus take one set of defaults
    (demos/custom_geometry.py imports the same constants)."""
    import inspect

    from granular_fem.fem import geometries, meshes
    from granular_fem.fem.meshes import ANNULUS_H, ANNULUS_R_I, ANNULUS_R_O, write_msh

    for function in (meshes.annulus, geometries.annulus_model):
        defaults = inspect.signature(function).parameters
        assert (defaults["R_i"].default, defaults["R_o"].default, defaults["h"].default) == (
            ANNULUS_R_I,
            ANNULUS_R_O,
            ANNULUS_H,
        ), function
    run_script("annulus", "-o", tmp_path / "script.msh")  # no options: the script's defaults
    write_msh(geometries.annulus_model, tmp_path / "cell.msh", R_i=ANNULUS_R_I, R_o=ANNULUS_R_O, h=ANNULUS_H)
    assert (tmp_path / "script.msh").read_bytes() == (tmp_path / "cell.msh").read_bytes()


def meshio_copy(source, target, keep_facets=True, keep_tags=True):
    """Write ``source`` (any meshio file) to ``target`` with its points, cells and gmsh:physical."""
    import meshio

    mesh = meshio.read(source)
    blocks = [(i, b) for i, b in enumerate(mesh.cells) if keep_facets or b.dim == 2]
    cells = [(b.type, b.data) for _, b in blocks]
    cell_data = {}
    if keep_tags:
        cell_data["gmsh:physical"] = [mesh.cell_data["gmsh:physical"][i] for i, _ in blocks]
    meshio.write(target, meshio.Mesh(mesh.points, cells, cell_data=cell_data))


@pytest.mark.mpi
@pytest.mark.parametrize("suffix, order", [("vtu", 2), ("vtu", 1), ("xdmf", 1)])
def test_meshio_round_trip(mpi_tmp_path, suffix, order):
    """.msh -> meshio -> .vtu/.xdmf -> load_mesh: the same mesh and boundaries.

    These formats keep the tags but not gmsh's names, so the names are given.
    (meshio 5 cannot read back a mixed quadratic XDMF, hence order 1 there.)
    """
    from mpi4py import MPI

    from granular_fem.fem.meshes import annulus, load_mesh

    comm = MPI.COMM_WORLD
    msh, target = mpi_tmp_path / "annulus.msh", mpi_tmp_path / f"annulus.{suffix}"
    on_rank_zero(comm, lambda: (write_annulus_msh(msh, order=order), meshio_copy(msh, target)))
    built = annulus(comm, h=0.3, order=order)
    unnamed = load_mesh(target, comm)
    assert unnamed.boundaries == {"tag1": 1, "tag2": 2}
    domain = load_mesh(target, comm, names=built.boundaries)
    assert domain.boundaries == built.boundaries
    assert global_cells(domain) == global_cells(built)
    expected, got = measures(built), measures(domain)
    assert got[0] == pytest.approx(expected[0], rel=1e-12)
    for name in built.boundaries:
        assert got[1][name] == pytest.approx(expected[1][name], rel=1e-12)
    # a problem that needs a boundary the file does not name: the clear KeyError of Domain.require
    with pytest.raises(KeyError, match=r"lacks the boundaries \['obstacle'\]"):
        unnamed.require(["obstacle"])


@pytest.mark.mpi
def test_load_mesh_names_what_is_missing(mpi_tmp_path):
    from mpi4py import MPI

    from granular_fem.fem.meshes import load_mesh

    comm = MPI.COMM_WORLD
    msh = mpi_tmp_path / "annulus.msh"
    no_facets, no_tags = mpi_tmp_path / "no_facets.vtu", mpi_tmp_path / "no_tags.vtu"

    def write():
        write_annulus_msh(msh, order=1)
        meshio_copy(msh, no_facets, keep_facets=False)
        meshio_copy(msh, no_tags, keep_tags=False)

    on_rank_zero(comm, write)
    with pytest.raises(ValueError, match="has no line cells: its boundary facets and their tags are missing"):
        load_mesh(no_facets, comm)
    with pytest.raises(ValueError, match="no integer cell-data field to tag them"):
        load_mesh(no_tags, comm)
    with pytest.raises(KeyError, match="no facet carries the tags"):
        load_mesh(msh, comm, names={"inner": 1, "lid": 9})
    with pytest.raises(KeyError, match="no cell-data field 'walls'"):
        load_mesh(msh, comm, tag_field="walls")
    with pytest.raises(FileNotFoundError, match="no mesh file"):
        load_mesh(mpi_tmp_path / "absent.vtu", comm)

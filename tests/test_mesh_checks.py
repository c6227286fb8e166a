"""Bad mesh files give clear errors before dolfinx sees them, and do not poison later loads.

Each fault is written into a small file by hand (gmsh's MSH 2.2 text format,
or meshio's .vtu), loaded, and the error checked for the fault and the cells
it names. Without the checks, dolfinx crashes on duplicate nodes (SIGSEGV or
heap corruption), stops on rank 0 only on gaps in the node numbers or a
model without physical groups, and reads degenerate and folded cells without
a word; a file gmsh cannot read left gmsh locked, so every later load_gmsh
in the process failed and blamed the good file. A mesh whose cells are listed
with their nodes in the other order is valid and must load, with the exact
area and outward normals.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")
pytest.importorskip("gmsh")

# gmsh element types
LINE, TRIANGLE, QUAD, TRIANGLE6, LINE3 = 1, 2, 3, 9, 8


def grid_square(n: int = 2):
    """The unit square as a (n + 1)² node grid cut into triangles: (nodes, triangles, boundary lines).

    Nodes are numbered 1.. row by row; the boundary lines are (physical tag, nodes)
    with tag 1 on y = 0 and 2 on the other sides.
    """
    nodes = {j * (n + 1) + i + 1: (i / n, j / n, 0.0) for j in range(n + 1) for i in range(n + 1)}

    def node(i, j):
        return j * (n + 1) + i + 1

    triangles = []
    for j in range(n):
        for i in range(n):
            a, b, c, d = node(i, j), node(i + 1, j), node(i + 1, j + 1), node(i, j + 1)
            triangles += [(a, b, c), (a, c, d)]
    lines = [(1, (node(i, 0), node(i + 1, 0))) for i in range(n)]
    lines += [(2, (node(n, j), node(n, j + 1))) for j in range(n)]
    lines += [(2, (node(i + 1, n), node(i, n))) for i in range(n)]
    lines += [(2, (node(0, j + 1), node(0, j))) for j in range(n)]
    return nodes, triangles, lines


def write_msh22(path, nodes, cells, lines, cell_type=TRIANGLE, line_type=LINE, cell_group=3, names=True):
    """A gmsh MSH 2.2 text file: nodes {tag: xyz}, cells (node tuples), lines (physical tag, nodes)."""
    elements = [(line_type, tag, conn) for tag, conn in lines]
    elements += [(cell_type, cell_group, conn) for conn in cells]
    out = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat"]
    if names:
        out += [
            "$PhysicalNames",
            "3",
            '1 1 "bottom"',
            '1 2 "walls"',
            f'2 {cell_group} "cells"',
            "$EndPhysicalNames",
        ]
    out += ["$Nodes", str(len(nodes))]
    out += [f"{tag} {x!r} {y!r} {z!r}" for tag, (x, y, z) in nodes.items()]
    out += ["$EndNodes", "$Elements", str(len(elements))]
    for k, (etype, tag, conn) in enumerate(elements, start=1):
        out.append(f"{k} {etype} 2 {tag} {tag or 1} " + " ".join(str(c) for c in conn))
    out.append("$EndElements")
    path.write_text("\n".join(out) + "\n")
    return path


def write_vtu(path, points, cells, lines, cell_type="triangle", line_type="line"):
    """A .vtu of the same mesh (points from 0), the lines first, with a gmsh:physical tag field."""
    import meshio

    tags = [np.array([t for t, _ in lines]), np.full(len(cells), 3)]
    blocks = [(line_type, np.array([c for _, c in lines])), (cell_type, np.array(cells))]
    meshio.write(path, meshio.Mesh(np.asarray(points, float), blocks, cell_data={"gmsh:physical": tags}))
    return path


def as_arrays(n: int = 2):
    """grid_square with nodes from 0: (points (N, 3), triangles, lines)."""
    nodes, triangles, lines = grid_square(n)
    points = np.array([nodes[k] for k in sorted(nodes)])
    return (
        points,
        [tuple(c - 1 for c in t) for t in triangles],
        [(g, tuple(c - 1 for c in ln)) for g, ln in lines],
    )


def area_and_flux(domain):
    """(∫ 1 dx, ½ ∮ x·n ds): equal for a valid mesh by the divergence theorem."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C

    x, n = ufl.SpatialCoordinate(domain.mesh), ufl.FacetNormal(domain.mesh)
    one = fem.Constant(domain.mesh, C.ScalarType(1.0))

    def total(form):
        return domain.comm.allreduce(fem.assemble_scalar(C.form(form)), op=MPI.SUM)

    return total(one * ufl.dx), total(0.5 * ufl.dot(x, n) * domain.ds())


def test_good_square_loads_with_exact_area(tmp_path):
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh, load_mesh

    nodes, triangles, lines = grid_square()
    for domain in (
        load_gmsh(write_msh22(tmp_path / "square.msh", nodes, triangles, lines), MPI.COMM_SELF),
        load_mesh(write_vtu(tmp_path / "square.vtu", *as_arrays()), MPI.COMM_SELF, names={"bottom": 1}),
    ):
        assert domain.comm.allreduce(domain.mesh.topology.index_map(2).size_local) == 8
        area, flux = area_and_flux(domain)
        assert area == pytest.approx(1.0, rel=1e-14)
        assert flux == pytest.approx(1.0, rel=1e-14)


def test_cells_in_the_other_order_are_valid(tmp_path):
    """Clockwise triangles (negative det J) are a valid ordering: dolfinx takes |det J|."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh

    nodes, triangles, lines = grid_square()
    flipped = [t[::-1] if k % 2 else t for k, t in enumerate(triangles)]
    domain = load_gmsh(write_msh22(tmp_path / "mixed.msh", nodes, flipped, lines), MPI.COMM_SELF)
    area, flux = area_and_flux(domain)
    assert area == pytest.approx(1.0, rel=1e-14)
    assert flux == pytest.approx(1.0, rel=1e-14)


def test_gaps_in_node_numbers_are_renumbered(tmp_path):
    """Node tags 10, 20, ...: dolfinx's reader asserts tags 1..N; the loader renumbers first."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh

    nodes, triangles, lines = grid_square()
    nodes = {10 * k: x for k, x in nodes.items()}
    triangles = [tuple(10 * c for c in t) for t in triangles]
    lines = [(g, tuple(10 * c for c in ln)) for g, ln in lines]
    domain = load_gmsh(write_msh22(tmp_path / "gaps.msh", nodes, triangles, lines), MPI.COMM_SELF)
    assert domain.boundaries == {"bottom": 1, "walls": 2}
    assert area_and_flux(domain) == pytest.approx((1.0, 1.0), rel=1e-14)


def test_duplicate_nodes_are_refused(tmp_path):
    """The upper row of cells on copies of the middle row's nodes: a torn mesh (dolfinx: SIGSEGV)."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh, load_mesh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes, triangles, lines = grid_square()
    copies = {100 + k: nodes[k] for k in (4, 5, 6)}  # the nodes at y = 0.5, for the upper cells
    torn = [tuple(100 + c if 100 + c in copies else c for c in t) for t in triangles[4:]]
    path = write_msh22(tmp_path / "torn.msh", nodes | copies, triangles[:4] + torn, lines)
    with pytest.raises(
        MeshFaultError, match=r"3 pairs of duplicate nodes.*nodes \[[456], 10[456]\] \(gmsh node tags"
    ):
        load_gmsh(path, MPI.COMM_SELF)
    points, tri, ln = as_arrays()
    points = np.vstack([points, points[[3, 4, 5]]])  # copies 9, 10, 11 of nodes 3, 4, 5 (y = 0.5)
    upper = [tuple({3: 9, 4: 10, 5: 11}.get(c, c) for c in t) for t in tri[4:]]
    vtu = write_vtu(tmp_path / "torn.vtu", points, tri[:4] + upper, ln)
    with pytest.raises(
        MeshFaultError, match=r"duplicate nodes.*\[[345], (9|10|11)\] \(point indices in the file"
    ):
        load_mesh(vtu, MPI.COMM_SELF)


def test_boundary_facets_off_the_cells_are_refused(tmp_path):
    """Boundary lines on copies of the cells' nodes that no cell uses: they bound no cell."""
    from mpi4py import MPI

    from granular_fem.fem import load_mesh
    from granular_fem.fem.mesh_checks import MeshFaultError

    points, tri, ln = as_arrays()
    points = np.vstack([points, points[[0, 1, 2]]])  # copies 9, 10, 11 of the bottom nodes
    moved = [(g, tuple(c + 9 for c in conn)) if g == 1 else (g, conn) for g, conn in ln]
    vtu = write_vtu(tmp_path / "detached.vtu", points, tri, moved)
    with pytest.raises(
        MeshFaultError, match=r"boundary facets \[0, 1\] \(cell indices .*are not facets of any cell"
    ):
        load_mesh(vtu, MPI.COMM_SELF, names={"bottom": 1})


def test_degenerate_cell_is_named(tmp_path):
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes, triangles, lines = grid_square()
    triangles[2] = (triangles[2][0], triangles[2][1], triangles[2][1])  # a node used twice
    path = write_msh22(tmp_path / "degenerate.msh", nodes, triangles, lines)
    # element tags: the 8 boundary lines first, so triangle k has tag 9 + k
    with pytest.raises(MeshFaultError, match=r"cells \[11\] \(gmsh element tags\) are degenerate"):
        load_gmsh(path, MPI.COMM_SELF)


def test_flat_cell_is_named(tmp_path):
    """Three collinear vertices: det J = 0 (a crushed cell, not a repeated node)."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes, triangles, lines = grid_square(1)  # triangles (1, 2, 4), (1, 4, 3): element tags 5, 6
    nodes[5] = (2.0, 0.0, 0.0)  # a node on the line y = 0 beyond the square
    triangles.append((1, 2, 5))  # collinear with 1 and 2
    path = write_msh22(tmp_path / "flat.msh", nodes, triangles, lines)
    with pytest.raises(MeshFaultError, match=r"cells \[7\] \(gmsh element tags\) are degenerate"):
        load_gmsh(path, MPI.COMM_SELF)


def test_folded_mesh_names_the_inverted_cells(tmp_path):
    """The centre node moved outside its cells' patch: cells overlap their neighbours."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes, triangles, lines = grid_square()
    nodes[5] = (1.3, 0.6, 0.0)  # beyond the right side
    path = write_msh22(tmp_path / "folded.msh", nodes, triangles, lines)
    with pytest.raises(MeshFaultError, match=r"are inverted: pairs of them lie on the same side") as error:
        load_gmsh(path, MPI.COMM_SELF)
    named = {int(t) for t in str(error.value).split("[")[1].split("]")[0].split(",")}
    around = {9 + k for k, t in enumerate(triangles) if 5 in t}  # element tags of the centre's cells
    assert named & around, (named, around)


def test_curved_cell_folded_over_itself(tmp_path):
    """A P2 triangle whose mid-edge node is pulled past the opposite vertex: det J changes sign."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes = {1: (0.0, 0.0, 0.0), 2: (1.0, 0.0, 0.0), 3: (0.0, 1.0, 0.0)}
    nodes |= {4: (0.5, 0.0, 0.0), 5: (0.5, 0.5, 0.0), 6: (0.0, 0.5, 0.0)}
    lines = [(1, (1, 2, 4)), (2, (2, 3, 5)), (2, (3, 1, 6))]
    good = write_msh22(tmp_path / "p2.msh", nodes, [(1, 2, 3, 4, 5, 6)], lines, TRIANGLE6, LINE3)
    assert area_and_flux(load_gmsh(good, MPI.COMM_SELF)) == pytest.approx((0.5, 0.5), rel=1e-14)
    nodes[4] = (0.5, 1.2, 0.0)  # the bottom edge's mid-node above the top vertex
    bad = write_msh22(tmp_path / "p2_folded.msh", nodes, [(1, 2, 3, 4, 5, 6)], lines, TRIANGLE6, LINE3)
    with pytest.raises(
        MeshFaultError, match=r"cells \[4\] \(gmsh element tags\) are inverted \(the Jacobian"
    ):
        load_gmsh(bad, MPI.COMM_SELF)


def test_non_convex_quadrilateral(tmp_path):
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes = {1: (0.0, 0.0, 0.0), 2: (1.0, 0.0, 0.0), 3: (0.2, 0.2, 0.0), 4: (0.0, 1.0, 0.0)}
    lines = [(1, (1, 2)), (2, (2, 3)), (2, (3, 4)), (2, (4, 1))]
    path = write_msh22(tmp_path / "dart.msh", nodes, [(1, 2, 3, 4)], lines, QUAD)
    with pytest.raises(MeshFaultError, match=r"cells \[5\] \(gmsh element tags\) are inverted"):
        load_gmsh(path, MPI.COMM_SELF)


def test_cells_in_two_physical_groups(tmp_path):
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    nodes, triangles, lines = grid_square(1)
    path = tmp_path / "twice.msh"
    write_msh22(path, nodes, triangles, lines)
    text = path.read_text().replace("$EndElements", "")
    count = len(lines) + len(triangles)
    extra = [f"{count + k + 1} 2 2 4 4 " + " ".join(map(str, t)) for k, t in enumerate(triangles)]
    text = text.replace(f"$Elements\n{count}\n", f"$Elements\n{count + len(extra)}\n")
    path.write_text(text + "\n".join(extra) + "\n$EndElements\n")
    with pytest.raises(MeshFaultError, match=r"are listed more than once"):
        load_gmsh(path, MPI.COMM_SELF)


def test_missing_physical_groups_and_empty_files(tmp_path):
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh, load_mesh
    from granular_fem.fem.mesh_checks import MeshFaultError

    comm = MPI.COMM_SELF
    nodes, triangles, lines = grid_square()
    (tmp_path / "empty.msh").write_text("")
    with pytest.raises(MeshFaultError, match=r"empty.msh' is empty \(0 bytes\)"):
        load_gmsh(tmp_path / "empty.msh", comm)
    (tmp_path / "empty.vtu").write_text("")
    with pytest.raises(MeshFaultError, match=r"empty.vtu' is empty \(0 bytes\)"):
        load_mesh(tmp_path / "empty.vtu", comm)
    # a mesh file with a header and no nodes
    (tmp_path / "no_nodes.msh").write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n")
    with pytest.raises(MeshFaultError, match="the mesh is empty .no nodes"):
        load_gmsh(tmp_path / "no_nodes.msh", comm)
    # a file no meshio reader takes: meshio 5 calls sys.exit, which must not end the process
    (tmp_path / "text.vtu").write_text("not a mesh\n")
    with pytest.raises(ValueError, match="load_mesh: meshio cannot read"):
        load_mesh(tmp_path / "text.vtu", comm)
    # elementary entities only (physical tag 0: gmsh writes files so when no group is defined)
    path = write_msh22(
        tmp_path / "bare.msh", nodes, triangles, [(0, c) for _, c in lines], cell_group=0, names=False
    )
    with pytest.raises(MeshFaultError, match="has no physical groups; dolfinx reads only the elements"):
        load_gmsh(path, comm)
    path = write_msh22(tmp_path / "no_walls.msh", nodes, triangles, [])
    with pytest.raises(MeshFaultError, match="no physical group of dimension 1 .the boundary facets"):
        load_gmsh(path, comm)


def test_unknown_cell_types(tmp_path):
    import gmsh
    import meshio
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh, load_mesh
    from granular_fem.fem.meshes import write_msh

    comm = MPI.COMM_SELF
    points = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0.5, 0, 0), (1, 0.5, 0), (0.5, 1, 0), (0, 0.5, 0)]
    quad8 = meshio.Mesh(
        np.array(points, float),
        [("line3", np.array([[0, 1, 4]])), ("quad8", np.array([range(8)]))],
        cell_data={"gmsh:physical": [np.array([1]), np.array([3])]},
    )
    quad8.write(tmp_path / "quad8.vtu")
    with pytest.raises(ValueError, match=r"cells of types \['quad8'\], which granular_fem does not read"):
        load_mesh(tmp_path / "quad8.vtu", comm)

    def prisms():
        gmsh.model.add("prisms")
        square = gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
        gmsh.model.occ.synchronize()
        out = gmsh.model.occ.extrude([(2, square)], 0, 0, 1, numElements=[2], recombine=True)
        gmsh.model.occ.synchronize()
        gmsh.model.mesh.generate(3)
        volume = [tag for dim, tag in out if dim == 3]
        gmsh.model.addPhysicalGroup(3, volume, 1)
        faces = [tag for dim, tag in gmsh.model.getBoundary([(3, t) for t in volume], oriented=False)]
        gmsh.model.addPhysicalGroup(2, [abs(f) for f in faces], 2)
        gmsh.model.setPhysicalName(2, 2, "walls")

    path = write_msh(prisms, tmp_path / "prisms.msh")
    with pytest.raises(ValueError, match=r"cells of type \['Prism 6'\]; granular_fem reads"):
        load_gmsh(path, comm)


def test_a_bad_file_does_not_poison_later_loads(tmp_path):
    """gmsh kept its file lock after a read error: every later load failed ("I'm busy")."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh
    from granular_fem.fem.mesh_checks import MeshFaultError

    comm = MPI.COMM_SELF
    nodes, triangles, lines = grid_square()
    good = write_msh22(tmp_path / "good.msh", nodes, triangles, lines)
    garbage = tmp_path / "garbage.msh"
    garbage.write_text("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\nnot a number\n")
    (tmp_path / "empty.msh").write_text("")
    for bad, error in ((garbage, "gmsh cannot read"), (tmp_path / "empty.msh", "empty")):
        with pytest.raises((ValueError, MeshFaultError), match=error):
            load_gmsh(bad, comm)
        domain = load_gmsh(good, comm)
        assert domain.boundaries == {"bottom": 1, "walls": 2}
        assert area_and_flux(domain)[0] == pytest.approx(1.0, rel=1e-14)


@pytest.mark.mpi
def test_faults_are_raised_on_every_rank(mpi_tmp_path):
    """The verdict of rank 0's checks reaches every rank (none waits); a good load follows."""
    from mpi4py import MPI

    from granular_fem.fem import load_gmsh, load_mesh
    from granular_fem.fem.mesh_checks import MeshFaultError

    comm = MPI.COMM_WORLD
    nodes, triangles, lines = grid_square(4)
    folded = dict(nodes)
    folded[7] = (0.9, 0.9, 0.0)  # an interior node (0.25, 0.25) beyond its patch
    points, tri, ln = as_arrays(4)
    points = np.vstack([points, points[[5, 6, 7, 8, 9]]])  # copies of the row y = 0.25
    upper = [tuple({5: 25, 6: 26, 7: 27, 8: 28, 9: 29}.get(c, c) for c in t) for t in tri[8:]]
    if comm.rank == 0:
        write_msh22(mpi_tmp_path / "folded.msh", folded, triangles, lines)
        write_msh22(mpi_tmp_path / "good.msh", nodes, triangles, lines)
        write_vtu(mpi_tmp_path / "torn.vtu", points, tri[:8] + upper, ln)
    comm.barrier()
    with pytest.raises(MeshFaultError, match="folds over itself"):
        load_gmsh(mpi_tmp_path / "folded.msh", comm)
    with pytest.raises(MeshFaultError, match="duplicate nodes"):
        load_mesh(mpi_tmp_path / "torn.vtu", comm)
    domain = load_gmsh(mpi_tmp_path / "good.msh", comm)
    assert area_and_flux(domain) == pytest.approx((1.0, 1.0), rel=1e-13)

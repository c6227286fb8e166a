"""Periodic boundary conditions of granular_fem's own, for every dolfinx version.

Every degree of freedom on the *slave* boundary (e.g. "right") equals the one
on the *master* boundary (e.g. "left") at the translated point. The
constraint is the prolongation P from the reduced unknowns (all dofs but the
slaves) to the full ones: u = P u_r, with one 1 per row (a slave's row points
at its master's reduced column). Newton then works in the reduced space:

    F_r = Pᵀ F(P u_r),   J_r = Pᵀ J P   (PETSc MatPtAP, the pattern reused),

which is the usual "add the slave equation to the master's" periodic
assembly, in parallel and for any element, and needs no external package
(dolfinx_mpc is not on every lane). Dofs carrying a Dirichlet condition are
never slaves (at a wall corner both sides carry the same wall value).
Matching is geometric: the slave point x + translation must coincide with a
master point (to ``tol``), so the two boundaries' meshes must match, as gmsh's
periodic meshing and the built-in meshes guarantee.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from .. import _compat as C

if TYPE_CHECKING:
    from .domain import Domain

__all__ = ["PeriodicConstraint"]


def _subspaces(W: Any) -> list[tuple[Any, tuple[Any, np.ndarray]]]:
    """(sub-space, collapsed space) for every scalar component of a (mixed) space."""
    out = []

    def walk(V: Any) -> None:
        n = V.num_sub_spaces
        if n == 0:
            out.append(V)
        else:
            for i in range(n):
                walk(V.sub(i))

    walk(W)
    if out == [W]:  # a scalar space that is not a sub-space: its own collapse
        n = W.dofmap.index_map.size_local + W.dofmap.index_map.num_ghosts
        return [(None, (W, np.arange(n, dtype=np.int32)))]
    return [(S, C.collapse(S)) for S in out]


class PeriodicConstraint:
    """u(slave point) = u(slave point + translation), for all components of W.

    Args:
        domain: the :class:`~granular_fem.fem.domain.Domain`.
        W: the function space of the unknown (mixed or not).
        slave: name of the slave boundary (its dofs are eliminated).
        master: name of the master boundary.
        translation: vector from a slave point to its master point.
        bcs: Dirichlet conditions (their dofs are never slaves).
        tol: matching tolerance on coordinates (m).
    """

    def __init__(
        self,
        domain: Domain,
        W: Any,
        slave: str,
        master: str,
        translation: Sequence[float],
        bcs: Sequence[Any] = (),
        tol: float = 1e-8,
    ) -> None:
        comm = domain.comm
        msh = domain.mesh
        self.sides, self.translation = (slave, master), tuple(float(v) for v in translation)
        fdim = msh.topology.dim - 1
        msh.topology.create_connectivity(fdim, msh.topology.dim)
        t = np.zeros(3)
        t[: len(translation)] = translation
        im = W.dofmap.index_map
        bs = W.dofmap.index_map_bs
        n_owned = im.size_local * bs
        n_local = n_owned + im.num_ghosts * bs
        gstart = im.local_range[0] * bs
        local_to_global = np.arange(n_local, dtype=np.int64)
        ghosts = np.asarray(im.ghosts, dtype=np.int64)
        if bs == 1:
            local_to_global[n_owned:] = ghosts
        else:
            local_to_global[n_owned:] = (ghosts[:, None] * bs + np.arange(bs)).reshape(-1)
        local_to_global[:n_owned] += gstart

        constrained = np.zeros(n_local, dtype=bool)
        for bc in bcs:
            dofs, _ = bc.dof_indices()
            constrained[np.asarray(dofs)] = True

        slave_facets = domain.facets(slave)
        master_facets = domain.facets(master)
        slaves, slave_keys, masters, master_keys = [], [], [], []
        for comp, (S, (Vc, cmap)) in enumerate(_subspaces(W)):
            cmap = np.asarray(cmap)
            X = Vc.tabulate_dof_coordinates()
            if S is None:
                s_dofs = fem.locate_dofs_topological(Vc, fdim, slave_facets)
                m_dofs = fem.locate_dofs_topological(Vc, fdim, master_facets)
            else:
                s_dofs = fem.locate_dofs_topological((S, Vc), fdim, slave_facets)[1]
                m_dofs = fem.locate_dofs_topological((S, Vc), fdim, master_facets)[1]
            s_w, m_w = cmap[s_dofs], cmap[m_dofs]
            keep = (s_w < n_owned) & ~constrained[s_w]
            slaves.append(s_w[keep])
            slave_keys.append(np.column_stack([np.full(keep.sum(), comp), X[s_dofs[keep]] + t]))
            keep = m_w < n_owned
            masters.append(m_w[keep])
            master_keys.append(np.column_stack([np.full(keep.sum(), comp), X[m_dofs[keep]]]))
        slaves = np.concatenate(slaves).astype(np.int64)
        slave_keys = np.concatenate(slave_keys)
        masters = np.concatenate(masters).astype(np.int64)
        master_keys = np.concatenate(master_keys)

        # every rank learns every master (boundary-sized): its key and whether it is constrained
        table = np.concatenate(comm.allgather(np.column_stack([master_keys, constrained[masters]])))
        scale = 1.0 / tol

        def key(rows: np.ndarray) -> list[tuple[int, ...]]:
            return [tuple(r) for r in np.round(rows * np.array([1.0, scale, scale, scale])).astype(np.int64)]

        lookup = {k: i for i, k in enumerate(key(table[:, :4]))}
        hits = np.empty(len(slaves), dtype=np.int64)
        error = ""
        for i, k in enumerate(key(slave_keys)):
            hit = lookup.get(k)
            if hit is None:
                error = (
                    f"periodic boundary {slave!r} -> {master!r}: no master dof at "
                    f"{slave_keys[i, 1:]} (component {int(slave_keys[i, 0])}); the two boundaries' "
                    "meshes must match under the translation"
                )
                break
            hits[i] = hit
        # every rank raises if any rank found no match (no rank is left waiting)
        errors = [e for e in comm.allgather(error) if e]
        if errors:
            raise ValueError(errors[0])
        # a master with a Dirichlet value (a wall corner) leaves its slave independent
        keep = table[hits, 4] == 0
        slaves, hits = slaves[keep], hits[keep]

        # reduced numbering: the owned non-slave dofs, in order, rank by rank
        is_slave = np.zeros(n_owned, dtype=bool)
        is_slave[slaves] = True
        n_red = int(n_owned - is_slave.sum())
        red_start = comm.exscan(n_red) or 0
        red_of_local = np.full(n_owned, -1, dtype=np.int64)
        red_of_local[~is_slave] = red_start + np.arange(n_red)
        self.nonslave_local = np.flatnonzero(~is_slave).astype(np.int32)
        if np.any(is_slave[masters]):
            raise ValueError(f"periodic boundary {slave!r} -> {master!r}: a dof is both master and slave")
        master_red = np.concatenate(comm.allgather(red_of_local[masters]))
        slave_cols = master_red[hits]

        cols = red_of_local.copy()
        cols[slaves] = slave_cols
        N_full = comm.allreduce(n_owned, op=MPI.SUM)
        N_red = comm.allreduce(n_red, op=MPI.SUM)
        P = PETSc.Mat().createAIJ(((n_owned, N_full), (n_red, N_red)), nnz=(1, 1), comm=comm)
        rows = np.arange(gstart, gstart + n_owned, dtype=PETSc.IntType)
        for r, c in zip(rows, cols.astype(PETSc.IntType), strict=True):
            P.setValue(r, c, 1.0)
        P.assemble()
        self.P = P
        self.num_slaves = comm.allreduce(len(slaves), op=MPI.SUM)
        if self.num_slaves == 0:
            raise ValueError(f"periodic boundary {slave!r} -> {master!r}: no dof to constrain")

    def reduced_vector(self) -> PETSc.Vec:
        """A vector of the reduced unknowns."""
        return self.P.createVecRight()

    def restrict(self, x_full: PETSc.Vec, x_red: PETSc.Vec) -> None:
        """x_r = the non-slave entries of x (x assumed periodic)."""
        x_red.array[:] = x_full.array_r[self.nonslave_local]

    def prolong(self, x_red: PETSc.Vec, x_full: PETSc.Vec) -> None:
        """X = P x_r, ghosts updated."""
        self.P.mult(x_red, x_full)
        x_full.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)

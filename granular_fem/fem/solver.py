"""PETSc SNES for every nonlinear solve: residual and Jacobian assembled by dolfinx.

One options prefix per problem; a default options dict merged with the
user's; the converged reason checked after every solve. A failed solve raises
:class:`SolveError` (with the reason, the iteration count, the residual and,
for a failed linear solve, its cause: :mod:`granular_fem.fem.linear_failure`);
the callers decide on a documented recovery (continuation in δ, smaller
steps), never a silent pass.
"""

from __future__ import annotations

import itertools
import warnings
import weakref
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from .. import _compat as C
from . import forms
from .krylov import JacobianFromP, near_nullspace
from .linear_failure import (
    MUMPS_WORKSPACE_ERRORS,
    linear_failure,
    mumps_infog,
    reason_name,
    workspace_grown,
)

if TYPE_CHECKING:
    from ..n1_stress import AnyStressLaw
    from .periodic import PeriodicConstraint

__all__ = [
    "SolveError",
    "NonlinearSolver",
    "DIRECT_OPTIONS",
    "ITERATIVE_OPTIONS",
    "IterativeSetup",
    "iterative_setup",
    "rigid_body_modes",
    "parse_petsc_options",
    "reason_name",
]

#: Newton with backtracking line search, MUMPS LU: the default for small problems.
DIRECT_OPTIONS: dict[str, object] = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "snes_rtol": 1e-9,
    "snes_atol": 1e-10,
    "snes_stol": 0.0,
    "snes_max_it": 40,
    "ksp_type": "preonly",
    "pc_type": "lu",
    "pc_factor_mat_solver_type": "mumps",
    "mat_mumps_icntl_14": 100,
}

#: Krylov with a Schur-complement block preconditioner: smoothed-aggregation AMG
#: on the node-blocked velocity block with the rigid-body modes as near null
#: space (iterative_setup), the viscosity-scaled pressure mass matrix for the
#: Schur complement (the preconditioning matrix's pressure block). On the AMG
#: levels Chebyshev(4)/Jacobi: SOR breaks down with the rotations in the near
#: null space (an aggregate of one Dirichlet node cannot carry 6 modes, its
#: coarse rows are zero and SOR's block inverse hits a zero pivot; Jacobi takes 1
#: there); 4 Chebyshev sweeps and a drop threshold of 0.02 on the aggregation graph
#: (aggregates then follow the tangent's strong couplings) cut the iterations and their
#: growth with the mesh. Aggregation on the squared graph on every level (square_graph
#: 10): with six modes per aggregate the Galerkin coarse operators of the smoothed
#: prolongator grow dense when the coarsening is slow, and their set-up (every Newton
#: step) was 60 % of the solve at 1e5 unknowns and grew faster than the mesh; the
#: aggressive coarsening cuts it 4x at about the same iteration count. The restart of
#: 100 bounds the Krylov memory (2 x 100 vectors for FGMRES) at 1e6 unknowns. Newton's
#: relative tolerance is tighter than the direct solver's: from rest ‖F₀‖ ∝ 1/δ, and
#: 1e-9 of it leaves velocity errors (~1e-8) that the fabric fixed point amplifies
#: instead of damping (absolute tolerance 1e-10 decides). Measurements:
#: docs/steady_3d_scaling.md.
ITERATIVE_OPTIONS: dict[str, object] = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "snes_rtol": 1e-12,
    "snes_atol": 1e-10,
    "snes_stol": 0.0,
    "snes_max_it": 40,
    "ksp_type": "fgmres",
    "ksp_rtol": 1e-7,
    "ksp_atol": 1e-14,
    "ksp_max_it": 1000,
    "ksp_gmres_restart": 100,
    "pc_type": "fieldsplit",
    "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "upper",
    "pc_fieldsplit_schur_precondition": "a11",
    "fieldsplit_u_ksp_type": "preonly",
    "fieldsplit_u_pc_type": "gamg",
    "fieldsplit_u_pc_gamg_esteig_ksp_type": "cg",
    "fieldsplit_u_pc_gamg_threshold": 0.02,
    "fieldsplit_u_pc_gamg_square_graph": 10,
    "fieldsplit_u_mg_levels_ksp_type": "chebyshev",
    "fieldsplit_u_mg_levels_ksp_max_it": 4,
    "fieldsplit_u_mg_levels_pc_type": "jacobi",
    "fieldsplit_p_ksp_type": "preonly",
    "fieldsplit_p_pc_type": "jacobi",
}


@dataclass(frozen=True)
class IterativeSetup:
    """What the iterative linear solver needs beside the residual: one per problem.

    Attributes:
        P: the preconditioning bilinear form (the Jacobian with -M_p/η_eff as
            its pressure block).
        fieldsplit: {"u": velocity dofs, "p": pressure dofs}, owned, in global
            numbering of the mixed space, sorted; the velocity dofs are
            node-blocked (a node's d components consecutive).
        block_size: d, the velocity block size.
        near_nullspace: the rigid-body modes of the velocity block at its dofs,
            (len(fieldsplit["u"]), d(d+1)/2): the near null space of its AMG.
        petsc_options: the PETSc options of the iterative solver (without prefix).
    """

    P: ufl.Form
    fieldsplit: dict[str, np.ndarray]
    block_size: int
    near_nullspace: np.ndarray
    petsc_options: dict[str, object]


def rigid_body_modes(X: np.ndarray, component: np.ndarray) -> np.ndarray:
    """The rigid-body modes (d translations, d(d-1)/2 rotations) at vector dofs.

    Row i is the value of each mode at a dof of component ``component[i]`` at
    the point ``X[i]`` (d columns): the translations e_k and the rotations
    x ↦ x_a e_b - x_b e_a (2-D: 3 modes, 3-D: 6). They span the kernel of
    v ↦ sym grad v, so of any operator of the stress's D: the near null
    space smoothed-aggregation AMG interpolates exactly. Not orthonormal.
    """
    n, d = X.shape
    pairs = [(0, 1)] if d == 2 else [(0, 1), (1, 2), (2, 0)]
    modes = np.zeros((n, d + len(pairs)))
    modes[np.arange(n), component] = 1.0
    for j, (a, b) in enumerate(pairs):
        modes[:, d + j] = np.where(component == b, X[:, a], 0.0) - np.where(component == a, X[:, b], 0.0)
    return modes


def _velocity_dofs(W: fem.FunctionSpace) -> tuple[np.ndarray, int, np.ndarray]:
    """The owned velocity dofs of a mixed space (global, sorted, node-blocked), d, and their modes.

    PCFIELDSPLIT needs sorted split ISs; the mixed dofmap numbers a node's d
    velocity components consecutively, so the sorted dofs are node-blocked:
    the collapsed space's nodes in the order of their first dof.
    """
    V, vmap = C.collapse(W.sub(0))
    bs = V.dofmap.index_map_bs
    n_own = V.dofmap.index_map.size_local
    nodes = np.asarray(vmap, dtype=np.int64)[: n_own * bs].reshape(n_own, bs)
    im, bs_w = W.dofmap.index_map, W.dofmap.index_map_bs
    if np.any(nodes >= im.size_local * bs_w):
        raise RuntimeError("iterative_setup: an owned velocity dof is a ghost of the mixed space")
    order = np.argsort(nodes[:, 0], kind="stable")
    nodes = nodes[order]
    if not np.all(np.diff(nodes, axis=1) == 1):
        raise RuntimeError(
            "iterative_setup: the mixed dofmap does not number a node's velocity components "
            "consecutively; the velocity block cannot be node-blocked"
        )
    X = V.tabulate_dof_coordinates()[:n_own, :bs][order]
    # centred coordinates: the rotations then stay orthogonal to the translations' span
    comm = W.mesh.comm
    total = comm.allreduce(np.array([*X.sum(axis=0), len(X)]), op=MPI.SUM)
    X = X - total[:bs] / max(total[bs], 1)
    modes = rigid_body_modes(np.repeat(X, bs, axis=0), np.tile(np.arange(bs), n_own))
    return nodes.ravel() + im.local_range[0] * bs_w, bs, modes


def _pressure_dofs(W: fem.FunctionSpace) -> np.ndarray:
    _, pmap = C.collapse(W.sub(1))
    pmap = np.asarray(pmap, dtype=np.int64)
    im, bs_w = W.dofmap.index_map, W.dofmap.index_map_bs
    return np.sort(pmap[pmap < im.size_local * bs_w]) + im.local_range[0] * bs_w


def iterative_setup(
    W: fem.FunctionSpace,
    F: ufl.Form,
    w: fem.Function,
    delta: fem.Constant,
    p_min: fem.Constant,
    law: AnyStressLaw,
    dx: ufl.Measure,
) -> IterativeSetup:
    """The block preconditioner of the iterative solver for a velocity-pressure problem.

    The preconditioning matrix is

        P = [[J_uu, J_up], [J_pu, -M_p/η_eff]],  η_eff = c p₊ μ_s φ / (2 |D|_δ),

    the Jacobian itself (its velocity block the consistent tangent: a Picard
    operator preconditions the tangent's soft modes along N poorly) with the
    Schur complement S = -B J_uu⁻¹ Bᵀ approximated by the viscosity-scaled
    pressure mass matrix, with S's (negative) sign. The velocity block is solved
    by smoothed-aggregation AMG that sees the vector structure: the velocity
    split is node-blocked (block size d) and the rigid-body modes are its near
    null space. Steady and transient problems call this alike (for a transient
    F, J_uu includes the mass term); pass the result to
    :class:`NonlinearSolver` as ``iterative``. Measurements:
    docs/steady_3d_scaling.md.

    Args:
        W: the mixed (velocity, pressure) space.
        F: the residual form.
        w: the mixed unknown.
        delta: δ, the rate regularisation (a Constant).
        p_min: the pressure floor of the law (a Constant).
        law: the stress law (its c, φ and μ_s scale η_eff).
        dx: the volume measure of the residual.
    """
    v, p = ufl.split(w)
    _, q = ufl.TestFunctions(W)
    _, dp = ufl.TrialFunctions(W)
    Dv = ufl.sym(ufl.grad(v))
    Dd = ufl.sqrt(ufl.inner(Dv, Dv) + delta**2)
    eta_eff = law.c * forms.positive_pressure(p, p_min) * law.friction.mu_s * law.phi / (2 * Dd)
    P = ufl.derivative(F, w) - (1.0 / eta_eff) * dp * q * dx
    u_dofs, bs, modes = _velocity_dofs(W)
    return IterativeSetup(P, {"u": u_dofs, "p": _pressure_dofs(W)}, bs, modes, dict(ITERATIVE_OPTIONS))


def parse_petsc_options(words: Iterable[object]) -> dict[str, str]:
    """PETSc options from command-line words ``key=value`` (or ``key`` for a flag).

    For a script's repeatable ``--petsc-option`` argument, passed on as
    ``SolverOptions(petsc_options=...)``: the keys are PETSc's option names
    without the leading dash and without the problem's prefix, e.g.
    ``ksp_rtol=1e-8`` or ``fieldsplit_u_pc_gamg_threshold=0.05``.
    """
    out = {}
    for word in words:
        key, _, value = str(word).lstrip("-").partition("=")
        if not key:
            raise ValueError(f"PETSc option {word!r}: write key=value, e.g. ksp_rtol=1e-8")
        out[key] = value
    return out


_counter = itertools.count()

#: The largest ICNTL(14) (%) the automatic workspace growth goes to (doubling from the option's value).
MUMPS_WORKSPACE_MAX = 3200


class SolveError(RuntimeError):
    """A nonlinear solve that did not converge (or produced NaN).

    Attributes:
        reason: PETSc's converged reason (negative).
        iterations: Newton iterations taken.
        residual: the last residual norm.
    """

    def __init__(
        self, message: str, reason: int = 0, iterations: int = 0, residual: float = float("nan")
    ) -> None:
        super().__init__(message)
        self.reason = reason
        self.iterations = iterations
        self.residual = residual


def _weak_callback(owner: object, name: str) -> Callable[..., Any]:
    """A PETSc callback calling ``owner.name`` through a weak reference to ``owner``."""
    ref = weakref.ref(owner)

    def call(*args: Any) -> Any:
        obj = ref()
        if obj is None:
            raise RuntimeError(f"NonlinearSolver.{name}: the solver was garbage-collected")
        return getattr(obj, name)(*args)

    return call


class NonlinearSolver:
    """Newton (PETSc SNES) for F(u; v) = 0 with Dirichlet conditions.

    The Jacobian is ``ufl.derivative(F, u)`` unless given. A preconditioning
    form ``P`` (e.g. the Schur-complement preconditioner) may be supplied; it
    is assembled beside the Jacobian.

    Args:
        F: residual form (UFL), linear in the test function.
        u: the unknown Function, updated in place by :meth:`solve`.
        bcs: Dirichlet boundary conditions.
        J: Jacobian form; default ``ufl.derivative(F, u)``.
        P: optional preconditioning bilinear form.
        prefix: PETSc options prefix (unique per problem).
        options: PETSc options merged over ``DIRECT_OPTIONS``.
        fieldsplit: optional {name: owned dofs in global numbering} for PC
            fieldsplit (names "u" and "p" for the Stokes split).
        constraint: optional :class:`~granular_fem.fem.periodic.PeriodicConstraint`;
            Newton then runs on the reduced unknowns (F_r = Pᵀ F, J_r = Pᵀ J P,
            and P_r = Pᵀ P P for a preconditioning form).
        iterative: the iterative linear solver's set-up (:func:`iterative_setup`):
            its preconditioning form and its splits, the velocity split with its
            block size and its rigid-body modes as near null space.
    """

    def __init__(
        self,
        F: ufl.Form,
        u: fem.Function,
        bcs: list,
        J: ufl.Form | None = None,
        P: ufl.Form | None = None,
        prefix: str | None = None,
        options: Mapping[str, object] | None = None,
        fieldsplit: Mapping[str, np.ndarray] | None = None,
        constraint: PeriodicConstraint | None = None,
        iterative: IterativeSetup | None = None,
    ) -> None:
        # the iterative set-up's own P is J plus a pressure block: J is then applied from P
        self._jacobian_from_p: JacobianFromP | None = None
        shell = iterative is not None and P is None and J is None
        if iterative is not None:
            P = iterative.P if P is None else P
            fieldsplit = iterative.fieldsplit
        self.u = u
        self.bcs = list(bcs)
        self._F = C.form(F)
        self._J = C.form(ufl.derivative(F, u) if J is None else J)
        self._P = C.form(P) if P is not None else None
        comm = u.function_space.mesh.comm
        self.prefix = prefix or f"granular_fem_{next(_counter)}_"
        self.options = dict(DIRECT_OPTIONS)
        self.options.update(options or {})

        self.b = C.petsc_vec(u).duplicate()
        self.Pmat = C.create_matrix(self._P) if self._P is not None else None
        self.A = None if shell else C.create_matrix(self._J)
        self.x = C.petsc_vec(u).duplicate()
        self.constraint = constraint
        self.Pmat_red = None
        if constraint is not None:
            self.b_red = constraint.reduced_vector()
            self.x_red = constraint.reduced_vector()
            if self.Pmat is not None:
                C.assemble_matrix(self.Pmat, self._P, self.bcs)
                self.Pmat_red = self.Pmat.ptap(constraint.P)
            if self.A is not None:
                C.assemble_matrix(self.A, self._J, self.bcs)
                self.A_red = self.A.ptap(constraint.P)
        if shell:
            assert self.Pmat is not None  # the iterative set-up's P
            self._jacobian_from_p = JacobianFromP(self.Pmat if constraint is None else self.Pmat_red)
            if constraint is None:
                self.A = self._jacobian_from_p.shell(comm)
            else:
                self.A_red = self._jacobian_from_p.shell(comm)

        snes = PETSc.SNES().create(comm)
        snes.setOptionsPrefix(self.prefix)
        self._set_options()
        # the SNES keeps its callbacks alive; they reach this solver through a weak
        # reference, or solver and SNES would keep each other (and the mesh, the spaces
        # and their MPI communicators) alive forever: a leak per problem, which in one
        # long process exhausted MPICH's 2048 communicators
        if constraint is None:
            snes.setFunction(_weak_callback(self, "_residual"), self.b)
            snes.setJacobian(
                _weak_callback(self, "_jacobian"), self.A, self.Pmat if self.Pmat is not None else self.A
            )
        else:
            snes.setFunction(_weak_callback(self, "_residual_reduced"), self.b_red)
            snes.setJacobian(
                _weak_callback(self, "_jacobian_reduced"),
                self.A_red,
                self.Pmat_red if self.Pmat_red is not None else self.A_red,
            )
        self.near_nullspace = None
        self.split_is: dict[str, PETSc.IS] = {}
        if fieldsplit:
            pc = snes.getKSP().getPC()
            pc.setType("fieldsplit")
            self.split_is = dict(self._split_is(fieldsplit, iterative, comm))
            pc.setFieldSplitIS(*self.split_is.items())
            if self._jacobian_from_p is not None:
                self._jacobian_from_p.is_p = self.split_is["p"]
        snes.setFromOptions()
        self._clear_options()
        self.snes = snes
        self.history: list[float] = []
        self._workspace_warned = False
        snes.setMonitor(_weak_callback(self, "_monitor"))

    def _monitor(self, snes: PETSc.SNES, it: int, norm: float) -> None:
        self.history.append(float(norm))

    def _update_u(self, x: PETSc.Vec) -> None:
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(C.petsc_vec(self.u))
        self.u.x.scatter_forward()

    def _residual(self, snes: PETSc.SNES, x: PETSc.Vec, b: PETSc.Vec) -> None:
        self._update_u(x)
        C.assemble_vector(b, self._F)
        C.apply_lifting(b, [self._J], [self.bcs], x0=[x], alpha=-1.0)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        C.set_bc(b, self.bcs, x, -1.0)

    def _jacobian(self, snes: PETSc.SNES, x: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
        if self._jacobian_from_p is None:
            C.assemble_matrix(self.A, self._J, self.bcs)
        if self.Pmat is not None:
            C.assemble_matrix(self.Pmat, self._P, self.bcs)
        if self._jacobian_from_p is not None:
            self._jacobian_from_p.update()

    def _residual_reduced(self, snes: PETSc.SNES, x_red: PETSc.Vec, b_red: PETSc.Vec) -> None:
        assert self.constraint is not None  # the reduced callbacks are set only with a constraint
        self.constraint.prolong(x_red, self.x)
        self._residual(snes, self.x, self.b)
        self.constraint.P.multTranspose(self.b, b_red)

    def _jacobian_reduced(self, snes: PETSc.SNES, x_red: PETSc.Vec, A: PETSc.Mat, P: PETSc.Mat) -> None:
        assert self.constraint is not None  # the reduced callbacks are set only with a constraint
        if self.A is not None and self._jacobian_from_p is None:
            C.assemble_matrix(self.A, self._J, self.bcs)
            self.A.ptap(self.constraint.P, result=self.A_red)
        if self.Pmat is not None:
            C.assemble_matrix(self.Pmat, self._P, self.bcs)
            self.Pmat.ptap(self.constraint.P, result=self.Pmat_red)
        if self._jacobian_from_p is not None:
            self._jacobian_from_p.update()

    def _split_is(
        self, fieldsplit: Mapping[str, np.ndarray], iterative: IterativeSetup | None, comm: MPI.Comm
    ) -> list[tuple[str, PETSc.IS]]:
        """The split ISs (reduced numbering under a constraint); the velocity IS blocked, with its modes.

        PCFIELDSPLIT queries each split IS for "nearnullspace" and attaches it to
        the sub-matrix it extracts (on every rebuild), where GAMG finds it.
        """
        keep, red = {}, {}
        for name, dofs in fieldsplit.items():
            dofs = np.asarray(dofs, dtype=np.int64)
            if self.constraint is None:
                keep[name], red[name] = np.ones(len(dofs), dtype=bool), dofs
                continue
            P = self.constraint.P
            red_of_local = np.full(P.getLocalSize()[0], -1, dtype=np.int64)
            nonslave = self.constraint.nonslave_local
            red_of_local[nonslave] = P.getOwnershipRangeColumn()[0] + np.arange(len(nonslave))
            mapped = red_of_local[dofs - P.getOwnershipRange()[0]]
            keep[name], red[name] = mapped >= 0, mapped[mapped >= 0]
        out = []
        for name in fieldsplit:
            is_ = PETSc.IS().createGeneral(red[name].astype(PETSc.IntType), comm=comm)
            if iterative is not None and name == "u":
                bs = iterative.block_size
                # a periodic wall corner may slave some of a node's components only
                kept = keep[name].reshape(-1, bs)
                whole = bool(np.all(kept.all(axis=1) == kept.any(axis=1)))
                if comm.allreduce(whole, op=MPI.LAND):
                    is_.setBlockSize(bs)
                self.near_nullspace = near_nullspace(iterative.near_nullspace[keep[name]], comm)
                is_.compose("nearnullspace", self.near_nullspace)
            out.append((name, is_))
        return out

    @property
    def iterations(self) -> int:
        """Newton iterations of the last solve."""
        return self.snes.getIterationNumber()

    @property
    def linear_iterations(self) -> int:
        """Krylov iterations summed over the last solve."""
        return self.snes.getLinearSolveIterations()

    def _set_options(self) -> None:
        opts = PETSc.Options()
        for key, value in self.options.items():
            opts[self.prefix + key] = value

    def _clear_options(self) -> None:
        # PETSc's options database holds at most 512 entries: a problem's options
        # live there only while it reads them (set-up and solves), so any number
        # of problems can exist in one process
        opts = PETSc.Options()
        for key in self.options:
            opts.delValue(self.prefix + key)

    def solve(self) -> int:
        """Solve from the current ``u``; return Newton iterations or raise SolveError.

        On failure ``u`` is restored to its value before the solve (never left at
        a failed Newton iterate), so a caller can retry from a known state.
        """
        self._set_options()
        try:
            return self._solve()
        finally:
            self._clear_options()

    def _solve(self) -> int:
        start = self.u.x.array.copy()
        grown_from = None
        while True:
            self.history.clear()
            C.petsc_vec(self.u).copy(self.x)
            if self.constraint is None:
                self.snes.solve(None, self.x)
            else:
                self.constraint.restrict(self.x, self.x_red)
                self.snes.solve(None, self.x_red)
                self.constraint.prolong(self.x_red, self.x)
            reason = self.snes.getConvergedReason()
            if reason != PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE:
                break
            grown = self._grow_mumps_workspace()
            if grown is None:
                break
            grown_from = grown if grown_from is None else grown_from
            self._restore(start)
        if grown_from is not None and not self._workspace_warned:
            # said whether or not the retried solve converges: the option has changed for good
            self._workspace_warned = True
            old, code = grown_from
            new = self.options["mat_mumps_icntl_14"]
            warnings.warn(
                workspace_grown(code, old, new),
                RuntimeWarning,
                stacklevel=3,
            )
        its = self.snes.getIterationNumber()
        norm = self.history[-1] if self.history else float("nan")
        if reason <= 0 or not np.isfinite(norm):
            self._restore(start)
            linear = ""
            if reason == PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE:
                linear = linear_failure(self.snes.getKSP(), self.options.get("mat_mumps_icntl_14"))
            raise SolveError(
                f"Newton did not converge ({reason_name(reason)}) after {its} iterations, "
                f"residual {norm:.3e} (options prefix {self.prefix!r}){linear}",
                reason,
                its,
                norm,
            )
        self._update_u(self.x)
        if not np.all(np.isfinite(self.u.x.array)):
            self._restore(start)
            raise SolveError("Newton converged to a non-finite solution", reason, its, norm)
        return its

    def _grow_mumps_workspace(self) -> tuple[int, int] | None:
        """After a MUMPS workspace error, double ICNTL(14) up to the cap: (old value, INFOG(1)), or None.

        The factor is discarded (``PC.reset``) so that the next solve
        re-analyses with the new option; INFOG is the same on every rank, so
        every rank takes the same decision.
        """
        infog = mumps_infog(self.snes.getKSP().getPC())
        if infog is None or infog[0] not in MUMPS_WORKSPACE_ERRORS:
            return None
        old = int(float(str(self.options.get("mat_mumps_icntl_14", 20))))
        if old >= MUMPS_WORKSPACE_MAX:
            return None
        self.options["mat_mumps_icntl_14"] = min(2 * max(old, 20), MUMPS_WORKSPACE_MAX)
        self._set_options()
        pc = self.snes.getKSP().getPC()
        pc.reset()
        pc.setFromOptions()  # newer PETSc reads the MUMPS controls here, not at the next factorization
        return old, infog[0]

    def _restore(self, values: np.ndarray) -> None:
        self.u.x.array[:] = values
        self.u.x.scatter_forward()

    def destroy(self) -> None:
        """Free the PETSc objects."""
        extra = (self.b_red, self.x_red, self.A_red, self.Pmat_red) if self.constraint is not None else ()
        for obj in (self.snes, self.A, self.Pmat, self.b, self.x, *extra):
            if obj is not None:
                obj.destroy()
        if self._jacobian_from_p is not None:
            self._jacobian_from_p.release()

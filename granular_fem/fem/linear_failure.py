"""Why a linear solve failed, in words: PETSc's reason names, MUMPS's error codes and their remedies.

:class:`~granular_fem.fem.solver.NonlinearSolver` appends :func:`linear_failure`
to a :class:`~granular_fem.fem.solver.SolveError` whose Newton stopped at
DIVERGED_LINEAR_SOLVE, so that the message names the cause (MUMPS's INFOG(1)
and INFOG(2), or the KSP's reason) and the remedy. The INFOG codes are those
of the MUMPS users' guide, section "Error diagnostics".
"""

from __future__ import annotations

from petsc4py import PETSc

__all__ = ["MUMPS_WORKSPACE_ERRORS", "linear_failure", "mumps_infog", "reason_name", "workspace_grown"]

_REASONS = {
    getattr(PETSc.SNES.ConvergedReason, k): k
    for k in dir(PETSc.SNES.ConvergedReason)
    if not k.startswith("_") and isinstance(getattr(PETSc.SNES.ConvergedReason, k), int)
}
_KSP_REASONS = {
    getattr(PETSc.KSP.ConvergedReason, k): k
    for k in dir(PETSc.KSP.ConvergedReason)
    if k.startswith(("CONVERGED", "DIVERGED")) and isinstance(getattr(PETSc.KSP.ConvergedReason, k), int)
}

#: MUMPS INFOG(1) codes of a workspace that was too small (MUMPS users' guide, "Error diagnostics"):
#: the remedy is a larger ICNTL(14), the percentage added to the estimated workspace.
MUMPS_WORKSPACE_ERRORS = (-8, -9, -11, -12, -14, -15, -17, -20)
_MUMPS_REMEDIES = {
    -5: "out of memory in the analysis: a coarser mesh, more ranks, or linear_solver='iterative'",
    -6: "the matrix is structurally singular: check that the conditions restrain every rigid motion",
    -7: "out of memory in the analysis: a coarser mesh, more ranks, or linear_solver='iterative'",
    -10: (
        "the Jacobian is numerically singular: check the pressure datum and the rigid motions the "
        "conditions leave free, and that the grains are confined (p > 0: the μ(I) stress vanishes with p)"
    ),
    -13: "out of memory in the factorization: a coarser mesh, more ranks, or linear_solver='iterative'",
}


def reason_name(reason: int) -> str:
    """PETSc's name for a SNES converged reason (e.g. DIVERGED_LINE_SEARCH)."""
    return _REASONS.get(reason, str(reason))


def mumps_infog(pc: PETSc.PC) -> tuple[int, int] | None:
    """MUMPS's INFOG(1), INFOG(2) after the last factorization, or None if the PC is not MUMPS LU."""
    try:
        if pc.getType() not in ("lu", "cholesky") or pc.getFactorSolverType() != "mumps":
            return None
        F = pc.getFactorMatrix()
        return int(F.getMumpsInfog(1)), int(F.getMumpsInfog(2))
    except PETSc.Error:
        return None


def linear_failure(ksp: PETSc.KSP, icntl_14: object) -> str:
    """What made the linear solve fail, and the remedy, for a SolveError message.

    Args:
        ksp: the Newton solver's KSP after the failed solve.
        icntl_14: the MUMPS workspace option (%) the failed factorization ran with.
    """
    kreason = ksp.getConvergedReason()
    text = f"; the linear solver failed: KSP {_KSP_REASONS.get(kreason, kreason)}"
    infog = mumps_infog(ksp.getPC())
    if infog is not None and infog[0] < 0:
        code, extra = infog
        if code in MUMPS_WORKSPACE_ERRORS:
            remedy = (
                f"the workspace is too small even at ICNTL(14) = {icntl_14} %: a coarser mesh, more "
                "ranks, or linear_solver='iterative'"
            )
        else:
            remedy = _MUMPS_REMEDIES.get(code, "see the MUMPS users' guide, section 'Error diagnostics'")
        return f"{text}, MUMPS INFOG(1) = {code}, INFOG(2) = {extra}: {remedy}"
    if kreason == PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT:
        return (
            f"{text} after {ksp.getIterationNumber()} iterations: raise ksp_max_it in petsc_options, or "
            "use linear_solver='direct' on a problem of this size"
        )
    if kreason in (PETSc.KSP.ConvergedReason.DIVERGED_DTOL, PETSc.KSP.ConvergedReason.DIVERGED_NANORINF):
        return f"{text}: the Jacobian has NaN/Inf or the preconditioner diverges; try linear_solver='direct'"
    return text


def workspace_grown(code: int, old: object, new: object) -> str:
    """The warning that MUMPS's workspace option ICNTL(14) was raised (once per solver)."""
    return (
        f"MUMPS's workspace was too small (INFOG(1) = {code}): ICNTL(14) was raised from {old} to "
        f"{new} % and the solve retried; pass petsc_options={{'mat_mumps_icntl_14': {new}}} to "
        "start there"
    )

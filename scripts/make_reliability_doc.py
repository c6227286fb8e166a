"""Regenerate docs/reliability.md: every bad input and fault tried, and what the user sees.

Each case is run for real; the table holds the exception and its message as
the code produces them today.
"""

from __future__ import annotations

import os
import pathlib
import tempfile
import warnings

import numpy as np
from mpi4py import MPI

from granular_fem.fem import NormalStress, SteadyFlow, Traction, Velocity, box, rectangle
from granular_fem.fem.transient import TimeStepping
from granular_fem.friction import ConstantFriction, JopFriction, PowerLawFriction
from granular_fem.scenes.shear_channel import ShearChannel, build_shear_channel
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw


def _channel():
    return build_shear_channel(ShearChannel(ny=2, nx=1), TimeStepping(dt=0.1, t_end=0.2))


def _tension():
    dom = rectangle(MPI.COMM_SELF, 1.0, 1.0, 2, 2)
    law = StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.01)

    def exact(x):
        return np.vstack([x[1], 0 * x[0]])

    p = SteadyFlow(
        dom,
        law,
        [
            Velocity("bottom", (0.0, 0.0)),
            Velocity("left", exact),
            Velocity("right", exact),
            Velocity("top", (1.0,), (0,)),
            Traction("top", (0.0, 0.1)),
        ],
    )
    p.set_initial(velocity=exact, pressure=0.1)
    p.solve()


def _ill_posed():
    cfg = ShearChannel(r_g=0.5, ny=8, nx=1, start="rest", nu_weight="rate")
    build_shear_channel(cfg, TimeStepping(dt=0.05, t_end=1.0)).run()


def _checkpoint(damage, reader=_channel):
    """Save a checkpoint after 2 steps, damage it, load it into a new channel (in a temporary directory)."""
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:
        os.chdir(tmp)  # relative paths: the messages name 'ck', not a random directory
        try:
            flow = _channel()
            flow.step()
            flow.save_checkpoint("step1")
            flow.step()
            flow.save_checkpoint("ck")
            damage(pathlib.Path("ck"))
            reader().load_checkpoint("ck")
        finally:
            os.chdir(here)


def _foreign():
    return build_shear_channel(ShearChannel(ny=2, nx=1, length=0.3), TimeStepping(dt=0.1, t_end=0.2))


def _mix_steps(ck: pathlib.Path) -> None:
    (piece,) = ck.glob("*.rank0.npz")
    (old,) = pathlib.Path("step1").glob("*.rank0.npz")
    piece.write_bytes(old.read_bytes())


def _truncate(ck: pathlib.Path) -> None:
    (piece,) = ck.glob("*.rank0.npz")
    piece.write_bytes(piece.read_bytes()[:1000])


_SIDES = ("bottom", "top", "left", "right")


def _problem(conditions):
    law = StressLaw.isotropic(ConstantFriction(0.4))
    return SteadyFlow(rectangle(MPI.COMM_SELF, 1, 1, 2, 2), law, conditions)


CASES = [
    ("r_g outside (-1, 1)", lambda: GrainShape(1.2)),
    ("r_g NaN", lambda: GrainShape(float("nan"))),
    ("φ < 0", lambda: StressLaw(ConstantFriction(0.4), phi=-1.0)),
    ("η below the exact dissipation bound -3/4", lambda: StressLaw(ConstantFriction(0.4), eta=-0.8)),
    ("δ = 0", lambda: StressLaw(ConstantFriction(0.4), delta=0.0)),
    ("grain size negative", lambda: StressLaw(ConstantFriction(0.4), d_g=-1.0)),
    ("density infinite", lambda: StressLaw(ConstantFriction(0.4), rho_s=float("inf"))),
    ("unknown ν weight", lambda: StressLaw(ConstantFriction(0.4), nu_weight="speed")),
    ("misspelt option", lambda: StressLaw(ConstantFriction(0.4), etaa=-0.2)),
    ("Jop μ_2 < μ_s", lambda: JopFriction(0.5, 0.4, 0.3)),
    ("time step 0", lambda: TimeStepping(dt=0.0, t_end=1.0)),
    ("end time negative", lambda: TimeStepping(dt=0.1, t_end=-1.0)),
    ("unknown BDF scheme", lambda: TimeStepping(dt=0.1, t_end=1.0, scheme="bdf3")),
    ("unknown fabric integrator", lambda: TimeStepping(dt=0.1, t_end=1.0, fabric_method="rk45")),
    ("confining stress negative", lambda: NormalStress("top", -0.1)),
    ("P_wall = 0", lambda: ShearChannel(P_wall=0.0)),
    ("r_g without parameters", lambda: ShearChannel(r_g=0.7)),
    (
        "NaN initial velocity",
        lambda: _channel().set_initial(velocity=lambda x: np.full((2, x.shape[1]), np.nan)),
    ),
    ("NaN initial fabric", lambda: _channel().set_initial(fabric=np.array([[np.nan, 0], [0, 0.5]]))),
    (
        "anisotropic law, no grain shape",
        lambda: SteadyFlow(
            rectangle(MPI.COMM_SELF, 1, 1, 1, 1),
            StressLaw.thesis_2d(ConstantFriction(0.4), 2.0, -0.2),
            [Velocity("bottom", (0.0, 0.0))],
        ),
    ),
    (
        "a 2-D law on a 3-D mesh",
        lambda: SteadyFlow(
            box(MPI.COMM_SELF, (1.0, 1.0, 1.0), (1, 1, 1)),
            StressLaw.thesis_2d(ConstantFriction(0.4), 2.0, -0.2),
            [Velocity("bottom", (0.0, 0.0, 0.0))],
            shape=GrainShape(0.5),
        ),
    ),
    ("boundary name the mesh lacks", lambda: rectangle(MPI.COMM_SELF, 1, 1, 1, 1).require(["inlet"])),
    (
        "no pressure datum (every wall velocity-prescribed)",
        lambda: _problem([Velocity(b, (0.0, 0.0)) for b in _SIDES]),
    ),
    (
        "two velocity conditions on one wall disagree",
        lambda: _problem(
            [Velocity("bottom", (0.0, 0.0)), Velocity("bottom", (1.0,), (0,)), NormalStress("top", 1.0)]
        ),
    ),
    (
        "NaN in a wall velocity",
        lambda: _problem([Velocity("bottom", (float("nan"), 0.0)), NormalStress("top", 1.0)]),
    ),
    (
        "velocity component out of range",
        lambda: _problem([Velocity("bottom", (1.0,), components=(5,)), NormalStress("top", 1.0)]),
    ),
    (
        "initial fabric with trace 2",
        lambda: _channel().set_initial(fabric=[[1.0, 0.0], [0.0, 1.0]]),
    ),
    ("steady state with the grains in tension", _tension),
    ("the thesis's rate weight from rest (ill-posed)", _ill_posed),
    ("no checkpoint at the path", lambda: _channel().load_checkpoint("no-such-checkpoint")),
    ("checkpoint pieces from different saves", lambda: _checkpoint(_mix_steps)),
    ("checkpoint piece truncated", lambda: _checkpoint(_truncate)),
    ("checkpoint pieces without manifest", lambda: _checkpoint(lambda ck: (ck / "manifest.json").unlink())),
    ("checkpoint of another mesh (same counts)", lambda: _checkpoint(lambda ck: None, _foreign)),
]


def main() -> None:
    rows = []
    for name, case in CASES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                case()
                rows.append((name, "(none)", "NOT REFUSED"))
            except Exception as exc:  # the point: record what the user sees
                msg = str(exc).replace("|", "\\|").replace("\n", " ")
                rows.append((name, type(exc).__name__, msg[:400]))
    out = pathlib.Path(__file__).resolve().parents[1] / "docs" / "reliability.md"
    lines = [
        "# Reliability: bad input and faults, and what the user sees",
        "",
        "Generated by `scripts/make_reliability_doc.py`, which runs every case below for real.",
        "Each is refused before any expensive work (or, for the last rows, the failed or",
        "ill-posed solve is rejected with its cause); the tests in `tests/test_reliability.py`,",
        "`tests/test_restart.py`, `tests/test_restart_processes.py`, `tests/test_periodic.py`,",
        "`tests/test_meshes.py` and `tests/test_transient_channel.py` assert them.",
        "",
        "| input or fault | exception | message |",
        "|---|---|---|",
    ]
    lines += [f"| {a} | `{b}` | {c} |" for a, b, c in rows]
    lines += [
        "",
        "## Faults during a run",
        "",
        "| fault | what happens | test |",
        "|---|---|---|",
        "| Newton diverges or stalls in a time step | the step is retried with Δt/2, at most `max_halvings` (6) times, then `TransientError` names the time, the last Δt and PETSc's reason | `test_transient_channel.py` (rate weight) |",
        "| Newton fails in a steady solve | continuation in δ from 10⁴ δ down to δ (factor 10), then a `SolveError` naming both failures | `test_steady_bagnold.py::test_delta_continuation_rescues_a_failed_direct_solve` (from rest at δ = 1e-8: direct fails, continuation 1e-4 → 1e-8 succeeds) |",
        "| a fabric step leaves the PSD cone or tr A ≠ 1 | `FabricStepError`; the transient step is retried smaller | `test_fabric.py` |",
        "| non-finite values in an output field | `FloatingPointError`, nothing is written | `fem/output.py` |",
        "| the law is ill-posed for the state (dτ/dγ̇ < 0) | `IllPosedError` at the first such step; with `on_ill_posed='warn'` a warning, and the run stops when grid-scale growth follows (roughness > 1e-3 and 100x its start) | `test_transient_channel.py` |",
        "| the run is killed (SIGKILL) | the XDMF file holds every step written before the kill, also when it lands inside a write (a step's own HDF5 file is written and closed before the index, replaced atomically, names it) | `test_reliability.py::test_a_killed_run_keeps_every_finished_step`, `test_xdmf_series.py::test_a_kill_during_a_write_leaves_a_readable_series` |",
        "| restart | `save_checkpoint` / `load_checkpoint` (`granular_fem.fem.checkpoint`): a checkpoint is a directory with one piece per rank, each cell's dof values keyed by the cell's input index (independent of the partition and of dolfinx's dof layout, which differs between launches), and a manifest (step, time, rank count, mesh fingerprint, size and SHA-256 of every piece) written last by an atomic rename. A restart in a new process, on the same or on another number of ranks (every rank reads every piece), continues to the uninterrupted answer to 1e-12 (4e-16 measured between partitions) | `test_restart.py`, `test_restart_processes.py` (serial; 2 ranks; 2 ranks restarted on 1) |",
        "| a run killed while it writes a checkpoint | killed between the ranks' writes, during a piece or during the manifest: the previous checkpoint stays complete (its files are deleted only after the new manifest is in place) and a restart in a new process continues from it to the uninterrupted answer | `test_restart_processes.py` (kills injected by `GRANULAR_FEM_CHECKPOINT_FAULT`) |",
        "| a checkpoint that is not whole or not this problem's | pieces from different saves, a truncated or missing piece, pieces without a manifest, another mesh (counts or coordinates), another dof order within cells, other fields: `CheckpointError` (`CheckpointNotFoundError`, a `FileNotFoundError`, where there is no manifest) names the cause on every rank before any value is loaded (messages in the table above) | `test_restart.py` |",
        "| an exception on one MPI rank | a script that calls `granular_fem.fem.abort_on_error()` (every demo does) prints the failing rank's traceback once and aborts every rank; importing the package changes no excepthook, and `python -m mpi4py` alone hangs on Debian 12 (petsc4py finalises PETSc, collectively, before mpi4py aborts) | `test_reliability.py::test_an_exception_on_one_rank_aborts_all_ranks` |",
        "| output written on 2 ranks | equals the serial output (values sorted by position, to 1e-10) while the flow is resolved; after grid-scale growth (a run's `events`, docs/stability.md 9d) the two partitions' round-off differences grow with the unstable mode (4e-7 and 3.6e-5 were measured in two channel cases), so such runs agree only as far as the growth allows, and their values are flagged as mesh-dependent anyway | `test_reliability.py::test_output_written_in_parallel_equals_serial_output` |",
        "| periodic boundaries that do not match | `ValueError` on every rank, no hang | `test_periodic.py` |",
        "| negative dissipation density | reported every step with its minimum and location (`StepInfo.min_dissipation`, `min_dissipation_at`) | `test_transient_channel.py` |",
    ]
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

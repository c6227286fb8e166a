"""Race against the peers: the isotropic Bagnold layer in granular_fem, Basilisk and OpenFOAM.

The case is Basilisk's own Bagnold test (``sandbox/M1EMN/Exemples/bagnold_periodic.c``):
a layer of depth h on a slope θ, no slip at the base, a stress-free surface, the
isotropic μ(I) law μ(I) = μ_s + Δμ I/(I_0 + I) (Jop et al. 2006, Nature 441 727) with
θ = 0.43, d = 0.04, μ_s = 0.38, Δμ = 0.26, I_0 = 0.3, h = 1, ρ = g = 1. Its steady
state is Bagnold's profile (:class:`BagnoldLayer`), u(h) = 2.06631. Every code
starts from the same velocity, half of the exact profile, and runs to its own
steady-state criterion at several resolutions; each run is a fresh process whose
CPU time (user + system, ``resource.getrusage(RUSAGE_CHILDREN)``) is charged to it.
Reported per run: unknowns, CPU s, the relative error of the surface velocity and
the relative L2 error of the profile against the same analytic reference.

- granular_fem: :class:`granular_fem.fem.SteadyFlow`, Taylor-Hood P2/P1 on a
  0.25 x h strip of 2 x ny crossed cells, the exact traction on the sides (so the
  1-D profile is the exact 2-D solution), Newton with δ = 1e-4 1/s; the CPU of
  the solve alone (mesh, forms, Newton) is reported beside the process CPU, which
  also holds the Python and dolfinx start-up (about 2 s here).
- Basilisk: the user's copy (``--basilisk SRC``, default ``$BASILISK``; the case
  file ``--basilisk-case``). qcc is built with Basilisk's own makefiles if absent
  (``make -C ast && make qcc``); the case file is compiled unchanged except for
  three edits made in a temporary copy: the grid size N, its profile-output level
  and the start u = Ub(y)/2 in place of u = Ub(y) (the shipped start is the
  answer). Its surface velocity is the case's own diagnostic (u at y = 0.999, the
  top cell's value through its zero-gradient condition); its profile error is taken
  at the cell centres of its profile file.
- OpenFOAM: μ(I) needs a compiled viscosity library (OpenFOAM-muI, ``wmake
  libso``); the benchmark looks for wmake and OpenFOAM's headers and reports what
  is missing (docs/peers.md, "OpenFOAM").

    nice -n 10 .venv/bin/python benchmarks/peers.py --basilisk ~/basilisk/src \\
        --basilisk-case ~/basilisk-wiki/sandbox/M1EMN/Exemples/bagnold_periodic.c
    .venv/bin/python benchmarks/peers.py --quick          # two resolutions per code

Writes results/benchmarks/peers.json and docs/figures/peers.png; docs/peers.md
quotes them. A peer that is absent is skipped with the reason, in the output and
in the JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "benchmarks"
FIGURES = ROOT / "docs" / "figures"

GRANULAR_NY = (4, 8, 16, 32, 64, 128)
BASILISK_N = (8, 16, 32, 64, 128)
QUICK_GRANULAR_NY = (4, 8)
QUICK_BASILISK_N = (8, 16)
OPENFOAM_N = (8, 16, 32, 64, 128, 256, 512)
QUICK_OPENFOAM_N = (8, 16)
BAGNOLD_CASE = Path("basilisk-wiki/sandbox/M1EMN/Exemples/bagnold_periodic.c")


@dataclass(frozen=True)
class BagnoldLayer:
    """Steady isotropic μ(I) flow down a slope: Bagnold's profile (GDR MiDi 2004, Eur. Phys. J. E 14 341).

    With p = ρ g cos θ (h - y) and τ = ρ g sin θ (h - y), τ = μ(I) p fixes
    μ(I_θ) = tan θ, so I_θ = I_0 (tan θ - μ_s)/(μ_s + Δμ - tan θ) through the
    layer, and du/dy = (I_θ/d) sqrt(g cos θ (h - y)) integrates to

        u(y) = (2/3) (I_θ/d) sqrt(g cos θ) [h^{3/2} - (h - y)^{3/2}].

    Attributes:
        theta: slope (rad).
        d: grain diameter (m).
        mu_s: static friction coefficient.
        delta_mu: μ_2 - μ_s.
        I_0: inertial-number scale.
        h: layer depth (m).
        g: gravity (m/s²).
    """

    theta: float = 0.43
    d: float = 0.04
    mu_s: float = 0.38
    delta_mu: float = 0.26
    I_0: float = 0.3
    h: float = 1.0
    g: float = 1.0

    def __post_init__(self) -> None:
        if not self.mu_s < math.tan(self.theta) < self.mu_s + self.delta_mu:
            raise ValueError("BagnoldLayer: a steady flow needs mu_s < tan(theta) < mu_s + delta_mu")

    @property
    def I_theta(self) -> float:
        """The uniform inertial number I_θ (μ(I_θ) = tan θ)."""
        t = math.tan(self.theta)
        return self.I_0 * (t - self.mu_s) / (self.mu_s + self.delta_mu - t)

    def u(self, y, xp=np):
        """u(y); ``xp`` is numpy or ufl (depth clipped at 0 for numpy: nodes may lie 1e-16 above h)."""
        depth = np.maximum(self.h - np.asarray(y, dtype=float), 0.0) if xp is np else self.h - y
        return (
            2.0
            / 3.0
            * self.I_theta
            / self.d
            * math.sqrt(self.g * math.cos(self.theta))
            * (self.h**1.5 - depth**1.5)
        )

    @property
    def u_surface(self) -> float:
        """u(h) (2.06631 m/s for the defaults, Basilisk's check value)."""
        return float(self.u(self.h))


LAYER = BagnoldLayer()


# -- granular_fem -------------------------------------------------------------------------


def granular_run(ny: int, delta: float = 1e-4) -> dict:
    """Solve the layer with granular_fem on 2 x ny cells (run in a worker process); errors and solve CPU."""
    c0 = time.process_time()
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    from granular_fem import _compat as C
    from granular_fem.fem import SolverOptions, SteadyFlow, Traction, Velocity, rectangle
    from granular_fem.friction import JopFriction
    from granular_fem.stress import StressLaw

    c_import = time.process_time() - c0
    L = LAYER
    dom = rectangle(MPI.COMM_SELF, 0.25, L.h, 2, ny)
    law = StressLaw.isotropic(
        JopFriction(L.mu_s, L.mu_s + L.delta_mu, L.I_0), d_g=L.d, rho_s=1.0, delta=delta
    )
    pg = L.g * math.cos(L.theta)
    tan = math.tan(L.theta)

    def side(sign: float):
        return lambda x: ufl.as_vector([-sign * pg * (L.h - x[1]), sign * tan * pg * (L.h - x[1])])

    problem = SteadyFlow(
        dom,
        law,
        [Velocity("bottom", (0.0, 0.0)), Traction("right", side(1.0)), Traction("left", side(-1.0))],
        body_force=(L.g * math.sin(L.theta), -pg),
        density=1.0,
        options=SolverOptions(p_min=1e-8),
    )
    problem.set_initial(velocity=lambda x: np.vstack([0.5 * L.u(x[1]), 0.0 * x[0]]), pressure=0.5 * pg)
    res = problem.solve()
    x = ufl.SpatialCoordinate(dom.mesh)
    ue = L.u(x[1], xp=ufl)
    err = fem.assemble_scalar(C.form(((res.velocity[0] - ue) ** 2 + res.velocity[1] ** 2) * ufl.dx))
    nrm = fem.assemble_scalar(C.form(ue**2 * ufl.dx))
    V = res.velocity.function_space
    top = np.isclose(V.tabulate_dof_coordinates()[:, 1], L.h)
    u_top = float(res.velocity.x.array.reshape(-1, 2)[top, 0].mean())
    return {
        "ny": ny,
        "unknowns": int(problem.w.x.array.size),
        "u_surface": u_top,
        "surface_error": abs(u_top - L.u_surface) / L.u_surface,
        "l2_error": math.sqrt(err / nrm),
        "newton": list(res.newton_iterations),
        "cpu_solve": time.process_time() - c0 - c_import,
    }


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed_child(
    cmd: list[str], cwd: Path | None = None, env: dict | None = None, cpu_cap: int | None = None
) -> tuple[subprocess.CompletedProcess, float, float]:
    """Run cmd to completion; return (CompletedProcess, CPU s of that child, wall s).

    ``cpu_cap`` (CPU s) is the child's RLIMIT_CPU: past it the kernel stops it (SIGXCPU),
    so a run that diverges or crawls costs a bounded time.
    """

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_CPU, (cpu_cap, cpu_cap + 5))

    c0, w0 = _child_cpu(), time.perf_counter()
    proc = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, preexec_fn=limit if cpu_cap else None
    )
    return proc, _child_cpu() - c0, time.perf_counter() - w0


def _say(code: str, level: str, row: dict) -> None:
    print(
        f"  {code} {level}: {row['unknowns']} unknowns, CPU {row['cpu']:.2f} s,"
        f" surface error {row['surface_error']:.2e}, L2 error {row['l2_error']:.2e}"
    )


def granular_ladder(levels: tuple[int, ...]) -> dict:
    """granular_fem at each ny, one fresh process each (a warm-up run first fills the form cache)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker"]
    warm, warm_cpu, _ = _timed_child([*cmd, str(levels[0])], env=env)
    if warm.returncode != 0:
        return {"skipped": f"granular_fem did not run: {warm.stderr.strip().splitlines()[-1:]}"}
    runs = []
    for ny in levels:
        proc, cpu, wall = _timed_child([*cmd, str(ny)], env=env)
        if proc.returncode != 0:
            runs.append({"ny": ny, "failed": proc.stderr.strip().splitlines()[-1:]})
            break
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        runs.append(row | {"cpu": cpu, "wall": wall})
        _say("granular_fem", f"ny={ny}", row | {"cpu": cpu})
    return {"first_run_cpu": warm_cpu, "runs": runs}


# -- Basilisk -----------------------------------------------------------------------------

# the case file's edits: (pattern in the shipped file, replacement template)
_BASILISK_EDITS = (
    ("L0 = 1.;", "L0 = 1.; N = {n};"),
    ("#define LEVEL 4", "#define LEVEL {level}"),
    ("u.x[] = Ub(y);", "u.x[] = 0.5*Ub(y);"),
)


def _basilisk_qcc(src: Path) -> tuple[Path | None, str]:
    """The qcc of a Basilisk source tree, built with its own makefiles if absent; (path, note)."""
    qcc = src / "qcc"
    if qcc.exists():
        return qcc, "qcc found"
    if not (src / "Makefile").exists() or not (src / "qcc.c").exists():
        return None, f"{src} is not Basilisk's src directory (no Makefile and qcc.c)"
    if not (src / "config").exists():
        return None, f"{src}/config missing: follow Basilisk's INSTALL (ln -s config.gcc config) first"
    for target in (["-C", "ast"], ["qcc"]):
        proc = subprocess.run(["make", "-C", str(src), *target], capture_output=True, text=True)
        if proc.returncode != 0:
            return None, f"make {' '.join(target)} failed in {src}: {proc.stderr.strip().splitlines()[-1:]}"
    return qcc, "qcc built with Basilisk's makefiles"


def basilisk_case_source(text: str, n: int) -> str:
    """The case file at grid size n, started from half the exact profile; raises if the file differs."""
    level = int(round(math.log2(n))) + 1  # the profile file then holds every cell centre
    for old, new in _BASILISK_EDITS:
        if text.count(old) != 1:
            raise ValueError(
                f"the Basilisk case has {text.count(old)} copies of {old!r}, expected 1: not the known test"
            )
        text = text.replace(old, new.format(n=n, level=level))
    return text


def basilisk_read(stdout: str, xprof: str) -> dict:
    """Surface velocity (the case's u at y = 0.999) and profile error at the cell centres."""
    last = [ln.split() for ln in stdout.splitlines() if ln.startswith("t=")][-1]
    u_top = float(last[3])
    rows = np.array([[float(v) for v in ln.split()[:2]] for ln in xprof.splitlines() if ln.strip()])
    centres = rows[1::2]  # the file samples y = j/(2N): odd j are the cell centres
    ue = LAYER.u(centres[:, 0])
    return {
        "u_surface": u_top,
        "surface_error": abs(u_top - LAYER.u_surface) / LAYER.u_surface,
        "l2_error": float(np.sqrt(np.sum((centres[:, 1] - ue) ** 2) / np.sum(ue**2))),
        "t_end": float(last[1]),
    }


def basilisk_failure(n: int, proc, cpu: float, cpu_cap: int, xprof: Path) -> dict:
    """What a failed Basilisk run left: its exit, its last progress line and its largest |u|."""
    last = [ln for ln in proc.stdout.splitlines() if ln.startswith("t=")][-1:]
    u_max = None
    if xprof.exists():
        u = [abs(float(ln.split()[1])) for ln in xprof.read_text().splitlines() if ln.strip()]
        u_max = max(u) if u else None
    why = f"stopped at the CPU cap of {cpu_cap} s" if proc.returncode == -signal.SIGXCPU else "exited"
    return {
        "N": n,
        "failed": f"{why} (return code {proc.returncode}); last line {last}; max |u| of the profile {u_max}",
        "cpu": cpu,
    }


def basilisk_ladder(src: Path | None, case: Path | None, levels: tuple[int, ...], cpu_cap: int = 120) -> dict:
    """Basilisk's Bagnold test at each N (N x N quadtree, u, v, p per cell)."""
    if src is None:
        return {"skipped": "Basilisk: no source given (--basilisk SRC or $BASILISK)"}
    if case is None or not case.exists():
        return {"skipped": f"Basilisk: the case file {case} is absent (--basilisk-case)"}
    qcc, note = _basilisk_qcc(src)
    if qcc is None:
        return {"skipped": f"Basilisk: {note}"}
    text = case.read_text()
    env = dict(os.environ, BASILISK=str(src), PATH=f"{src}{os.pathsep}{os.environ.get('PATH', '')}")
    runs = []
    with tempfile.TemporaryDirectory(prefix="peers-basilisk-") as tmp:
        for n in levels:
            work = Path(tmp) / f"n{n}"
            work.mkdir()
            try:
                (work / "case.c").write_text(basilisk_case_source(text, n))
            except ValueError as exc:
                return {"skipped": f"Basilisk: {exc}"}
            build, build_cpu, _ = _timed_child(
                [str(qcc), "-O2", "-o", "case", "case.c", "-lm"], cwd=work, env=env
            )
            if build.returncode != 0:
                return {"skipped": f"Basilisk: qcc failed: {build.stderr.strip().splitlines()[-1:]}"}
            proc, cpu, wall = _timed_child(["./case"], cwd=work, env=env, cpu_cap=cpu_cap)
            if proc.returncode != 0:
                runs.append(basilisk_failure(n, proc, cpu, cpu_cap, work / "xprof"))
                print(f"  Basilisk N={n}: {runs[-1]['failed']}")
                break
            row = basilisk_read(proc.stdout, (work / "xprof").read_text())
            warnings = proc.stderr.count("convergence for")
            runs.append(
                row
                | {
                    "N": n,
                    "unknowns": 3 * n * n,
                    "cpu": cpu,
                    "wall": wall,
                    "build_cpu": build_cpu,
                    "warnings": warnings,
                }
            )
            _say("Basilisk", f"N={n}", runs[-1])
    return {"note": note, "runs": runs}


# -- OpenFOAM -----------------------------------------------------------------------------

_FOAM_BASHRCS = tuple(
    Path(p, "etc", "bashrc") for p in (os.environ.get("WM_PROJECT_DIR", ""), "/usr/share/openfoam") if p
)
_FOAM_HEADER = "FoamFile {{ version 2.0; format ascii; class {cls}; object {obj}; }}\n"


def power_law_surrogate_k(layer: BagnoldLayer = LAYER) -> float:
    """k of the power-law fluid ν = k γ̇ whose steady layer is Bagnold's profile.

    Along the steady layer I = I_θ everywhere, so p = ρ d² γ̇²/I_θ² and the μ(I)
    viscosity μ(I_θ) p/(ρ γ̇) = (tan θ d²/I_θ²) γ̇: a shear-thickening power law
    (n = 2). It shares the steady solution, not the law (no pressure dependence,
    no yield): a surrogate for a code that has no μ(I) viscosity.
    """
    return math.tan(layer.theta) * layer.d**2 / layer.I_theta**2


def openfoam_case(n: int, layer: BagnoldLayer = LAYER) -> dict[str, str]:
    """simpleFoam case files of the layer as the power-law surrogate: 1 x n cells, periodic in x.

    Bottom no slip, top slip; the down-slope gravity g sin θ is a uniform momentum
    source (fvOptions); the slope-normal gravity only sets the pressure, which the
    surrogate's viscosity does not see, so it is left out. Start: u = Ub(y)/2.
    SIMPLE's implicit under-relaxation of U acts as a pseudo time step ∝ Δy², so
    its iteration count grows with n unless the factor is close to 1: 0.999 (at
    n = 128, 277 iterations; 0.9 took 11,610, 0.9999 more than 0.999, and 1 stops
    with a floating-point exception), each U solve converged (relTol 0).
    """
    L = layer
    dx = L.h / n
    yc = (np.arange(n) + 0.5) * dx
    u0 = "\n".join(f"({0.5 * v:.12g} 0 0)" for v in L.u(yc))
    k = power_law_surrogate_k(L)
    H = _FOAM_HEADER.format
    return {
        "system/blockMeshDict": H(cls="dictionary", obj="blockMeshDict")
        + f"""convertToMeters 1;
vertices ((0 0 0) ({dx} 0 0) ({dx} {L.h} 0) (0 {L.h} 0)
 (0 0 {dx}) ({dx} 0 {dx}) ({dx} {L.h} {dx}) (0 {L.h} {dx}));
blocks (hex (0 1 2 3 4 5 6 7) (1 {n} 1) simpleGrading (1 1 1));
boundary (
 bottom {{ type wall; faces ((0 1 5 4)); }}
 top {{ type patch; faces ((3 7 6 2)); }}
 left {{ type cyclic; neighbourPatch right; faces ((0 4 7 3)); }}
 right {{ type cyclic; neighbourPatch left; faces ((1 2 6 5)); }}
 frontAndBack {{ type empty; faces ((0 3 2 1) (4 5 6 7)); }}
);
""",
        "system/controlDict": H(cls="dictionary", obj="controlDict")
        + """application simpleFoam; startFrom startTime; startTime 0; stopAt endTime; endTime 100000;
deltaT 1; writeControl timeStep; writeInterval 100000; writeFormat ascii; writePrecision 12;
writeCompression off; timeFormat general; timePrecision 8; runTimeModifiable false;
""",
        "system/fvSchemes": H(cls="dictionary", obj="fvSchemes")
        + """ddtSchemes { default steadyState; } gradSchemes { default Gauss linear; }
divSchemes { default none; div(phi,U) bounded Gauss linear; div((nuEff*dev2(T(grad(U))))) Gauss linear; }
laplacianSchemes { default Gauss linear corrected; } interpolationSchemes { default linear; }
snGradSchemes { default corrected; }
""",
        "system/fvSolution": H(cls="dictionary", obj="fvSolution")
        + """solvers { p { solver PCG; preconditioner DIC; tolerance 1e-12; relTol 0.01; }
 U { solver PBiCGStab; preconditioner DILU; tolerance 1e-13; relTol 0; } }
SIMPLE { nNonOrthogonalCorrectors 0; pRefCell 0; pRefValue 0; consistent yes;
 residualControl { U 1e-9; p 1e-9; } }
relaxationFactors { equations { U 0.999; } fields { p 1; } }
""",
        "system/fvOptions": H(cls="dictionary", obj="fvOptions")
        + f"""gravity {{ type vectorSemiImplicitSource; active yes; selectionMode all; volumeMode specific;
 injectionRateSuSp {{ U (({L.g * math.sin(L.theta)!r} 0 0) 0); }} }}
""",
        "constant/transportProperties": H(cls="dictionary", obj="transportProperties")
        + f"""transportModel powerLaw; nu 1;
powerLawCoeffs {{ k {k!r}; n 2; nuMin 1e-10; nuMax 1e3; }}
""",
        "constant/turbulenceProperties": H(cls="dictionary", obj="turbulenceProperties")
        + "simulationType laminar;\n",
        "0/U": H(cls="volVectorField", obj="U")
        + f"""dimensions [0 1 -1 0 0 0 0];
internalField nonuniform List<vector> {n} (
{u0}
);
boundaryField {{ bottom {{ type noSlip; }} top {{ type slip; }}
 left {{ type cyclic; }} right {{ type cyclic; }} frontAndBack {{ type empty; }} }}
""",
        "0/p": H(cls="volScalarField", obj="p")
        + """dimensions [0 2 -2 0 0 0 0]; internalField uniform 0;
boundaryField { bottom { type zeroGradient; } top { type zeroGradient; } left { type cyclic; }
 right { type cyclic; } frontAndBack { type empty; } }
""",
    }


def openfoam_read_u(case: Path) -> tuple[float, np.ndarray]:
    """The last written time and the x-velocity of every cell (ascii U of the latest time directory)."""
    times = [float(d.name) for d in case.iterdir() if d.is_dir() and _is_number(d.name) and float(d.name) > 0]
    if not times:
        raise RuntimeError(f"no time directory written in {case}")
    last = max(times)
    name = next(d.name for d in case.iterdir() if d.is_dir() and _is_number(d.name) and float(d.name) == last)
    text = (case / name / "U").read_text()
    body = text.split("internalField", 1)[1].split("(", 1)[1]
    vals = re.findall(r"\(\s*([-+0-9.eE]+)\s+[-+0-9.eE]+\s+[-+0-9.eE]+\s*\)", body.split("boundaryField")[0])
    return last, np.array([float(v) for v in vals])


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def openfoam_env(bashrc: Path | None) -> dict | None:
    """The environment OpenFOAM's own etc/bashrc sets up (None if there is no such file)."""
    if bashrc is None or not bashrc.exists():
        return None
    proc = subprocess.run(
        ["bash", "-c", f'source "{bashrc}" >/dev/null 2>&1; env -0'], capture_output=True, text=True
    )
    return dict(kv.split("=", 1) for kv in proc.stdout.split("\0") if "=" in kv)


def openfoam_ladder(env: dict | None, levels: tuple[int, ...]) -> dict:
    """OpenFOAM's simpleFoam on the power-law surrogate at each n; skipped without OpenFOAM."""
    if env is None:
        return {"skipped": "OpenFOAM: no etc/bashrc found (--openfoam FILE or $WM_PROJECT_DIR)"}
    exe = {k: shutil.which(k, path=env.get("PATH")) for k in ("blockMesh", "simpleFoam")}
    if not all(exe.values()):
        return {"skipped": "OpenFOAM: no blockMesh/simpleFoam on the PATH its bashrc sets"}
    runs = []
    with tempfile.TemporaryDirectory(prefix="peers-openfoam-") as tmp:
        for n in levels:
            case = Path(tmp) / f"n{n}"
            for rel, text in openfoam_case(n).items():
                (case / rel).parent.mkdir(parents=True, exist_ok=True)
                (case / rel).write_text(text)
            mesh, mesh_cpu, _ = _timed_child([exe["blockMesh"], "-case", str(case)], env=env)
            if mesh.returncode != 0:
                return {"skipped": f"OpenFOAM: blockMesh failed: {mesh.stdout.strip().splitlines()[-3:]}"}
            proc, cpu, wall = _timed_child([exe["simpleFoam"], "-case", str(case)], env=env)
            if proc.returncode != 0:
                runs.append({"n": n, "failed": (proc.stdout + proc.stderr).strip().splitlines()[-3:]})
                break
            iterations, u = openfoam_read_u(case)
            yc = (np.arange(n) + 0.5) / n * LAYER.h
            ue = LAYER.u(yc)
            u_top = float(u[-1])  # slip: the surface value is the top cell's
            runs.append(
                {
                    "n": n,
                    "unknowns": 3 * n,
                    "iterations": iterations,
                    "converged": "SIMPLE solution converged" in proc.stdout,
                    "u_surface": u_top,
                    "surface_error": abs(u_top - LAYER.u_surface) / LAYER.u_surface,
                    "l2_error": float(np.sqrt(np.sum((u - ue) ** 2) / np.sum(ue**2))),
                    "cpu": cpu,
                    "wall": wall,
                    "mesh_cpu": mesh_cpu,
                }
            )
            _say("OpenFOAM", f"n={n}", runs[-1])
    return {"runs": runs}


def openfoam_mui_status(env: dict | None, muI: Path | None) -> dict:
    """Whether OpenFOAM-muI can be built here (``wmake libso`` needs wmake and OpenFOAM's headers)."""
    env = env or {}
    foam_src = env.get("FOAM_SRC", "")
    headers = Path(foam_src, "finiteVolume", "lnInclude") if foam_src else None
    found = {
        "wmake": shutil.which("wmake", path=env.get("PATH")),
        "headers": str(headers) if headers and headers.exists() else None,
    }
    if muI is None:
        return {"skipped": "OpenFOAM mu(I): no OpenFOAM-muI checkout given (--openfoam-mui DIR)", **found}
    missing = [why for k, why in (("wmake", "no wmake"), ("headers", "no OpenFOAM headers")) if not found[k]]
    if missing:
        reason = " and ".join(missing) + " ($FOAM_SRC/finiteVolume/lnInclude)" * (not found["headers"])
        return {"skipped": f"OpenFOAM mu(I): {reason}: {muI.name} cannot be built (docs/peers.md)", **found}
    return {
        "skipped": "OpenFOAM mu(I): the build tools are present; this benchmark has no mu(I) case yet",
        **found,
    }


# -- chart and main -----------------------------------------------------------------------


DOC = ROOT / "docs" / "peers.md"
_MARKS = (
    "<!-- generated by benchmarks/peers.py: start -->",
    "<!-- generated by benchmarks/peers.py: end -->",
)
_CODES = (
    ("granular_fem", "granular_fem"),
    ("basilisk", "Basilisk"),
    ("openfoam", "OpenFOAM (power-law surrogate)"),
)
TARGETS = (1e-2, 3e-3, 1e-3, 1e-4, 1e-5)


def _runs(results: dict, code: str) -> list[dict]:
    return [r for r in results.get(code, {}).get("runs", []) if "failed" not in r]


def cheapest(runs: list[dict], key: str, target: float, cpu: str = "cpu") -> dict | None:
    """The run of least CPU whose error ``key`` is at or below ``target`` (None if no run reaches it)."""
    ok = [r for r in runs if r[key] <= target]
    return min(ok, key=lambda r: r[cpu]) if ok else None


def document_tables(results: dict) -> str:
    """The Markdown of docs/peers.md's generated part: every run, then the cheapest run per accuracy."""
    loads = "; ".join(
        f"{k}: {v['load_average']:.2f} → {v['load_average_end']:.2f}"
        for k, v in results.get("load", {}).items()
    )
    out = [
        f"Load average at the start → end of the run ({loads}; 2 cores, shared)."
        " CPU = user + system time of the run's process.",
        "",
        "| code | resolution | unknowns | CPU [s] | u(h) | surface error | L2 error | note |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for code, name in _CODES:
        for r in results.get(code, {}).get("runs", []):
            if "failed" in r:
                level = r.get("N", r.get("ny", r.get("n")))
                out.append(
                    f"| {name} | {level} | | {r.get('cpu', 0):.3g} | | | | **failed**: {r['failed']} |"
                )
                continue
            if code == "granular_fem":
                res, note = f"2 x {r['ny']}", f"solve alone {r['cpu_solve']:.2f} s; Newton {r['newton']}"
            elif code == "basilisk":
                res, note = f"{r['N']} x {r['N']}", f"{r['t_end']:.0f} steps; solver warnings {r['warnings']}"
            else:
                conv = "converged" if r["converged"] else "NOT converged"
                res, note = f"1 x {r['n']}", f"{r['iterations']:.0f} SIMPLE iterations, {conv}"
            out.append(
                f"| {name} | {res} | {r['unknowns']} | {r['cpu']:.3g} | {r['u_surface']:.6g} |"
                f" {r['surface_error']:.2e} | {r['l2_error']:.2e} | {note} |"
            )
    for code, name in (*_CODES, ("openfoam_mui", "OpenFOAM mu(I)")):
        if "skipped" in results.get(code, {}):
            out.append(f"| {name} | skipped | | | | | | {results[code]['skipped']} |")
    for key, what in (("surface_error", "surface velocity"), ("l2_error", "profile (L2)")):
        out += [
            "",
            f"Least CPU to reach a relative error of the {what} (s; the run's unknowns in brackets):",
            "",
            "| error ≤ | " + " | ".join(name for _, name in _CODES) + " | granular_fem faster? |",
            "|---|" + "---|" * (len(_CODES) + 1),
        ]
        for target in TARGETS:
            best = {code: cheapest(_runs(results, code), key, target) for code, _ in _CODES}
            cells = [f"{b['cpu']:.3g} ({b['unknowns']})" if b else "not reached" for b in best.values()]
            ours = best["granular_fem"]
            verdict = []
            for code, name in _CODES[1:]:
                other = best[code]
                if ours and other:
                    ratio = other["cpu"] / ours["cpu"]
                    short = name.split()[0]
                    verdict.append(
                        f"yes, {ratio:.2g}× less CPU than {short}"
                        if ratio > 1
                        else f"no, {short} takes {1 / ratio:.2g}× less CPU"
                    )
                elif ours and _runs(results, code):
                    verdict.append(f"yes, no {name.split()[0]} run reaches it")
            out.append(f"| {target:g} | " + " | ".join(cells) + " | " + "; ".join(verdict) + " |")
    return "\n".join(out)


def write_document(results: dict, doc: Path = DOC) -> bool:
    """Replace the generated part of docs/peers.md (between its markers); False if the markers are absent."""
    if not doc.exists():
        return False
    text = doc.read_text()
    if _MARKS[0] not in text or _MARKS[1] not in text:
        return False
    head, rest = text.split(_MARKS[0], 1)
    tail = rest.split(_MARKS[1], 1)[1]
    doc.write_text(head + _MARKS[0] + "\n" + document_tables(results) + "\n" + _MARKS[1] + tail)
    return True


def chart(results: dict, path: Path) -> None:
    """One figure: surface and profile errors against CPU s and against unknowns, every code."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    alone = None
    look = {"granular_fem": ("C0", "o"), "basilisk": ("C3", "s"), "openfoam": ("C2", "^")}
    for code, name in _CODES:
        color, marker = look[code]
        runs = _runs(results, code)
        if not runs:
            continue
        for key, style, what in (("surface_error", "-", "u(h)"), ("l2_error", "--", "L2 profile")):
            err = [r[key] for r in runs]
            axes[0].plot(
                [r["cpu"] for r in runs], err, style, color=color, marker=marker, label=f"{name}, {what}"
            )
            axes[1].plot(
                [r["unknowns"] for r in runs], err, style, color=color, marker=marker, label=f"{name}, {what}"
            )
        if code == "granular_fem":
            err = [r["surface_error"] for r in runs]
            (alone,) = axes[0].plot(
                [r["cpu_solve"] for r in runs],
                err,
                ":",
                color=color,
                marker=".",
                label=f"{name}, u(h), solve alone",
            )
    for ax, xlabel in zip(axes, ("CPU time of the run (s)", "unknowns"), strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("relative error")
        ax.grid(alpha=0.3, which="both")
    if _runs(results, "granular_fem"):
        axes[0].legend(handles=[alone], fontsize=7, loc="lower left")
    axes[1].legend(fontsize=7, loc="lower left")
    fig.suptitle(
        "Bagnold layer (θ = 0.43, d = 0.04, μ_s = 0.38, Δμ = 0.26, I_0 = 0.3): error against cost",
        fontsize=10,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--basilisk", type=Path, default=os.environ.get("BASILISK"), help="Basilisk's src directory"
    )
    ap.add_argument(
        "--basilisk-case",
        type=Path,
        default=None,
        help="bagnold_periodic.c (default: beside SRC as in the mirror)",
    )
    ap.add_argument("--openfoam", type=Path, default=None, help="OpenFOAM's etc/bashrc")
    ap.add_argument("--openfoam-mui", type=Path, default=os.environ.get("OPENFOAM_MUI"), help="OpenFOAM-muI")
    ap.add_argument("--quick", action="store_true", help="two resolutions per code")
    ap.add_argument("--json", type=Path, default=None, help="default results/benchmarks/peers.json")
    ap.add_argument("--figure", type=Path, default=None, help="default docs/figures/peers.png")
    ap.add_argument(
        "--from-json", type=Path, default=None, help="redraw the chart and tables from a run's JSON"
    )
    ap.add_argument("--only", choices=("granular_fem", "basilisk", "openfoam"), help="rerun one code")
    ap.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        print(json.dumps(granular_run(args.worker)))
        return 0
    if args.from_json is not None:
        results = json.loads(args.from_json.read_text())
        chart(results, args.figure or FIGURES / "peers.png")
        print("wrote the chart" + (f" and the tables of {DOC}" if write_document(results) else ""))
        return 0
    src = Path(args.basilisk).resolve() if args.basilisk else None
    case = args.basilisk_case or (src.parents[1] / BAGNOLD_CASE if src else None)
    quick = args.quick or bool(os.environ.get("CI"))
    out = Path(tempfile.mkdtemp(prefix="peers-quick-")) if quick else None  # quick runs leave the evidence be
    args.json = args.json or (out / "peers.json" if quick else RESULTS / "peers.json")
    args.figure = args.figure or (out / "peers.png" if quick else FIGURES / "peers.png")
    results = {"case": {k: getattr(LAYER, k) for k in ("theta", "d", "mu_s", "delta_mu", "I_0", "h")}}
    results["case"]["u_surface"] = LAYER.u_surface
    if args.only and args.json.exists():  # rerun one code, keep the others' results
        results = json.loads(args.json.read_text()) | results
    load = {"load_average": os.getloadavg()[0]}
    if not args.only or args.only == "granular_fem":
        print("granular_fem:")
        results["granular_fem"] = granular_ladder(QUICK_GRANULAR_NY if quick else GRANULAR_NY)
    if not args.only or args.only == "basilisk":
        print("Basilisk:")
        results["basilisk"] = basilisk_ladder(src, case, QUICK_BASILISK_N if quick else BASILISK_N)
    if not args.only or args.only == "openfoam":
        bashrc = args.openfoam or next((p for p in _FOAM_BASHRCS if p.exists()), None)
        env = openfoam_env(bashrc)
        print("OpenFOAM (power-law surrogate):")
        results["openfoam"] = openfoam_ladder(env, QUICK_OPENFOAM_N if quick else OPENFOAM_N)
        results["openfoam_mui"] = openfoam_mui_status(env, args.openfoam_mui)
    for code in ("granular_fem", "basilisk", "openfoam", "openfoam_mui"):
        if "skipped" in results.get(code, {}):
            print(f"skipped {results[code]['skipped']}")
    results["load"] = results.get("load", {}) | {args.only or "all": load}
    load["load_average_end"] = os.getloadavg()[0]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, separators=(",", ":")) + "\n")
    chart(results, args.figure)
    print(f"wrote {args.json} and {args.figure}")
    if args.json == RESULTS / "peers.json" and write_document(results):
        print(f"wrote the tables of {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

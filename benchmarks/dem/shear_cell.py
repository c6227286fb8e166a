# Yade script: steady 3-D simple shear of clumped spherocylinders at constant normal stress.
#
# Usage (headless, one core):  nice -n 19 yade -n -j1 -x shear_cell.py CASE.json
#
# CASE.json is written by run_cases.py (see there for every key). The script:
#   0. contact law: Hertz-Mindlin with viscous damping (Law2_ScGeom_MindlinPhys_Mindlin). Not
#      Law2_ScGeom_ViscElPhys_Basic: in Yade 2023.02a its damping ignores the velocity shift of
#      periodic images in a sheared cell (a contact across the boundary feels a different force
#      than the same contact inside), which turns the shear flow into a plug sliding on the
#      boundary; CundallStrack and Mindlin are consistent (benchmarks/dem/check_periodic_law.py).
#   1. builds N clumps of overlapping spheres approximating spherocylinders of
#      aspect ratio Q = l/d (cylinder diameter d = 1), placed without overlap in a
#      dilute periodic cube from the case's seed, or loads the final state of a
#      parent case (a continuation at another inertial number);
#   2. compresses isotropically to the normal stress P = 1 (new states only);
#   3. shears with O.cell.velGrad = [[0, gdot, 0], [0, e_yy, 0], [0, 0, 0]]
#      (v = gdot x2 e1), a PyRunner adjusting e_yy = velGrad[1,1] to hold -T22 = P;
#   4. samples the stress tensor (contact + kinetic, clump-centre branch vectors),
#      solid fraction and orientation tensor every `sample_strain` of shear, into
#      OUT/samples.csv; checkpoints OUT/state.yade.gz + OUT/progress.json every
#      `checkpoint_strain`; stops (exit status 3, resumable) when `max_cpu_s` of
#      CPU time is spent, and writes OUT/final.yade.gz + OUT/done.json at the end.
# Units: d = 1, rho = 1, P = 1; time in d sqrt(rho/P).
import json
import math
import os
import resource
import sys
import time

import numpy as np
import yade.config
from yade import FrictMat, Matrix3, NewtonIntegrator, O, PyRunner, Vector3, utils

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: see yade_common.py
from yade_common import mindlin, simple_shear, sphere_engines  # noqa: E402

CASE_FILE = sys.argv[1]
with open(CASE_FILE) as fh:
    CASE = json.load(fh)
OUT = CASE["out_dir"]
os.makedirs(OUT, exist_ok=True)
P = 1.0
RADIUS = 0.5


def cpu_seconds():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# ----------------------------------------------------------------------------- shape


def member_offsets(Q, spacing_max):
    """Sphere centres along the axis (cylinder diameter 1, tip-to-tip length Q)."""
    if Q <= 1.0:
        return np.zeros(1)
    n = int(math.ceil((Q - 1.0) / spacing_max - 1e-9)) + 1
    return np.linspace(-(Q - 1.0) / 2.0, (Q - 1.0) / 2.0, n)


def union_mass_properties(z):
    """Volume, axial and transverse moments (density 1) of the union of unit-diameter spheres at z."""
    zz = np.linspace(z[0] - RADIUS, z[-1] + RADIUS, 40001)
    rho2 = np.max(np.clip(RADIUS**2 - (zz[:, None] - z[None, :]) ** 2, 0.0, None), axis=1)
    h = zz[1] - zz[0]

    def integral(f):  # trapezoidal rule
        return float(h * (f.sum() - 0.5 * (f[0] + f[-1])))

    vol = integral(math.pi * rho2)
    i_ax = integral(math.pi * rho2**2 / 2.0)
    i_tr = integral(math.pi * rho2**2 / 4.0 + math.pi * rho2 * zz**2)
    return vol, i_ax, i_tr


Q = float(CASE["Q"])
Z_MEMBERS = member_offsets(Q, CASE["spacing_max"])
VOL, I_AX, I_TR = union_mass_properties(Z_MEMBERS)
D_V = (6.0 * VOL / math.pi) ** (1.0 / 3.0)  # volume-equivalent diameter, the length of I
RATE = CASE["I"] / D_V  # |gdot|: I = |gdot| d_v sqrt(rho/P)
# a reversal (case "reverse") shears the other way: v = -|gdot| x2 e1 from the parent's state
GDOT = -RATE if CASE.get("reverse") else RATE
# Hertz-Mindlin contact: F_n = (4/3) E* sqrt(R*) delta^(3/2), R* = d/4 for two spheres, plus the
# viscous damping that gives the normal restitution e_n. Its stiffness at a force of 10 P d^2 sets dt.
E_STAR = CASE["E_star"] * P
SQRT_R = math.sqrt(RADIUS / 2.0)
DELTA_10 = (3.0 * 10.0 * P / (4.0 * E_STAR * SQRT_R)) ** (2.0 / 3.0)
KN = 2.0 * E_STAR * SQRT_R * math.sqrt(DELTA_10)  # dF/d(delta) there
# time step: a tenth of the contact time of the lightest effective pair (tip contacts of two clumps)
A_TIP = Q / 2.0
M_EFF = 1.0 / (2.0 * (1.0 / VOL + (A_TIP**2 / I_TR if Q > 1.0 else 0.0)))
DT = CASE.get("dt_fraction", 0.1) * math.pi * math.sqrt(M_EFF / KN)


# ----------------------------------------------------------------------------- state

CLUMPS = []  # (body id, local axis) per grain


def index_grains():
    del CLUMPS[:]
    for b in O.bodies:
        if b.isClump:
            rel = [r for r, _ in b.shape.members.values()]
            end1 = max(rel, key=lambda r: (r - rel[0]).norm())
            end2 = max(rel, key=lambda r: (r - end1).norm())
            ax = end2 - end1
            CLUMPS.append((b.id, ax / ax.norm()))
        elif not b.isClumpMember:
            CLUMPS.append((b.id, None))


def segment_points(center, axis):
    return center[None, :] + Z_MEMBERS[:, None] * axis[None, :]


def build(rng):
    n = int(CASE["n_clumps"])
    L = (n * VOL / CASE["phi_initial"]) ** (1.0 / 3.0)
    O.periodic = True
    O.cell.setBox(L, L, L)
    mu = math.atan(CASE["mu_p"])
    mat = O.materials.append(
        FrictMat(
            young=2.0 * (1.0 - CASE["poisson"] ** 2) * E_STAR,  # E* = E / (2 (1 - nu^2)) for a pair
            poisson=CASE["poisson"],
            density=1.0,
            frictionAngle=mu,
        )
    )
    placed = np.zeros((0, 3))
    tries = 0
    while len(placed) < n * len(Z_MEMBERS):
        tries += 1
        if tries > 200 * n:
            raise RuntimeError("could not place the grains; lower phi_initial")
        c = rng.uniform(0.0, L, 3)
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        pts = segment_points(c, a)
        if len(placed):
            dvec = pts[:, None, :] - placed[None, :, :]
            dvec -= L * np.round(dvec / L)
            if np.min(np.einsum("ijk,ijk->ij", dvec, dvec)) < (2.0 * RADIUS * 1.02) ** 2:
                continue
        placed = np.vstack([placed, pts])
        spheres = [utils.sphere(tuple(p), RADIUS, material=mat) for p in pts]
        if len(spheres) == 1:
            O.bodies.append(spheres[0])
            continue
        cid, _ = O.bodies.appendClumped(spheres)
        b = O.bodies[cid]
        mem = b.shape.members
        ax = mem[max(mem)][0] - mem[min(mem)][0]
        k = int(np.argmax([abs(ax[0]), abs(ax[1]), abs(ax[2])]))
        inertia = [I_TR, I_TR, I_TR]
        inertia[k] = I_AX
        b.state.mass = VOL  # density 1; the union's volume, overlaps counted once
        b.state.inertia = Vector3(*inertia)


def engines():
    return sphere_engines(
        *mindlin(CASE["e_n"]),
        extra=[PyRunner(command="control()", iterPeriod=int(CASE["control_every"]), label="controller")],
        verletDist=CASE.get("verlet_dist", -0.5),
    )


# ----------------------------------------------------------------------------- measurement


def stresses():
    """Contact stress (Love-Weber) and kinetic stress, compression negative.

    Yade 2023.02a's getStress takes the branch vectors between the clumps' centres
    of mass (checked against a Python sum over the interactions: equal to 1e-10), so
    the stress carried inside the clumps is included.
    """
    Sc = np.array(utils.getStress())
    L = O.cell.velGrad
    Sk = np.zeros((3, 3))
    for cid, _ in CLUMPS:
        s = O.bodies[cid].state
        u = s.vel - L * s.pos
        Sk -= s.mass * np.outer([u[0], u[1], u[2]], [u[0], u[1], u[2]])
    Sk /= O.cell.volume
    return Sc, Sk


def orientation_tensor():
    A = np.zeros((3, 3))
    n = 0
    for cid, ax in CLUMPS:
        if ax is None:
            continue
        p = O.bodies[cid].state.ori * ax
        v = np.array([p[0], p[1], p[2]])
        A += np.outer(v, v)
        n += 1
    return A / n if n else np.full((3, 3), np.nan)


def solid_fraction():
    return len(CLUMPS) * VOL / O.cell.volume


# ----------------------------------------------------------------------------- control

STATE = {}  # phase, shear start time, target of Yade's stress, ... (saved in progress.json)


def control():
    """Hold the normal stress: e_yy (shear) or the isotropic rate (compression) from the stress error."""
    S = utils.getStress()
    if STATE["phase"] == "compress":
        tau = CASE["control_tau"] * DT
        p = -(S[0, 0] + S[1, 1] + S[2, 2]) / 3.0
        e = (p - P) / P
        rate = CASE["compress_rate"]
        r = -rate * min(1.0, -e) if e < 0 else min(rate, e * P / (KN * tau))
        Lg = Matrix3(r, 0, 0, 0, r, 0, 0, 0, r)
    else:
        # dilate at a rate proportional to the stress error, on the time scale of the shear
        e = (-S[1, 1] - STATE["yy_target"]) / P
        rmax = CASE["max_dilation_rate"] * RATE
        r = max(-rmax, min(rmax, CASE["control_gain"] * RATE * e))
        # built afresh: reading O.cell.velGrad returns the value of the current step, not the
        # one assigned for the next (Yade defers the assignment to NewtonIntegrator)
        Lg = Matrix3(0, GDOT, 0, 0, r, 0, 0, 0, 0)
    O.cell.velGrad = Lg
    if STATE["phase"] == "shear" and needs_flip(O.cell.hSize):
        before = Matrix3(O.cell.hSize)
        O.cell.flipCell()
        if O.cell.hSize != before:
            print(f"[shear_cell] flip at iter {O.iter}: hSize {before} -> {O.cell.hSize}")
            sys.stdout.flush()


def needs_flip(H):
    """Whether to let Yade reduce the sheared cell (O.cell.flipCell, an exact relabelling of the images).

    The upright cell (base vectors (Lx, 0, 0), (H01, H11, 0), (0, 0, Lz)) is flipped once
    |H01/H11| exceeds flip_at. Yade 2023.02a's flipCell reduces the lattice column by
    column, starting with the first; when H11 < 0.866 Lx it subtracts the second vector
    from the first before it shifts the second, which gives an equivalent but rotated
    basis (second vector (Lx, 0, 0), H11 = 0). The flow is unchanged (the same lattice
    and affine image velocities), so from then on the cell is left to flipCell's own
    criterion, tried at every control step.
    """
    upright = H[1, 0] == 0.0 and H[1, 1] > 0.0
    return not upright or abs(H[0, 1] / H[1, 1]) > CASE.get("flip_at", 0.55)


def shear_strain():
    return 0.0 if STATE["phase"] != "shear" else RATE * (O.time - STATE["t_shear"])


def start_shear():
    STATE["phase"] = "shear"
    STATE["t_shear"] = O.time
    O.cell.velGrad = simple_shear(GDOT)


SAMPLE_COLS = (
    ["strain", "time", "iter", "phi", "gdot", "eyy"]
    + [f"{k}{i}{j}" for k in ("S", "K") for i in (1, 2, 3) for j in (1, 2, 3)]
    + [f"A{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    + ["cpu"]
)


def sample(fh):
    Sc, Sk = stresses()
    A = orientation_tensor()
    # the controller sees the contact stress only: aim it at the value that makes the
    # total (contact + kinetic) normal stress -P
    true_yy = -(Sc[1, 1] + Sk[1, 1])
    if true_yy > 0.2 * P and -Sc[1, 1] > 0.0:
        ratio = -Sc[1, 1] / true_yy
        STATE["ratio"] = ratio if "ratio" not in STATE else 0.9 * STATE["ratio"] + 0.1 * ratio
        STATE["yy_target"] = P * STATE["ratio"]
    row = [shear_strain(), O.time, O.iter, solid_fraction(), GDOT, O.cell.velGrad[1, 1]]
    row += list(Sc.ravel()) + list(Sk.ravel()) + list(A.ravel()) + [cpu_seconds()]
    fh.write(",".join(f"{v:.10g}" for v in row) + "\n")
    fh.flush()
    return Sc + Sk


def write_json(path, data):
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(tmp, path)


def checkpoint(n_samples, cpu_used):
    O.save(os.path.join(OUT, "state.tmp.yade.gz"))
    os.replace(os.path.join(OUT, "state.tmp.yade.gz"), os.path.join(OUT, "state.yade.gz"))
    write_json(
        os.path.join(OUT, "progress.json"),
        {"state": STATE, "n_samples": n_samples, "cpu_s": cpu_used, "iter": O.iter},
    )


# ----------------------------------------------------------------------------- main


def main():
    t_wall = time.time()
    progress_file = os.path.join(OUT, "progress.json")
    samples_file = os.path.join(OUT, "samples.csv")
    cpu_before = 0.0
    if os.path.exists(progress_file) and os.path.exists(os.path.join(OUT, "state.yade.gz")):
        with open(progress_file) as fh:
            prog = json.load(fh)
        O.load(os.path.join(OUT, "state.yade.gz"))
        STATE.update(prog["state"])
        cpu_before = prog["cpu_s"]
        with open(samples_file) as fh:
            lines = fh.readlines()[: prog["n_samples"] + 1]
        with open(samples_file, "w") as fh:
            fh.writelines(lines)
        n_samples = prog["n_samples"]
        print(
            f"[shear_cell] resumed at iter {O.iter}, "
            f"strain {RATE * (O.time - STATE.get('t_shear', O.time)):.3f}"
        )
    else:
        if CASE.get("parent"):
            O.load(os.path.join(CASE["parent"], "final.yade.gz"))
            with open(os.path.join(CASE["parent"], "done.json")) as fh:
                STATE["ratio"] = json.load(fh)["state"]["ratio"]
            STATE["yy_target"] = P * STATE["ratio"]
            index_grains()
            start_shear()
        else:
            build(np.random.default_rng(int(CASE["seed"])))
            STATE["phase"] = "compress"
            STATE["yy_target"] = P
        with open(samples_file, "w") as fh:
            fh.write(",".join(SAMPLE_COLS) + "\n")
        n_samples = 0
    index_grains()
    # a fresh NewtonIntegrator has prevVelGrad = 0 and would add velGrad x to every velocity
    # (homoDeform) at its first step: carry the loaded one's over
    old = [e for e in O.engines if isinstance(e, NewtonIntegrator)]
    O.engines = engines()
    if old:
        O.engines[-1].prevVelGrad = old[0].prevVelGrad
    O.dt = DT
    steps_per_sample = max(1, int(round(CASE["sample_strain"] / (RATE * DT))))
    total = CASE["strain_transient"] + CASE["strain_average"]
    next_ckpt = shear_strain() + CASE["checkpoint_strain"]
    cpu0 = cpu_seconds()
    status = 0
    with open(samples_file, "a") as fh:
        while STATE["phase"] == "compress":
            O.run(200, True)
            S = utils.getStress()
            p = -(S[0, 0] + S[1, 1] + S[2, 2]) / 3.0
            if abs(p - P) < 0.05 * P:
                start_shear()
        while shear_strain() < total - 1e-9:
            O.run(steps_per_sample, True)
            T = sample(fh)
            n_samples += 1
            if not np.all(np.isfinite(T)):
                raise RuntimeError("non-finite stress: the run blew up")
            used = cpu_before + cpu_seconds() - cpu0
            if shear_strain() >= next_ckpt:
                checkpoint(n_samples, used)
                next_ckpt += CASE["checkpoint_strain"]
            if used > CASE["max_cpu_s"]:
                checkpoint(n_samples, used)
                status = 3
                break
    used = cpu_before + cpu_seconds() - cpu0
    if status == 0:
        O.save(os.path.join(OUT, "final.yade.gz"))
        write_json(
            os.path.join(OUT, "done.json"),
            {
                "state": STATE,
                "n_samples": n_samples,
                "cpu_s": used,
                "iter": O.iter,
                "dt": DT,
                "gdot": GDOT,
                "d_v": D_V,
                "volume": VOL,
                "n_members": len(Z_MEMBERS),
                "n_grains": len(CLUMPS),
                "yade": yade.config.version,
                "wall_s": time.time() - t_wall,
            },
        )
    print(f"[shear_cell] status {status}, strain {shear_strain():.3f}, iter {O.iter}, cpu {used:.1f} s")
    sys.stdout.flush()
    os._exit(status)


main()

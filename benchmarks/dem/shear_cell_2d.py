# Yade script: steady 2-D simple shear of a monolayer of rods (clumped spheres) at constant normal stress.
#
# Usage (headless, one core):  nice -n 19 yade -n -j1 -x shear_cell_2d.py CASE.json
#
# CASE.json is written by run_cases_2d.py. The 2-D counterpart of shear_cell.py:
#   * every grain is a rigid clump of overlapping spheres whose centres lie on one axis in
#     the x-y plane (Q = 1: single spheres), all centres at z = Lz/2 in a periodic cell of
#     thickness Lz = 4 d (thicker than two grains, so no grain touches its own z-image);
#     each grain's blockedDOFs = "zXY" keeps it in the plane, turning about z only;
#   * grains are 2-D laminae: mass rho_2 a and moment of inertia rho_2 J about z, with a and J
#     the area and polar moment of the union of the members' disks (rho_2 = 1, mass per area);
#   * sizes are polydisperse: each grain is scaled by a factor uniform in [1 - poly, 1 + poly]
#     (mean cylinder diameter d = 1), against crystallisation of the monolayer;
#   * 2-D stress = force per length: sigma_2 = Lz sigma_3 (Yade's Love-Weber stress over the
#     cell volume, times the thickness, i.e. over the cell's area), plus the kinetic stress
#     -sum m u u / (Lx Ly); the controller holds -sigma_2[1,1] = P = 1 through velGrad[1,1];
#   * I = gdot d_a sqrt(rho_2/P), d_a the area-equivalent diameter of the mean grain; the
#     solid fraction is the area fraction sum a / (Lx Ly).
# Output (same columns as shear_cell.py, stresses already 2-D): OUT/samples.csv, checkpoints
# OUT/state.yade.gz + OUT/progress.json, at the end OUT/final.yade.gz + OUT/done.json; exit
# status 3 (resumable) when max_cpu_s is spent.
# Units: d = 1, rho_2 = 1, P = 1 (force per length); time in d sqrt(rho_2/P).
import json
import math
import os
import resource
import sys
import time

import numpy as np
import yade
import yade.config
from yade import O, utils

with open(sys.argv[1]) as _fh:
    CASE = json.load(_fh)
OUT = CASE["out_dir"]
os.makedirs(OUT, exist_ok=True)
P = 1.0  # normal stress, force per length
LZ = 4.0  # cell thickness: sigma_2 = LZ sigma_3
POLY = float(CASE["polydispersity"])


def axis_offsets(Q, spacing_max):
    """Member centres on the axis of a unit-diameter grain of tip-to-tip length Q (spacing <= spacing_max)."""
    half = 0.5 * (Q - 1.0)
    n = 1 + max(0, math.ceil(2.0 * half / spacing_max - 1e-9))
    return np.linspace(-half, half, n) if n > 1 else np.zeros(1)


def lamina(z):
    """Area and polar moment about the centre of the union of unit-diameter disks centred at z on an axis."""
    x = np.linspace(z[0] - 0.5, z[-1] + 0.5, 40001)
    h = np.sqrt(np.max(np.clip(0.25 - (x[:, None] - z[None, :]) ** 2, 0.0, None), axis=1))  # half-width
    w = np.full(x.size, x[1] - x[0])
    w[[0, -1]] *= 0.5  # trapezoidal rule
    return float(w @ (2 * h)), float(w @ (2 * h * x**2 + (2 * h) ** 3 / 12.0))


Q = float(CASE["Q"])
Z_AXIS = axis_offsets(Q, CASE["spacing_max"])
AREA1, POLAR1 = lamina(Z_AXIS)  # of a grain of scale 1
MEAN_S2 = 1.0 + POLY**2 / 3.0  # <s^2> for s uniform in [1 - poly, 1 + poly]
D_A = math.sqrt(4.0 * AREA1 * MEAN_S2 / math.pi)  # area-equivalent diameter of the mean grain area
RATE = CASE["I"] / D_A
GDOT = -RATE if CASE.get("reverse") else RATE
# Hertz-Mindlin pair modulus E*; the stiffness of the smallest pair at a force 10 P d sets dt
E_STAR = CASE["E_star"] * P
S_MIN = 1.0 - POLY
SQRT_R = math.sqrt(0.25 * S_MIN)
KN = 2.0 * E_STAR * SQRT_R * math.sqrt((30.0 * P / (4.0 * E_STAR * SQRT_R)) ** (2.0 / 3.0))
_m, _J, _a = AREA1 * S_MIN**2, POLAR1 * S_MIN**4, Q * S_MIN / 2.0
M_EFF = 0.5 / (1.0 / _m + (_a**2 / _J if Q > 1.0 else 0.0))
DT = CASE.get("dt_fraction", 0.1) * math.pi * math.sqrt(M_EFF / KN)

GRAINS = []  # (body id, in-plane axis in the clump's local frame or None, area)
STATE = {}  # phase, t_shear, yy_target, ratio (saved in progress.json)


def clump_axis(b):
    """The unit vector between the two end members of a clump, in the clump's local frame."""
    rel = [r for r, _ in b.shape.members.values()]
    tip = max(rel, key=lambda r: (r - rel[0]).norm())
    d = max(rel, key=lambda r: (r - tip).norm()) - tip
    return d / d.norm()


def find_grains():
    GRAINS[:] = [
        (b.id, clump_axis(b) if b.isClump else None, b.state.mass) for b in O.bodies if not b.isClumpMember
    ]


def build(rng):
    n = int(CASE["n_clumps"])
    scales = rng.uniform(1.0 - POLY, 1.0 + POLY, n)
    L = math.sqrt(AREA1 * float(np.sum(scales**2)) / CASE["phi_initial"])
    O.periodic = True
    O.cell.setBox(L, L, LZ)
    mat = O.materials.append(
        yade.FrictMat(
            young=2.0 * (1.0 - CASE["poisson"] ** 2) * E_STAR,
            poisson=CASE["poisson"],
            density=1.0,
            frictionAngle=math.atan(CASE["mu_p"]),
        )
    )
    centres, radii = np.zeros((0, 2)), np.zeros(0)
    for s in sorted(scales, reverse=True):  # largest first: easier to place
        for _ in range(100000):
            c, t = rng.uniform(0.0, L, 2), rng.uniform(0.0, math.pi)
            pts = c[None, :] + s * Z_AXIS[:, None] * np.array([math.cos(t), math.sin(t)])[None, :]
            dv = pts[:, None, :] - centres[None, :, :]
            dv -= L * np.round(dv / L)
            gap = np.sqrt(np.einsum("ijk,ijk->ij", dv, dv)) - (0.5 * s + radii[None, :])
            if gap.size == 0 or gap.min() > 0.02:
                break
        else:
            raise RuntimeError("could not place the grains; lower phi_initial")
        centres, radii = np.vstack([centres, pts]), np.concatenate([radii, np.full(len(pts), 0.5 * s)])
        balls = [utils.sphere((p[0], p[1], 0.5 * LZ), 0.5 * s, material=mat) for p in pts]
        if len(balls) == 1:
            bid = O.bodies.append(balls[0])
        else:
            bid, _ = O.bodies.appendClumped(balls)
        st = O.bodies[bid].state
        st.mass = AREA1 * s**2  # rho_2 = 1: the lamina's area
        J = POLAR1 * s**4
        st.inertia = yade.Vector3(J, J, J)  # only the z moment acts: the in-plane rotations are blocked
        st.blockedDOFs = "zXY"


def engines():
    """Contacts (Hertz-Mindlin with viscous damping), the stress controller, the integrator."""
    mindlin = yade.Ip2_FrictMat_FrictMat_MindlinPhys(en=CASE["e_n"], es=CASE["e_n"])
    loop = yade.InteractionLoop(
        [yade.Ig2_Sphere_Sphere_ScGeom()], [mindlin], [yade.Law2_ScGeom_MindlinPhys_Mindlin()]
    )
    every = int(CASE["control_every"])
    return [
        yade.ForceResetter(),
        yade.InsertionSortCollider([yade.Bo1_Sphere_Aabb()], verletDist=CASE.get("verlet_dist", -0.5)),
        loop,
        yade.PyRunner(command="control()", iterPeriod=every, label="controller"),
        yade.NewtonIntegrator(damping=0.0),
    ]


def area():
    return O.cell.volume / LZ


def contact_stress():
    """Yade's Love-Weber stress (clump-centre branch vectors), per length: LZ sigma_3."""
    return LZ * np.array(utils.getStress())


def kinetic_stress():
    Lg = O.cell.velGrad
    K = np.zeros((3, 3))
    for bid, _, m in GRAINS:
        st = O.bodies[bid].state
        u = st.vel - Lg * st.pos
        K -= m * np.outer([u[0], u[1], u[2]], [u[0], u[1], u[2]])
    return K / area()


def fabric():
    """A = <p p> over the grains' in-plane axes (NaN for spheres)."""
    ps = [O.bodies[b].state.ori * ax for b, ax, _ in GRAINS if ax is not None]
    if not ps:
        return np.full((3, 3), np.nan)
    v = np.array([[p[0], p[1], p[2]] for p in ps])
    return v.T @ v / len(v)


def upright_and_small(H):
    """Whether the sheared cell may stay as it is (see shear_cell.needs_flip: the same rule)."""
    return H[1, 0] == 0.0 and H[1, 1] > 0.0 and abs(H[0, 1] / H[1, 1]) <= CASE.get("flip_at", 0.55)


def control():
    """Hold the normal stress: the in-plane isotropic rate (compression) or e_yy (shear)."""
    S = contact_stress()
    if STATE["phase"] == "compress":
        e = (-(S[0, 0] + S[1, 1]) / 2.0 - P) / P
        rate = CASE["compress_rate"]
        tau = CASE["control_tau"] * DT
        r = -rate * min(1.0, -e) if e < 0 else min(rate, e * P / (KN * tau))
        O.cell.velGrad = yade.Matrix3(r, 0, 0, 0, r, 0, 0, 0, 0)
        return
    rmax = CASE["max_dilation_rate"] * RATE
    r = max(-rmax, min(rmax, CASE["control_gain"] * RATE * (-S[1, 1] - STATE["yy_target"]) / P))
    O.cell.velGrad = yade.Matrix3(0, GDOT, 0, 0, r, 0, 0, 0, 0)
    if not upright_and_small(O.cell.hSize):
        O.cell.flipCell()


def strain():
    return RATE * (O.time - STATE["t_shear"]) if STATE["phase"] == "shear" else 0.0


def begin_shear():
    STATE.update(phase="shear", t_shear=O.time)
    O.cell.velGrad = yade.Matrix3(0, GDOT, 0, 0, 0, 0, 0, 0, 0)


COLS = (
    ["strain", "time", "iter", "phi", "gdot", "eyy"]
    + [f"{k}{i}{j}" for k in "SK" for i in (1, 2, 3) for j in (1, 2, 3)]
    + [f"A{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]
    + ["cpu"]
)


def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def record(fh):
    Sc, Sk = contact_stress(), kinetic_stress()
    # the controller sees the contact stress: aim it where the total normal stress is -P
    tot = -(Sc[1, 1] + Sk[1, 1])
    if tot > 0.2 * P and -Sc[1, 1] > 0.0:
        ratio = -Sc[1, 1] / tot
        STATE["ratio"] = 0.9 * STATE.get("ratio", ratio) + 0.1 * ratio
        STATE["yy_target"] = P * STATE["ratio"]
    phi = sum(m for _, _, m in GRAINS) / area()  # rho_2 = 1: mass = area
    vals = [strain(), O.time, O.iter, phi, GDOT, O.cell.velGrad[1, 1]]
    vals += list(Sc.ravel()) + list(Sk.ravel()) + list(fabric().ravel()) + [cpu()]
    fh.write(",".join(f"{v:.10g}" for v in vals) + "\n")
    fh.flush()
    return Sc + Sk


def dump(name, data):
    with open(os.path.join(OUT, name + ".tmp"), "w") as fh:
        json.dump(data, fh, indent=1)
    os.replace(os.path.join(OUT, name + ".tmp"), os.path.join(OUT, name))


def save_checkpoint(n_rows, used):
    O.save(os.path.join(OUT, "state.tmp.yade.gz"))
    os.replace(os.path.join(OUT, "state.tmp.yade.gz"), os.path.join(OUT, "state.yade.gz"))
    dump("progress.json", {"state": STATE, "n_samples": n_rows, "cpu_s": used, "iter": O.iter})


def start():
    """Resume from a checkpoint, continue a parent's final state, or build; returns (rows, cpu before)."""
    samples = os.path.join(OUT, "samples.csv")
    prog = os.path.join(OUT, "progress.json")
    if os.path.exists(prog) and os.path.exists(os.path.join(OUT, "state.yade.gz")):
        with open(prog) as fh:
            p = json.load(fh)
        O.load(os.path.join(OUT, "state.yade.gz"))
        STATE.update(p["state"])
        with open(samples) as fh:
            keep = fh.readlines()[: p["n_samples"] + 1]
        with open(samples, "w") as fh:
            fh.writelines(keep)
        print(f"[shear_cell_2d] resumed at iter {O.iter}")
        return p["n_samples"], p["cpu_s"]
    parent = CASE.get("parent")
    if parent:  # continue the parent's final state, with its controller's kinetic correction
        O.load(os.path.join(parent, "final.yade.gz"))
        with open(os.path.join(parent, "done.json")) as fh:
            ratio = json.load(fh)["state"]["ratio"]
        STATE.update(ratio=ratio, yy_target=P * ratio)
        begin_shear()
    else:
        build(np.random.default_rng(int(CASE["seed"])))
        STATE.update(phase="compress", yy_target=P)
    with open(samples, "w") as fh:
        fh.write(",".join(COLS) + "\n")
    return 0, 0.0


def main():
    t0 = time.time()
    n_rows, cpu_before = start()
    find_grains()
    old = [e for e in O.engines if isinstance(e, yade.NewtonIntegrator)]
    O.engines = engines()
    if old:  # a fresh integrator would apply the whole velGrad at its first step (homoDeform)
        O.engines[-1].prevVelGrad = old[0].prevVelGrad
    O.dt = DT
    per_sample = max(1, round(CASE["sample_strain"] / (RATE * DT)))
    total, next_ckpt = CASE["strain_transient"] + CASE["strain_average"], strain() + CASE["checkpoint_strain"]
    status, c0 = 0, cpu()
    with open(os.path.join(OUT, "samples.csv"), "a") as fh:
        while STATE["phase"] == "compress":
            O.run(200, True)
            S = contact_stress()
            if abs(-(S[0, 0] + S[1, 1]) / 2.0 - P) < 0.05 * P:
                begin_shear()
        while strain() < total - 1e-9:
            O.run(per_sample, True)
            if not np.all(np.isfinite(record(fh))):
                raise RuntimeError("non-finite stress: the run blew up")
            n_rows += 1
            used = cpu_before + cpu() - c0
            if strain() >= next_ckpt or used > CASE["max_cpu_s"]:
                save_checkpoint(n_rows, used)
                next_ckpt += CASE["checkpoint_strain"]
            if used > CASE["max_cpu_s"]:
                status = 3
                break
    used = cpu_before + cpu() - c0
    if status == 0:
        O.save(os.path.join(OUT, "final.yade.gz"))
        z = [O.bodies[b].state.pos[2] for b, _, _ in GRAINS]
        dump(
            "done.json",
            {
                "state": STATE,
                "n_samples": n_rows,
                "cpu_s": used,
                "iter": O.iter,
                "dt": DT,
                "gdot": GDOT,
                "d_v": D_A,  # the length of I (analysis.steady_state reads d_v): here area-equivalent
                "area": AREA1,
                "n_members": len(Z_AXIS),
                "n_grains": len(GRAINS),
                "thickness": LZ,
                "z_spread": float(max(z) - min(z)),
                "yade": yade.config.version,
                "wall_s": time.time() - t0,
            },
        )
    print(f"[shear_cell_2d] status {status}, strain {strain():.3f}, iter {O.iter}, cpu {used:.1f} s")
    sys.stdout.flush()
    os._exit(status)


main()

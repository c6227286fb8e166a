# Yade script: does a contact law give the same force across a sheared periodic boundary?
#
# Usage:  nice -n 19 yade -n -j1 -x check_periodic_law.py
#
# Two spheres in slight oblique overlap move with the affine velocity of simple shear
# (v = gdot x2 e1, O.cell.velGrad, homoDeform = 2). The pair is placed once inside the cell and
# once straddling the boundary y = 0 / y = H; a law that accounts for the velocity of the
# periodic image gives the same force in both. Prints one line per law and exits with status 1
# if the law used by shear_cell.py (Mindlin) fails. Yade 2023.02a: Mindlin and CundallStrack
# agree to round-off; Law2_ScGeom_ViscElPhys_Basic does not (its damping sees the image's
# velocity without the shift gdot H).
import sys

from yade import (
    Bo1_Sphere_Aabb,
    ForceResetter,
    FrictMat,
    Ig2_Sphere_Sphere_ScGeom,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Ip2_FrictMat_FrictMat_MindlinPhys,
    Ip2_ViscElMat_ViscElMat_ViscElPhys,
    Law2_ScGeom_FrictPhys_CundallStrack,
    Law2_ScGeom_MindlinPhys_Mindlin,
    Law2_ScGeom_ViscElPhys_Basic,
    Matrix3,
    NewtonIntegrator,
    O,
    Vector3,
    ViscElMat,
    utils,
)

GDOT = 0.1


def force(law, y_a, y_b):
    O.reset()
    O.periodic = True
    O.cell.setBox(10, 10, 10)
    if law == "viscel":
        mat = ViscElMat(young=2000, poisson=0.5, en=0.5, et=1.0, density=1, frictionAngle=0.4)
        phys, law2 = Ip2_ViscElMat_ViscElMat_ViscElPhys(), Law2_ScGeom_ViscElPhys_Basic()
    elif law == "cundall":
        mat = FrictMat(young=2000, poisson=0.5, density=1, frictionAngle=0.4)
        phys, law2 = Ip2_FrictMat_FrictMat_FrictPhys(), Law2_ScGeom_FrictPhys_CundallStrack()
    else:
        mat = FrictMat(young=2000, poisson=0.3, density=1, frictionAngle=0.4)
        phys, law2 = Ip2_FrictMat_FrictMat_MindlinPhys(en=0.5, es=0.5), Law2_ScGeom_MindlinPhys_Mindlin()
    m = O.materials.append(mat)
    a = O.bodies.append(utils.sphere((5, y_a, 5), 0.5, material=m))
    O.bodies.append(utils.sphere((5.5, y_b, 5), 0.5, material=m))
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb()]),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [phys], [law2]),
        NewtonIntegrator(damping=0),
    ]
    O.dt = 1e-4
    O.cell.velGrad = Matrix3(0, GDOT, 0, 0, 0, 0, 0, 0, 0)
    O.step()
    for b in O.bodies:
        b.state.vel = Vector3(GDOT * b.state.pos[1], 0, 0)
    O.step()
    O.step()
    return O.forces.f(a)


failed = False
for law in ("mindlin", "cundall", "viscel"):
    inside, across = force(law, 5.45, 4.6), force(law, 0.45, 9.6)
    err = (inside - across).norm() / inside.norm()
    print(
        f"[check_periodic_law] {law}: inside {inside}, across the boundary {across}, "
        f"relative difference {err:.2e}"
    )
    failed |= law == "mindlin" and err > 1e-8
sys.stdout.flush()
import os  # noqa: E402

os._exit(1 if failed else 0)

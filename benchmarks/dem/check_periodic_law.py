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
import os
import sys

from yade import (
    FrictMat,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Ip2_ViscElMat_ViscElMat_ViscElPhys,
    Law2_ScGeom_FrictPhys_CundallStrack,
    Law2_ScGeom_ViscElPhys_Basic,
    O,
    ViscElMat,
    utils,
)

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: see yade_common.py
from yade_common import mindlin, sphere_engines, start_affine_shear  # noqa: E402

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
        phys, law2 = mindlin(0.5)
    m = O.materials.append(mat)
    a = O.bodies.append(utils.sphere((5, y_a, 5), 0.5, material=m))
    O.bodies.append(utils.sphere((5.5, y_b, 5), 0.5, material=m))
    O.engines = sphere_engines(phys, law2)
    start_affine_shear(GDOT)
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
os._exit(1 if failed else 0)

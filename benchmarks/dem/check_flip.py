# Yade script: is a contact unchanged when O.cell.flipCell() rotates the basis of a flat sheared cell?
#
# Usage:  nice -n 19 yade -n -j1 -x check_flip.py
#
# shear_cell.py lets Yade reduce the sheared periodic cell with O.cell.flipCell(). For a cell
# flatter than H11 = 0.866 Lx, Yade 2023.02a's flipCell, which works column by column,
# subtracts the second base vector from the first before it shifts the second: the result
# is an equivalent basis that is no longer upright (first vector (Lx - H01, -H11, 0)), and
# later reductions can make H11 = 0. The first production attempt at I = 0.01 for Q = 5 died
# there: the old flip test divided by H11. This script shears a pair of overlapping spheres
# across the periodic boundary of such a cell (Mindlin, as in production) and compares the
# force on one sphere after some steps, with flipCell() called at every step from the first
# on (as shear_cell.py does once the cell is not upright) and without flips. Prints the
# cells and the forces; exits with status 1 if they differ by more than 1e-8 or the flip did
# not leave the upright basis.
import os
import sys

from yade import FrictMat, Matrix3, O, utils

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))  # yade -x: see yade_common.py
from yade_common import mindlin, sphere_engines, start_affine_shear  # noqa: E402

GDOT, LX, H11 = 0.1, 10.0, 8.0  # H11 / LX = 0.8 < 0.866
H01 = 0.57 * H11  # just past the point where flipCell swaps the columns


def run(flip):
    O.reset()
    O.periodic = True
    O.cell.hSize = Matrix3(LX, H01, 0, 0, H11, 0, 0, 0, LX)
    m = O.materials.append(FrictMat(young=2000, poisson=0.3, density=1, frictionAngle=0.0))
    a = O.bodies.append(utils.sphere((5.0, 0.45, 5.0), 0.5, material=m))
    # b's periodic image at (5.5, -0.40, 5): the pair straddles the boundary y = 0 / y = H11
    O.bodies.append(utils.sphere((5.5 + H01, H11 - 0.40, 5.0), 0.5, material=m))
    O.engines = sphere_engines(*mindlin(0.5))
    start_affine_shear(GDOT)
    before = Matrix3(O.cell.hSize)
    for _ in range(20):
        if flip:
            O.cell.flipCell()
        O.step()
    return O.forces.f(a), before, Matrix3(O.cell.hSize), O.interactions.countReal()


f0, h0, _, n0 = run(False)
f1, h1, h2, n1 = run(True)
err = (f0 - f1).norm() / f0.norm()
rotated = h2[1, 0] != 0.0  # no longer (Lx, 0, 0), (H01, H11, 0), (0, 0, Lz)
print(f"[check_flip] cell before the flip {h1}, after {h2} (rotated: {rotated})")
print(
    f"[check_flip] force without flip {f0} ({n0} contact), "
    f"with flip {f1} ({n1}); relative difference {err:.2e}"
)
sys.stdout.flush()
os._exit(0 if err < 1e-8 and rotated and n0 == n1 == 1 else 1)

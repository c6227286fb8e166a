# Yade helpers shared by the scripts run with `yade -x` (shear_cell.py, check_flip.py,
# check_periodic_law.py): the engine list of a periodic sphere (or clump) packing, the
# production contact law and the start of an affine simple shear v = gdot x2 e1.
#
# `yade -x SCRIPT` sets sys.argv[0] to the script's path but __file__ to the yade executable
# and does not put the script's folder on sys.path; a script imports this module after
#     sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from yade import (
    Bo1_Sphere_Aabb,
    ForceResetter,
    Ig2_Sphere_Sphere_ScGeom,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_FrictMat_FrictMat_MindlinPhys,
    Law2_ScGeom_MindlinPhys_Mindlin,
    Matrix3,
    NewtonIntegrator,
    O,
    Vector3,
)


def mindlin(e_n):
    """The production contact law: Hertz-Mindlin, viscous damping of restitution e_n (normal and shear)."""
    return Ip2_FrictMat_FrictMat_MindlinPhys(en=e_n, es=e_n), Law2_ScGeom_MindlinPhys_Mindlin()


def sphere_engines(phys, law, extra=(), **collider):
    """Reset forces, collide (keywords to InsertionSortCollider), the contact law, `extra`, integrate.

    NewtonIntegrator comes last (shear_cell.py carries its prevVelGrad over on a resume) and
    has no numerical damping: the dissipation is the contact law's.
    """
    return [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb()], **collider),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom()], [phys], [law]),
        *extra,
        NewtonIntegrator(damping=0.0),
    ]


def simple_shear(gdot):
    """The cell's velocity gradient of v = gdot x2 e1 (O.cell.velGrad)."""
    return Matrix3(0, gdot, 0, 0, 0, 0, 0, 0, 0)


def start_affine_shear(gdot, dt=1e-4):
    """Shear the cell at gdot and, after the first step, give every body the affine velocity."""
    O.dt = dt
    O.cell.velGrad = simple_shear(gdot)
    O.step()
    for b in O.bodies:
        b.state.vel = Vector3(gdot * b.state.pos[1], 0, 0)

"""A 2-D channel [0, L] x [0, H] around a cylindrical obstacle, meshed by gmsh.

Writes the mesh of :func:`granular_fem.fem.geometries.obstacle_channel_model`
as a ``.msh`` file: curves "bottom" (y = 0), "top" (y = H), "left" (x = 0),
"right" (x = L), "obstacle", surface "granular"; "right" meshed as the
periodic image of "left" unless ``--no-periodic`` (inflow/outflow, as the
towed cylinder of ``granular_fem.scenes.obstacle_channel`` needs).

    python meshes/obstacle_channel.py --h 0.05 -o channel.msh
    python meshes/obstacle_channel.py --length 3 --radius 0.1 --h-obstacle 0.02 --no-periodic
"""

from __future__ import annotations

from granular_fem.fem.geometries import command_line, obstacle_channel_model
from granular_fem.fem.meshes import write_msh

if __name__ == "__main__":
    cli = command_line(obstacle_channel_model, "obstacle_channel.msh", description=__doc__.splitlines()[0])
    args = vars(cli.parse_args())
    args["centre"] = tuple(args["centre"]) if args["centre"] else None
    print(write_msh(obstacle_channel_model, args.pop("output"), **args))

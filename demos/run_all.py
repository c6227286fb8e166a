"""The main job: run every reference scene on its built-in mesh, serially.

Each scene is a short script in this folder; this runner calls them in turn
(``--quick`` passes through) and stops at the first failure. In parallel, run
a scene itself: ``mpirun -n 2 .venv/bin/python demos/<scene>.py``.
"""

from __future__ import annotations

import pathlib
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent

# the reference scenes, in the order of the thesis, as they exist today
SCENES = ["calibrate_3d.py", "shear_channel_2d.py"]


def main(argv: list[str]) -> int:
    for name in SCENES:
        script = HERE / name
        t0 = time.perf_counter()
        print(f"=== {name}", flush=True)
        rc = subprocess.call([sys.executable, str(script), *argv])
        print(f"=== {name}: exit {rc} after {time.perf_counter() - t0:.1f} s", flush=True)
        if rc != 0:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

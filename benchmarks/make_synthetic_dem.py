"""Write (or check) the SYNTHETIC 3-D DEM data set of the calibration scene.

The data and their generating parameters are
:mod:`granular_fem.verification.synthetic_dem`.

    .venv/bin/python benchmarks/make_synthetic_dem.py             # writes the CSV
    .venv/bin/python benchmarks/make_synthetic_dem.py --check     # fails if it is stale
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from granular_fem.verification.synthetic_dem import OUT, csv_text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "--check", action="store_true", help="exit 1 if the file differs from what would be written"
    )
    args = ap.parse_args(argv)
    text = csv_text()
    if args.check:
        same = args.out.exists() and args.out.read_text() == text
        print(f"{args.out}: {'up to date' if same else 'STALE (rerun without --check)'}")
        return 0 if same else 1
    args.out.write_text(text)
    print(f"wrote {args.out} ({text.count(chr(10))} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

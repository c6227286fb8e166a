#!/usr/bin/env bash
# Set up granular_fem on Debian 12 or 13 as root: Debian's dolfinx and tools,
# then .venv (with Debian's site packages visible) holding the package, editable.
# Idempotent: a stamp in .venv records what was installed; a second run is quick.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
say() { printf '[setup] %s\n' "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }

[ -r /etc/debian_version ] || die "this is not a Debian system; granular_fem's set-up needs Debian 12 (bookworm) or 13 (trixie)."
. /etc/os-release
case "${VERSION_CODENAME:-}" in
  bookworm) DEB=12 ;;
  trixie) DEB=13 ;;
  *) die "Debian '${VERSION_CODENAME:-unknown}' is not supported; use Debian 12 (bookworm, dolfinx 0.5.2) or 13 (trixie, dolfinx 0.9.0)." ;;
esac

APT_PKGS="python3-dolfinx python3-dolfinx-real python3-dolfinx-mpc python3-venv python3-pip python3-pytest python3-scipy
python3-matplotlib python3-meshio python3-gmsh python3-h5py openmpi-bin libopenmpi-dev build-essential yade
xvfb libegl1 libegl-mesa0"
# off-screen PNGs (granular_fem.fem.quicklook): the PyPI vtk wheel (Debian 12) renders through
# EGL (libegl1, libegl-mesa0); Debian 13's VTK needs an X server, a private Xvfb (xvfb)
PIP_PKGS="ruff mypy==2.4.1"  # the linter/formatter and the type checker that .ci/run runs
if [ "$DEB" = 13 ]; then APT_PKGS="$APT_PKGS python3-pyvista"; else PIP_PKGS="$PIP_PKGS pyvista"; fi

STAMP=.venv/.granular_fem-setup
WANT=$(printf '%s\n' "$DEB" "$APT_PKGS" "$PIP_PKGS" "$(sha1sum pyproject.toml scripts/setup.sh)" | sha1sum | cut -d' ' -f1)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ] && [ -x .venv/bin/python ]; then
  exit 0
fi

missing=""
for p in $APT_PKGS; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  [ "$(id -u)" = 0 ] || die "Debian packages are missing ($missing ); run this as root (or: sudo apt-get install$missing)."
  say "Debian $DEB: installing$missing (apt-get; a few minutes on a fresh machine)"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/tmp/granular_fem-apt.log 2>&1 || { tail -5 /tmp/granular_fem-apt.log >&2; die "apt-get update failed: the Debian archive cannot be reached (log: /tmp/granular_fem-apt.log)."; }
  # shellcheck disable=SC2086
  apt-get install -y -qq --no-install-recommends $missing >>/tmp/granular_fem-apt.log 2>&1 || {
    tail -5 /tmp/granular_fem-apt.log >&2
    die "apt-get could not install:$missing (log: /tmp/granular_fem-apt.log)."; }
else
  say "Debian $DEB: all Debian packages present"
fi

if [ ! -x .venv/bin/python ]; then
  say "creating .venv from /usr/bin/python3 with --system-site-packages (so Debian's dolfinx is visible)"
  /usr/bin/python3 -m venv --system-site-packages .venv || die "could not create .venv with /usr/bin/python3 -m venv"
fi
say "installing granular_fem (editable) and from PyPI: $PIP_PKGS"
# Debian's numpy, scipy and matplotlib are what dolfinx was built against:
# a PyPI package must not replace them inside the venv.
.venv/bin/python -c 'import numpy, scipy, matplotlib as m; print(f"numpy=={numpy.__version__}\nscipy=={scipy.__version__}\nmatplotlib=={m.__version__}")' > .venv/constraints.txt
# shellcheck disable=SC2086
.venv/bin/python -m pip install -q --disable-pip-version-check --no-build-isolation -c .venv/constraints.txt -e . $PIP_PKGS >/tmp/granular_fem-pip.log 2>&1 || {
  tail -5 /tmp/granular_fem-pip.log >&2
  die "pip could not install granular_fem or $PIP_PKGS (log: /tmp/granular_fem-pip.log); is PyPI reachable?"; }
.venv/bin/python - <<'PY' || die "the venv cannot import dolfinx: check python3-dolfinx-real"
import mpi4py, dolfinx, granular_fem
PY
echo "$WANT" > "$STAMP"
say "done: $(.venv/bin/python -c 'import dolfinx, sys; print("dolfinx", dolfinx.__version__, "Python", sys.version.split()[0])')"

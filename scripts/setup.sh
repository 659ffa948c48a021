#!/usr/bin/env bash
# Installs what is missing on a Debian 12/13 machine (as root) and prepares .venv with csl-fem installed
# in editable mode on top of Debian's own python3 packages. Idempotent: a second run does nothing new.
set -euo pipefail
cd "$(dirname "$0")/.."
PKGS="python3-dolfinx python3-petsc4py python3-mpi4py python3-numba python3-gmsh python3-meshio python3-scipy \
python3-pytest python3-pytest-xdist python3-matplotlib python3-h5py python3-tqdm python3-threadpoolctl \
libopenblas0-pthread python3-venv python3-pip mpi-default-bin"
missing=""
for p in $PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  echo "[setup] installing:$missing"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing
fi
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv (system site packages)"
  /usr/bin/python3 -m venv --system-site-packages .venv
fi
here=$(pwd)
if ! (cd / && "$here/.venv/bin/python" -c "import csl_fem, sys; sys.exit(0 if csl_fem.__file__.startswith('$here/') else 1)") 2>/dev/null; then
  echo "[setup] installing csl-fem (editable)"
  .venv/bin/python -m pip install -q --no-deps --no-build-isolation -e .
fi

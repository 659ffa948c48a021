#!/usr/bin/env bash
# README command 2: install what is missing, then run the test suite (slow validation runs and the further MPI
# variants excluded: -m slow, -m mpi_full run them). One pytest worker per core (pytest-xdist), each test file on
# one worker (its module fixtures computed once).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
exec .venv/bin/python -m pytest -q -n auto --dist loadfile "$@"

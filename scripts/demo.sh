#!/usr/bin/env bash
# README command 1: install what is missing, then run the main job on a small default scene.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/csl-fem demo --out out/demo "$@"

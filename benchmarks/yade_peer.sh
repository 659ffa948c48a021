#!/usr/bin/env bash
# Peer reference: Yade's CPM model (CpmMat) throughput, via /work/shared/bench/yade_cpm_throughput.py
# (a uniaxial tension test of a 100 mm cube of spheres; prints one JSON line per run).
#
#   YADE_RADIUS=1.05e-3 YADE_STEPS=300 YADE_REPEAT=3 bash benchmarks/yade_peer.sh
#
# Runs -j1 then -j2 (OpenMP threads), YADE_REPEAT times each, and prints the JSON lines (plus "load" and
# "date" fields added here). YADE_RADIUS = 1.05e-3 m gives ~108 000 cohesive contacts (~ the 107 000 struts of
# the 100 mm lattice cube). Install: apt-get install -y yade (Debian package; `which yade`).
set -euo pipefail
script=${YADE_SCRIPT:-/work/shared/bench/yade_cpm_throughput.py}
radius=${YADE_RADIUS:-1.05e-3}
steps=${YADE_STEPS:-300}
repeat=${YADE_REPEAT:-3}
threads=${YADE_THREADS:-"1 2"}
command -v yade >/dev/null || { echo "yade not installed (apt-get install -y yade)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp "$script" "$work/cpm_throughput.py"
cd "$work"
for j in $threads; do
  for ((r = 1; r <= repeat; r++)); do
    load=$(cut -d' ' -f1-3 /proc/loadavg)
    line=$(YADE_RADIUS=$radius YADE_STEPS=$steps yade -n -x -j"$j" cpm_throughput.py 2>/dev/null | grep '^{' | tail -n 1)
    [ -n "$line" ] || { echo "yade run -j$j produced no result" >&2; exit 1; }
    echo "${line%\}}, \"load_before\": \"$load\", \"date\": \"$(date -Is)\", \"yade_version\": \"$(yade --version 2>/dev/null | head -n1 | sed 's/Yade version: //;s/ *$//')\"}"
  done
done

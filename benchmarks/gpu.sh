#!/usr/bin/env bash
# The benchmarks for the day a GPU is at hand (runs unchanged on a CPU, more slowly):
# the DEM on the peer's bed and its copies up to ~1e5 spheres, the gas solver, the coupled
# step, and one quickstart-sized coupled run; each prints its tables and jax.devices().
# About 8 minutes on one GPU (budgeted per part with `timeout`; a part that runs out of
# time is reported and the next one starts).
#
#   bash benchmarks/gpu.sh [PYTHON]
#
# PYTHON defaults to the python on PATH (the one with fibrejax and JAX for the device).
# The peer's bed is read from $FIBREJAX_PEER_DIR (default ../shared/peer from the
# repository root); LAMMPS is not run here.
set -uo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PY=${1:-python}
cd "$REPO"
export PYTHONPATH="$REPO${PYTHONPATH:+:$PYTHONPATH}"
part() {   # part SECONDS TITLE CMD...
  local budget=$1 title=$2; shift 2
  echo; echo "=== $title (at most ${budget} s) ==="
  local t0=$SECONDS
  timeout "$budget" "$@"; local rc=$?
  [ $rc -eq 124 ] && echo "(stopped after ${budget} s)"
  echo "=== $title: $((SECONDS - t0)) s, exit $rc ==="
}
part 200 "DEM: the peer's bed and 10x it, float32 and float64" \
  "$PY" benchmarks/bench_dem.py --scene peer --sizes 10368,103680 --steps 1000 --repeat 3 \
  --no-lammps
part 60 "gas solver" "$PY" benchmarks/bench_gas.py --precision float32
part 140 "coupled step, deposited beds of 100-400 fibres" \
  "$PY" benchmarks/bench_coupled.py --fibres 100,200,400 --hold 0.05 --steps 20 --repeat 3
part 80 "one quickstart-sized coupled run (240 fibres, 0.1 s at U = 1.2 m/s)" \
  "$PY" benchmarks/bench_coupled.py --fibres 240 --hold 0.1 --steps 20 --repeat 1 --no-profile

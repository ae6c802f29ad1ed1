#!/usr/bin/env bash
# Set up the LAMMPS peer of benchmarks/bench_dem.py and, optionally, settle a fresh bed.
#
#   bash benchmarks/lammps/run_peer.sh [WORKDIR] [SETTLE_STEPS] [TIMED_STEPS]
#
# 1. Makes the venv with LAMMPS through pip (`pip install "lammps[mpi]" numpy`: the wheel has the
#    BPM and GRANULAR packages and its own MPI; numpy is for the peer's gen_fibres.py) in
#    $FIBREJAX_LAMMPS_VENV, default .venv-lammps in the repository root, unless it is there.
#    bench_dem.py finds LAMMPS there (or with --lammps-venv) and times it itself, beside
#    fibrejax, on the peer's settled bed.
# 2. With SETTLE_STEPS > 0 (default 0), also does the peer's whole protocol in WORKDIR
#    (default: a new temporary directory): generates the 1,728 fibres, settles them
#    (300,000 steps of 1e-6 s at 4.4e7 Pa reproduce the peer's bed, ~25 min on 1 rank) and
#    times TIMED_STEPS steps (default 20,000) of the settled bed on 1 and 2 MPI ranks.
#
# The peer's inputs are read from $FIBREJAX_PEER_DIR, default ../shared/peer relative to the
# repository root; they are not part of this repository and are copied to WORKDIR.
set -euo pipefail
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
WORK=${1:-}
SETTLE=${2:-0}
STEPS=${3:-20000}
PEER=${FIBREJAX_PEER_DIR:-$REPO/../shared/peer}
LMPVENV=${FIBREJAX_LAMMPS_VENV:-$REPO/.venv-lammps}

if [ ! -x "$LMPVENV/bin/lmp" ]; then
  python3 -m venv "$LMPVENV"
  "$LMPVENV/bin/pip" install -q "lammps[mpi]"
fi
"$LMPVENV/bin/python" -c "import numpy" 2>/dev/null || "$LMPVENV/bin/pip" install -q numpy
echo "LAMMPS: $LMPVENV/bin/lmp"
[ "$SETTLE" -gt 0 ] || exit 0

export PATH="$LMPVENV/bin:$PATH"
MPIRUN=$(command -v mpirun || command -v mpiexec || true)
WORK=${WORK:-$(mktemp -d -t lmp_peer.XXXXXX)}
mkdir -p "$WORK"
cp "$PEER"/*.lmp "$PEER"/*.py "$WORK"/
cd "$WORK"
[ -f fibres_bpm.data ] || "$LMPVENV/bin/python" gen_fibres.py 1728

common=(-var Ec 4.4e7 -var Eb 4.4e7 -var dt 1e-6)
if [ ! -f settled_fibres.data ]; then
  # settle on 2 ranks if MPI is there (half the wall time), like the peer's README
  if [ -n "$MPIRUN" ]; then
    "$MPIRUN" -np 2 lmp -in in.fibres.px.lmp -var data fibres_bpm.data "${common[@]}" \
      -var nsteps "$SETTLE" -var wdata settled_fibres.data -var wflag 1 \
      -var cdump settle_contacts.dump -log settle.log > /dev/null
  else
    lmp -in in.fibres.lmp -var data fibres_bpm.data "${common[@]}" \
      -var nsteps "$SETTLE" -var wdata settled_fibres.data -var wflag 1 \
      -var cdump settle_contacts.dump -log settle.log > /dev/null
  fi
fi
lmp -in in.fibres.lmp -var data settled_fibres.data "${common[@]}" -var nsteps "$STEPS" \
  -var cdump timed_1rank.dump -log lammps_fibres_1rank.log > /dev/null
if [ -n "$MPIRUN" ]; then
  "$MPIRUN" -np 2 lmp -in in.fibres.px.lmp -var data settled_fibres.data "${common[@]}" \
    -var nsteps "$STEPS" -var cdump timed_2rank.dump -log lammps_fibres_2rank.log > /dev/null
fi
"$LMPVENV/bin/python" count_contacts.py timed_1rank.dump || true
grep -h "Loop time" lammps_fibres_*rank.log
echo "logs: $WORK/lammps_fibres_1rank.log $WORK/lammps_fibres_2rank.log"

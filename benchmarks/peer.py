"""The LAMMPS peer of the DEM benchmark: where its inputs are, its settled bed, and timed runs.

The peer's inputs (LAMMPS input files and the settled bed it wrote) are not part of this
repository. They are found in, in this order: the ``peer_dir`` argument (``--peer-dir``),
the environment variable ``FIBREJAX_PEER_DIR``, or ``../shared/peer`` relative to the
repository root. LAMMPS itself is the pip wheel (``pip install "lammps[mpi]"``: it has
the BPM and GRANULAR packages and its own MPI) in a separate virtual environment:
``--lammps-venv``, ``FIBREJAX_LAMMPS_VENV``, or ``.venv-lammps`` in the repository root
(``benchmarks/lammps/run_peer.sh`` creates it). Nothing of LAMMPS or of the peer is copied
into the repository: a run copies the inputs into a scratch directory and runs there.

:func:`read_bed` turns the peer's data file (atom_style bpm/sphere) into fibrejax's
[F, n, 3] arrays; :func:`lammps_run` times ``steps`` steps of the peer's input on that bed
on 1 or 2 MPI ranks and returns LAMMPS' own "Loop time" (set-up and file reading excluded).
"""
from __future__ import annotations

import gzip
import os
import re
import shutil
import subprocess

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BED_FILE = "settled_fibres_paper_orientation.data.gz"
INPUTS = ("in.fibres.lmp", "in.fibres.px.lmp", "params.lmp", "contact.lmp")


def peer_dir(arg: str | None = None) -> str:
    """The directory of the peer's inputs (argument, $FIBREJAX_PEER_DIR, ../shared/peer)."""
    path = arg or os.environ.get("FIBREJAX_PEER_DIR") or os.path.join(REPO, "..", "shared", "peer")
    return os.path.normpath(path)


def lammps_venv(arg: str | None = None) -> str:
    """The virtual environment holding LAMMPS (argument, $FIBREJAX_LAMMPS_VENV, .venv-lammps)."""
    path = arg or os.environ.get("FIBREJAX_LAMMPS_VENV") or os.path.join(REPO, ".venv-lammps")
    return os.path.normpath(path)


# --------------------------------------------------------------------------- the bed
def read_lammps_data(path: str):
    """Box, atoms, velocities and bonds of a LAMMPS data file (plain or .gz).

    Returns (lo [3], hi [3], atoms {id: (mol, x [3], image [3])}, velocities {id: [6]},
    bonds [(id1, id2)]) for atom_style bpm/sphere (``id mol type diameter density x y z
    ix iy iz``; velocities ``id vx vy vz wx wy wz``).
    """
    opener = gzip.open if path.endswith(".gz") else open
    lo, hi = np.zeros(3), np.zeros(3)
    atoms, vel, bonds = {}, {}, []
    section = None
    with opener(path, "rt") as f:
        next(f)                                  # the title line
        for line in f:
            words = line.split("#")[0].split()
            if not words:
                continue
            if words[0] in ("Atoms", "Velocities", "Bonds"):
                section = words[0]
                continue
            if len(words) <= 2 and words[0][0].isalpha():   # another section (Masses ...)
                section = "other"
                continue
            if section is None:
                if len(words) == 4 and words[2] in ("xlo", "ylo", "zlo"):
                    a = "xyz".index(words[2][0])
                    lo[a], hi[a] = float(words[0]), float(words[1])
            elif section == "Atoms":
                atoms[int(words[0])] = (int(words[1]), np.array(words[5:8], float),
                                        np.array(words[8:11], int))
            elif section == "Velocities":
                vel[int(words[0])] = np.array(words[1:7], float)
            elif section == "Bonds":
                bonds.append((int(words[2]), int(words[3])))
    return lo, hi, atoms, vel, bonds


def read_bed(path: str):
    """The peer's bed as fibres: (x, v, w [F, n, 3] in m, m/s, rad/s; box lengths [3], m).

    A fibre is a mol id; its spheres are ordered along the chain of its bonds from the
    end with the smaller atom id, positions unwrapped by the image flags and shifted so
    that the box starts at the origin (fibrejax's box is [0, L)).
    """
    lo, hi, atoms, vel, bonds = read_lammps_data(path)
    partners: dict[int, list[int]] = {}
    for a, b in bonds:
        partners.setdefault(a, []).append(b)
        partners.setdefault(b, []).append(a)
    members: dict[int, list[int]] = {}
    for i, (mol, _, _) in atoms.items():
        members.setdefault(mol, []).append(i)
    L = hi - lo
    chains = []
    for mol in sorted(members):
        ids = members[mol]
        ends = sorted(i for i in ids if len(partners.get(i, ())) <= 1)
        chain, prev = [ends[0]], None
        while len(chain) < len(ids):
            nxt = [j for j in partners[chain[-1]] if j != prev]
            prev = chain[-1]
            chain.append(nxt[0])
        chains.append(chain)
    n = {len(c) for c in chains}
    if len(n) != 1:
        raise ValueError(f"{path}: fibres of different lengths {sorted(n)}")
    x = np.array([[atoms[i][1] + atoms[i][2] * L - lo for i in c] for c in chains])
    vw = np.array([[vel.get(i, np.zeros(6)) for i in c] for c in chains])
    return x, vw[..., :3], vw[..., 3:], L


# --------------------------------------------------------------------------- LAMMPS runs
_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def parse_loop_time(text: str):
    """(ranks, atoms, steps, seconds) of the last 'Loop time of ...' line of a LAMMPS log."""
    found = None
    for m in _LOOP.finditer(text):
        found = (int(m.group(2)), int(m.group(4)), int(m.group(3)), float(m.group(1)))
    if found is None:
        raise ValueError("no 'Loop time of ...' line in this LAMMPS log")
    return found


def prepare_workdir(workdir: str, peer: str) -> str:
    """Copy the peer's inputs and its bed (decompressed) into ``workdir``; returns the data file."""
    os.makedirs(workdir, exist_ok=True)
    for name in INPUTS:
        shutil.copy(os.path.join(peer, name), workdir)
    data = os.path.join(workdir, BED_FILE[:-3])
    if not os.path.exists(data):
        with gzip.open(os.path.join(peer, BED_FILE), "rb") as src, open(data, "wb") as dst:
            shutil.copyfileobj(src, dst)
    return data


def lammps_available(venv: str) -> bool:
    return os.access(os.path.join(venv, "bin", "lmp"), os.X_OK)


def lammps_run(workdir: str, venv: str, data: str, steps: int, ranks: int = 1,
               E: float = 4.4e7, dt: float = 1e-6):
    """Time ``steps`` steps of the peer's input on the bed ``data``: (ranks, atoms, steps, s).

    One rank runs in.fibres.lmp; two run in.fibres.px.lmp (the box split along x) under
    the wheel's mpirun. The time is LAMMPS' "Loop time" of the run.
    """
    lmp = os.path.join(venv, "bin", "lmp")
    script = "in.fibres.lmp" if ranks == 1 else "in.fibres.px.lmp"
    log = os.path.join(workdir, f"bench_{ranks}rank.log")
    cmd = [lmp, "-in", script, "-var", "data", data, "-var", "Ec", str(E), "-var", "Eb", str(E),
           "-var", "dt", str(dt), "-var", "nsteps", str(steps), "-var", "thermoN", str(steps),
           "-var", "cdump", os.path.join(workdir, f"bench_{ranks}rank.dump"), "-log", log,
           "-screen", "none"]
    if ranks > 1:
        mpirun = os.path.join(venv, "bin", "mpirun")
        cmd = [mpirun if os.access(mpirun, os.X_OK) else "mpirun", "-np", str(ranks)] + cmd
    env = dict(os.environ, PATH=os.path.join(venv, "bin") + os.pathsep + os.environ.get("PATH", ""),
               OMP_NUM_THREADS="1")
    subprocess.run(cmd, cwd=workdir, env=env, check=True, stdout=subprocess.DEVNULL)
    with open(log) as f:
        return parse_loop_time(f.read())

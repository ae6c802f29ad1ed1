"""DEM throughput on a settled bed of AR = 6 fibres (the seed paper's case-10 fibres).

    python benchmarks/bench_dem.py [--sizes 1e3,10368,103680] [--steps 2000]
                                   [--precision float32,float64] [--skin 0.2[,0.1...]]
                                   [--scene settled[,falling]] [--resettle 2000]
                                   [--cache DIR] [--peer-log lammps_1rank.log ...]

The scene is the peer's (see benchmarks/README.md): fibres of six
bonded 2.184 mm spheres, rho 500 kg/m^3, E_c = E_b = 4.4e7 Pa, the paper's friction and
damping, dt = 1e-6 s, periodic in x and z, walls at y = 0 and 150 mm, gravity along -y,
with the peer's floor area per fibre (120 x 24 mm for 1,728 fibres).

--scene settled (default) times a SETTLED dense bed, as the peer does: the fibres are
inserted at random in the whole box (fibrejax.scene.build.build_scene), deposited at a
100x softer modulus (E = 4.4e5 Pa, a 10x longer step, damped contacts) until the rms speed
is below 1 cm/s, then stiffened to the target modulus in four stages of quench cycles
(see deposit_bed); before timing, --resettle damped steps at the nominal modulus (the
histories start afresh) and a warm-up chunk. Beds above 3,456 fibres are copies of the
1,728-fibre bed side by side along x (the bed is periodic in x, so the copies join
seamlessly). --scene falling times the inserted fibres falling at 1 m/s (the deposition
phase: frequent neighbour rebuilds). Beds are cached (--cache) as positions and velocities.

Reported per run:
  sphere-steps/s and ms/step of the real run (fibrejax.runner.advance: lax.scan chunks of 1,000
  steps, rebuilds included) and the neighbour-list rebuilds per step it did;
  the parts of a step, each its own jitted function on the final state, repeated inside
  a lax.fori_loop that feeds its outputs back (in-place history updates as in the real
  step, nothing hoisted or dropped): rebuild (cell list + history carry-over; amortised =
  rebuild x rebuilds per step), contacts = pairs + walls, bonds, integration; "pairs/all"
  is the same pair forces evaluated on every slot of the neighbour table (the evaluation
  before the active-slot compaction), for comparison;
  peak memory: host max RSS so far (CPU) or the device's peak bytes in use (GPU).
With --peer-log, LAMMPS logs of the peer's timed run (benchmarks/lammps/run_peer.sh) are
parsed ("Loop time of ...") and printed in the same table.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import resource
import sys
import time

import numpy as np

import jax
import jax.numpy as jnp

from fibrejax.config import from_dict
from fibrejax.dem import bonds as bonds_mod
from fibrejax.dem import neighbours as nb
from fibrejax.dem import system as dem
from fibrejax.dem.integrate import leapfrog_update
from fibrejax.dem.tangential import empty_history
from fibrejax.dem.timestep import choose_time_step
from fibrejax.precision import set_precision
from fibrejax.runner import DEMProgram, advance
from fibrejax.scene.build import build_scene, model_from_config, params_from_config
from fibrejax.scene.fibres import insert_fibres
from fibrejax.scene.protocols import deposit

D_SPHERE = 2.184e-3          # m, the case-10 fibre's spheres
N_PER_FIBRE = 6
BOX_HEIGHT = 0.150           # m
AREA_PER_FIBRE = 0.120 * 0.024 / 1728    # m^2, the peer's box over its fibre count
MIN_SIDE = 0.0165            # m, > fibre length + one diameter (15.3 mm)
BASE_FIBRES = 1728           # the peer's bed; larger beds are copies of it
E_TARGET = 4.4e7             # Pa
E_SETTLE = 4.4e5             # Pa, soft deposition
DT_TARGET = 1e-6             # s, as the peer
QUENCH_STEPS = 1000          # steps per quench cycle of the stiffening after the deposition


def restitution_damping(e):
    """beta_c = -ln e / sqrt(pi^2 + ln^2 e) (seed paper section 3)."""
    return -math.log(e) / math.sqrt(math.pi ** 2 + math.log(e) ** 2)


def box_for(n_fibres):
    area = n_fibres * AREA_PER_FIBRE
    lz = min(0.024, max(MIN_SIDE, math.sqrt(area)))
    lx = max(MIN_SIDE, area / lz)
    return [lx, BOX_HEIGHT, lz]


def scene_config(n_fibres, size, E, dt, skin, beta_c=None, precision="float32"):
    material = {"E_c": E, "E_b": E}
    if beta_c is not None:
        material["beta_c"] = beta_c
    return from_dict({
        "scene": {"name": "bench_dem", "seed": 12345},
        "fibres": {"n_fibres": n_fibres, "spheres_per_fibre": N_PER_FIBRE,
                   "sphere_diameter": D_SPHERE},
        "material": material,
        "domain": {"size": size},
        "dem": {"dt": dt, "skin": skin, "chunk_steps": 2000},
        "deposition": {"time": 1.0, "settle_velocity": 0.01},
        "fidelity": {"precision": precision},
        "gas": {"enabled": False},
    })


# --------------------------------------------------------------------------- the bed
def deposit_bed(n_fibres, cache_dir):
    """Settled bed of n_fibres fibres at the target modulus: (x, v, w, box lengths).

    Soft deposition (E = E_SETTLE), then the modulus is raised in four steps of
    sqrt(10) up to E_TARGET; each stage is made of quench cycles (velocities zeroed, then
    QUENCH_STEPS steps at 0.4 of its critical step with strongly damped contacts, e = 0.3;
    two cycles per stage, six at the target modulus), so the elastic energy freed as the
    overlaps shrink is dissipated instead of blowing the bed apart, and the bed reaches
    the peer's contact count (about 0.54 fibre-fibre contacts per sphere). Cached.
    """
    path = os.path.join(cache_dir, f"bed_{n_fibres}f_E{E_TARGET:.0e}_v2.npz")
    if os.path.exists(path):
        z = np.load(path)
        return z["x"], z["v"], z["w"], list(z["lengths"])
    size = box_for(n_fibres)
    set_precision("float32")
    t0 = time.perf_counter()
    # deposition: soft, strongly damped (e = 0.3) contacts; a wide skin for the fall
    cfg = scene_config(n_fibres, size, E_SETTLE, 0.0, skin=0.5,       # dt = 0.4 dt_crit
                       beta_c=restitution_damping(0.3))
    scene = build_scene(cfg)
    print(f"  depositing {n_fibres} fibres in {size} m at E = {E_SETTLE:g} Pa, "
          f"dt = {scene.dt:.3g} s (insertion {time.perf_counter() - t0:.0f} s) ...", flush=True)

    def progress(done, total, state):
        print(f"    t = {done:.3f} s, rms speed {dem_rms(state):.3g} m/s, "
              f"rebuilds {int(state.n_rebuilds)}, {time.perf_counter() - t0:.0f} s wall",
              flush=True)

    soft = os.path.join(cache_dir, f"bed_{n_fibres}f_E{E_SETTLE:.0e}_v1.npz")
    if os.path.exists(soft):
        z = np.load(soft)
        state = dem.init_state(scene.system, *(jnp.asarray(z[k], jnp.float32) for k in "xvw"))
    else:
        res = deposit(scene.state, scene.system, scene.params, scene.dt, max_time=1.0,
                      settle_velocity=0.01, chunk_steps=2000, min_time=0.25, progress=progress)
        state = res.state
        print(f"  deposited in {time.perf_counter() - t0:.0f} s wall (settled: {res.settled})",
              flush=True)
        os.makedirs(cache_dir, exist_ok=True)
        np.savez(soft, **{k: np.asarray(getattr(state.spheres, k)) for k in "xvw"},
                 lengths=np.asarray(size))
    # stiffen in stages; each stage is quench cycles: velocities zeroed, QUENCH_STEPS steps
    for k in range(1, 5):
        E = E_SETTLE * 10.0 ** (0.5 * k)
        params_k = params_from_config(scene_config(n_fibres, size, E, 0.0, skin=0.5,
                                                   beta_c=restitution_damping(0.3)))
        dt_k = choose_time_step(params_k, True)
        for _ in range(2 if k < 4 else 6):
            state = state.replace(spheres=state.spheres.replace(
                v=jnp.zeros_like(state.spheres.v), w=jnp.zeros_like(state.spheres.w)))
            state = advance(DEMProgram.create(scene.system, params_k, dt_k), state,
                            QUENCH_STEPS, chunk=QUENCH_STEPS).state
        print(f"    stiffened to E = {E:.3g} Pa (dt {dt_k:.2g} s): rms speed "
              f"{dem_rms(state):.3g} m/s, {int(jnp.sum(state.contacts.mode != 0))} contacts, "
              f"{time.perf_counter() - t0:.0f} s wall", flush=True)
    s = state.spheres
    x, v, w = (np.asarray(a, np.float64) for a in (s.x, s.v, s.w))
    os.makedirs(cache_dir, exist_ok=True)
    np.savez(path, x=x, v=v, w=w, lengths=np.asarray(size))
    print(f"  bed ready in {time.perf_counter() - t0:.0f} s wall, cached in {path}", flush=True)
    return x, v, w, size


def dem_rms(state):
    v = np.asarray(state.spheres.v)
    return float(np.sqrt(np.mean(np.sum(v * v, axis=-1))))


def bed(n_spheres, cache_dir):
    """A settled bed of about n_spheres spheres: (x, v, w, lengths)."""
    n_fibres = max(1, int(round(n_spheres / N_PER_FIBRE)))
    if n_fibres <= 2 * BASE_FIBRES:
        return deposit_bed(n_fibres, cache_dir)
    x, v, w, L = deposit_bed(BASE_FIBRES, cache_dir)
    k = int(round(n_fibres / BASE_FIBRES))
    shift = np.array([L[0], 0.0, 0.0])
    x = np.concatenate([x + a * shift for a in range(k)])
    v, w = np.concatenate([v] * k), np.concatenate([w] * k)
    return x, v, w, [k * L[0], L[1], L[2]]


def falling_bed(n_spheres, cache_dir):
    """The deposition phase: fibres inserted at random in the whole box (as the peer's
    gen_fibres.py; build_scene's insertion), all falling at 1 m/s, at rest otherwise.
    Beds above 2 x 1,728 fibres are copies of the 1,728-fibre one along x."""
    n_fibres = max(1, int(round(n_spheres / N_PER_FIBRE)))
    k = 1
    if n_fibres > 2 * BASE_FIBRES:
        k, n_fibres = int(round(n_fibres / BASE_FIBRES)), BASE_FIBRES
    path = os.path.join(cache_dir, f"inserted_{n_fibres}f_v1.npz")
    size = box_for(n_fibres)
    if os.path.exists(path):
        x = np.load(path)["x"]
    else:
        x = insert_fibres(n_fibres, N_PER_FIBRE, D_SPHERE, size, seed=12345)
        os.makedirs(cache_dir, exist_ok=True)
        np.savez(path, x=x)
    x = np.concatenate([x + a * np.array([size[0], 0.0, 0.0]) for a in range(k)])
    v = np.zeros_like(x)
    v[..., 1] = -1.0
    return x, v, np.zeros_like(x), [k * size[0], size[1], size[2]]


# --------------------------------------------------------------------------- timing
def best_time(fn, *args, repeat=7, number=3):
    """Best per-call wall time (s) of a jitted fn over `repeat` rounds of `number` calls."""
    jax.block_until_ready(fn(*args))
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            out = fn(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def peak_memory_mb():
    dev = jax.devices()[0]
    if dev.platform != "cpu":
        stats = dev.memory_stats() or {}
        if "peak_bytes_in_use" in stats:
            return stats["peak_bytes_in_use"] / 2 ** 20, "device peak"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "host max RSS"


def state_mb(state):
    return sum(a.nbytes for a in jax.tree_util.tree_leaves(state)) / 2 ** 20


def bench_one(x, v, w, lengths, precision, steps, skin, resettle, scene="settled"):
    set_precision(precision)
    n_fibres = x.shape[0]
    cfg = scene_config(n_fibres, lengths, E_TARGET, DT_TARGET, skin, precision=precision)
    params = params_from_config(cfg)
    model = model_from_config(cfg)
    system = dem.make_system(model, params, skin=model.skin)
    dtype = jnp.result_type(float)
    state = dem.init_state(system, jnp.asarray(x, dtype), jnp.asarray(v, dtype),
                           jnp.asarray(w, dtype))
    dt = DT_TARGET
    chunk = min(steps, 1000)
    # re-settle at the target modulus with strong damping (e = 0.3): the soft bed's
    # overlaps relax without a lasting bounce
    damped = params_from_config(scene_config(n_fibres, lengths, E_TARGET, dt, skin,
                                             beta_c=restitution_damping(0.3),
                                             precision=precision))
    t0 = time.perf_counter()
    if scene == "settled" and resettle > 0:
        state = advance(DEMProgram.create(system, damped, dt), state, resettle,
                        chunk=chunk).state
        jax.block_until_ready(state)
    t_resettle = time.perf_counter() - t0
    # warm-up (compiles the nominal run), then the timed run
    state = advance(DEMProgram.create(system, params, dt), state, chunk,
                    chunk=chunk).state
    jax.block_until_ready(state)
    k0 = int(state.nbrs.idx.shape[1])
    r0 = int(state.n_rebuilds)
    t0 = time.perf_counter()
    state = advance(DEMProgram.create(system, params, dt), state, steps,
                    chunk=chunk).state
    jax.block_until_ready(state)
    wall = time.perf_counter() - t0
    if int(state.nbrs.idx.shape[1]) != k0:
        print("  (the neighbour table was regrown during the timed run: time includes "
              "the recompilation)")
    rebuilds = int(state.n_rebuilds) - r0
    N = n_fibres * N_PER_FIBRE

    # Parts of a step, each its own jitted function on the final state, repeated `reps`
    # times inside one lax.fori_loop whose carry is the state the part updates (so its
    # history tables are updated in place as in the real step, not copied per call).
    flat = lambda s: tuple(a.reshape(-1, 3) for a in (s.spheres.x, s.spheres.v, s.spheres.w))

    def used(s, *outs):
        # feeds the part's outputs back into the positions and velocities (times zero):
        # the outputs are not dead code and no input is loop-invariant, so XLA can
        # neither drop the work nor hoist it out of the loop
        z = 0.0 * sum(jnp.sum(o).astype(s.spheres.x.dtype) for o in outs)
        sp = s.spheres
        return s.replace(spheres=sp.replace(x=sp.x + z, v=sp.v + z, w=sp.w + z))

    def rebuild_part(s, p):
        x_flat = s.spheres.x.reshape(-1, 3)
        nbrs = nb.rebuild(x_flat, s.nbrs, system.spec)
        empty = empty_history(model.tangential, nbrs.idx.shape, dtype=x_flat.dtype)
        hist = nb.carry_history(s.nbrs.idx, s.contacts, nbrs.idx, empty)
        return used(s.replace(nbrs=nbrs, contacts=hist), nbrs.idx, hist.mode)

    def pairs_part(s, p):
        f, t, h = dem.pair_contact_forces(*flat(s), s.nbrs.idx, s.contacts, p, model, dt)
        return used(s.replace(contacts=h), f, t)

    def pairs_all_part(s, p):
        f, t, h = dem.pair_contact_forces_all_slots(*flat(s), s.nbrs.idx, s.contacts, p,
                                                    model, dt)
        return used(s.replace(contacts=h), f, t)

    def walls_part(s, p):
        f, t, h, load = dem.wall_contact_forces(*flat(s), s.walls, p, model, dt)
        return used(s.replace(walls=h), f, t, load)

    def bonds_part(s, p):
        f, t, b = bonds_mod.bond_forces(s.spheres.x, s.spheres.v, s.spheres.w, s.bonds, p, dt)
        return used(s.replace(bonds=b), f, t)

    def integ_part(s, p):   # the kick-drift update, stand-in force and torque arrays
        return s.replace(spheres=leapfrog_update(s.spheres, s.spheres.v, s.spheres.w,
                                                 p.sphere_mass, p.sphere_inertia, dt))

    def part_time(fn, reps):
        loop = jax.jit(lambda s, p: jax.lax.fori_loop(0, reps, lambda _, c: fn(c, p), s))
        return best_time(loop, state, params, repeat=3, number=1) / reps

    t = {
        "rebuild": part_time(rebuild_part, 3),
        "pairs": part_time(pairs_part, 20),
        "pairs_all": part_time(pairs_all_part, 3),
        "walls": part_time(walls_part, 20),
        "bonds": part_time(bonds_part, 20),
        "integ": part_time(integ_part, 20),
    }
    n_contacts = int(jnp.sum(state.contacts.mode != 0))
    n_wall = int(jnp.sum(state.walls.mode != 0))
    mem, mem_kind = peak_memory_mb()
    y = np.asarray(state.spheres.x)[..., 1]
    return dict(N=N, precision=precision, scene=scene, skin=skin, K=k0, contacts=n_contacts, wall_contacts=n_wall,
                steps=steps, wall=wall, rebuilds=rebuilds, t=t, mem=mem, mem_kind=mem_kind,
                state_mb=state_mb(state), t_resettle=t_resettle, ymax=float(y.max()),
                rms=dem_rms(state))


# --------------------------------------------------------------------------- peer
_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def parse_lammps_log(path):
    """(ranks, atoms, steps, seconds) of the last 'Loop time' line of a LAMMPS log."""
    found = None
    with open(path) as f:
        for line in f:
            m = _LOOP.search(line)
            if m:
                found = (int(m.group(2)), int(m.group(4)), int(m.group(3)), float(m.group(1)))
    if found is None:
        raise ValueError(f"--peer-log {path}: no 'Loop time of ...' line in this LAMMPS log")
    return found


# --------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1e3,10368,103680",
                    help="approximate sphere counts, comma separated (default 1e3,10368,103680: "
                         "the peer's bed and ten copies of it)")
    ap.add_argument("--steps", type=int, default=2000, help="timed steps per run (default 2000)")
    ap.add_argument("--precision", default="float32,float64",
                    help="float32, float64 or both, comma separated (default both)")
    ap.add_argument("--skin", default="0.2",
                    help="neighbour-list skin(s) in sphere diameters, comma separated "
                         "(default 0.2, the config default)")
    ap.add_argument("--scene", default="settled",
                    help="settled (the settled bed, as the peer) and/or falling (the inserted "
                         "fibres falling at 1 m/s: the deposition phase), comma separated")
    ap.add_argument("--resettle", type=int, default=2000,
                    help="damped steps at the target modulus before timing (default 2000)")
    ap.add_argument("--cache", default=os.path.join(os.path.expanduser("~"), ".cache",
                                                    "fibrejax-bench"),
                    help="directory for deposited beds")
    ap.add_argument("--peer-log", nargs="*", default=[],
                    help="LAMMPS logs of the peer's timed run to print in the table")
    args = ap.parse_args(argv)

    def floats(text, name):
        try:
            return [float(t) for t in text.split(",") if t.strip()]
        except ValueError:
            ap.error(f"{name} must be numbers separated by commas, got {text!r}")

    sizes = [int(v) for v in floats(args.sizes, "--sizes")]
    if not sizes or min(sizes) < N_PER_FIBRE:
        ap.error(f"--sizes must be >= {N_PER_FIBRE} spheres, got {args.sizes!r}")
    skins = floats(args.skin, "--skin")
    if not skins or not all(0 < v <= 2 for v in skins):
        ap.error(f"--skin must be in (0, 2] sphere diameters, got {args.skin!r}")
    precisions = [p.strip() for p in args.precision.split(",") if p.strip()]
    if not precisions or any(p not in ("float32", "float64") for p in precisions):
        ap.error(f"--precision must be float32 and/or float64, got {args.precision!r}")
    scenes = [p.strip() for p in args.scene.split(",") if p.strip()]
    if not scenes or any(p not in ("settled", "falling") for p in scenes):
        ap.error(f"--scene must be settled and/or falling, got {args.scene!r}")
    if args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    if args.resettle < 0:
        ap.error(f"--resettle must be >= 0, got {args.resettle}")
    peers = [(p, parse_lammps_log(p)) for p in args.peer_log]

    print(f"jax {jax.__version__}, devices {jax.devices()}, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}, cpus {os.cpu_count()}")
    print(f"case-10 fibres: {N_PER_FIBRE} x {D_SPHERE * 1e3:g} mm spheres, E_c = E_b = "
          f"{E_TARGET:g} Pa, dt = {DT_TARGET:g} s, {args.steps} timed steps per run")
    rows = []
    for n in sorted(sizes):
        for scene in scenes:
            x, v, w, L = (bed if scene == "settled" else falling_bed)(n, args.cache)
            for skin in skins:
                for prec in precisions:
                    print(f"  {x.shape[0] * N_PER_FIBRE} spheres, {scene}, skin {skin:g} d, "
                          f"{prec} ...", flush=True)
                    r = bench_one(x, v, w, L, prec, args.steps, skin, args.resettle, scene)
                    r["box"] = L
                    rows.append(r)
                    print_row_detail(r)
    print_table(rows, peers)


def print_row_detail(r):
    print(f"    box {r['box'][0]*1e3:.0f} x {r['box'][1]*1e3:.0f} x {r['box'][2]*1e3:.0f} mm, "
          f"bed top {r['ymax']*1e3:.1f} mm, rms speed {r['rms']:.2g} m/s, K = {r['K']} slots, "
          f"{r['contacts']} pair + {r['wall_contacts']} wall contacts, state {r['state_mb']:.1f} MB, "
          f"re-settle {r['t_resettle']:.0f} s", flush=True)


def print_table(rows, peers):
    hdr = (f"{'code':<9}{'spheres':>7} {'scene':<8}{'skin':>5} {'prec':<8}{'sph-steps/s':>11}"
           f"{'ms/step':>8}{'rebuilds':>9}{'rebuild':>8}{'amort.':>7}{'pairs':>6}{'walls':>6}"
           f"{'bonds':>6}{'integ':>6}{'pairs/all':>10}{'peak MB':>8}")
    print()
    print("ms per step and its parts: rebuilds = neighbour-list rebuilds per step of the run;"
          " rebuild = one rebuild with history carry-over (ms);")
    print("amort. = rebuild x rebuilds; pairs + walls = contacts; pairs/all = the pair forces "
          "evaluated on every table slot (no active-slot compaction).")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        t = {k: v * 1e3 for k, v in r["t"].items()}
        per_step = r["wall"] / r["steps"] * 1e3
        rate = r["rebuilds"] / r["steps"]
        print(f"{'fibrejax':<9}{r['N']:>7} {r['scene']:<8}{r['skin']:>5g} {r['precision']:<8}"
              f"{r['N'] / per_step * 1e3:>11.3g}{per_step:>8.2f}{rate:>9.2g}{t['rebuild']:>8.1f}"
              f"{t['rebuild'] * rate:>7.2f}{t['pairs']:>6.2f}{t['walls']:>6.2f}{t['bonds']:>6.2f}"
              f"{t['integ']:>6.2f}{t['pairs_all']:>10.2f}{r['mem']:>8.0f}")
    for path, (ranks, atoms, steps, secs) in peers:
        print(f"{'LAMMPS':<9}{atoms:>7} {'settled':<8}{0.2:>5g} {'float64':<8}"
              f"{atoms * steps / secs:>11.3g}{secs / steps * 1e3:>8.2f}   ({ranks} MPI "
              f"rank{'s' if ranks > 1 else ''}, {os.path.basename(path)})")
    if rows:
        print(f"peak memory: {rows[-1]['mem_kind']} after each run (cumulative over the runs "
              "before it on CPU)")


if __name__ == "__main__":
    sys.exit(main())

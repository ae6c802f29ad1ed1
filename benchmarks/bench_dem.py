"""DEM throughput against LAMMPS on the identical bed, the split of a step, XLA op counts, scaling.

    python benchmarks/bench_dem.py [--scene peer[,settled,falling]] [--sizes 1e3,1e4,1e5]
        [--steps 2000] [--repeat 3] [--precision float64,float32[,float32-plain]] [--devices 1[,2]]
        [--evaluate auto[,all]] [--peer-dir DIR] [--lammps-venv DIR] [--lammps-ranks 1,2]
        [--no-lammps] [--no-profile] [--cache DIR]

Scenes (see benchmarks/README.md):

peer (default): the LAMMPS peer's settled bed itself, read from its data file
  (benchmarks/peer.py: 1,728 fibres of six bonded 2.184 mm spheres, 10,368 spheres, 5,645
  contacts), with the peer's materials where fibrejax has the same parameter (E_c = E_b =
  4.4e7 Pa, nu 0.3, mu 0.485, rho 500 kg/m^3, restitution 0.5, bond damping 10 % of
  critical, bottom wall only), dt = 1e-6 s. LAMMPS runs the same number of steps from the
  same bed in the same invocation on 1 and 2 MPI ranks (--lammps-ranks), interleaved with
  the fibrejax runs, --repeat times; the table gives best and median of each and their
  ratio. With --sizes above 10,368 the bed is copied side by side along x (it is periodic).
settled: the benchmark's own deposited bed of the case-10 fibres (the paper's materials,
  top and bottom walls), 1e3-1e5 spheres (beds above 3,456 fibres are copies of the 1,728-
  fibre bed); deposited once and cached in --cache (deposit_bed; ~15 min at 1,728 fibres).
falling: the inserted fibres all falling at 1 m/s (the deposition phase: frequent rebuilds).

Configurations: every scene and size at every --precision, --devices (the step split over
that many devices, fibrejax.dem.multidevice; on a CPU the script makes the host's cores
that many JAX devices) and --evaluate ("auto": the active contacts only on a CPU, every
entry on an accelerator; "all": every entry, no loop or conditional, the accelerator path,
here for its op counts and its cost on a CPU).

Every run starts from the same state: a warm-up run compiles the chunk, then each timed
repeat runs --steps steps of fibrejax.runner.advance (lax.scan chunks of 1,000 steps,
neighbour rebuilds included) from that state. Reported per configuration:
  best and median sphere-steps/s and ms/step over the repeats, rebuilds per step;
  the split of a step (xla_stats.profile_split: the compiled chunk run under the JAX
  profiler, every XLA operation's time added to the named scope it belongs to: rebuild,
  pairs, walls, bonds, integrate; "other" is gravity, the rebuild check, the scan; core
  time summed over XLA's threads, so the parts can add up to more than the wall time);
  the XLA op counts of one jitted dem.step (fusions = kernel launches on a GPU, while
  loops and conditionals = device-host round trips on a GPU);
  memory: XLA's buffers for one compiled chunk (arguments, outputs, temporaries) per
  sphere, and the host's max RSS (CPU) or the device's peak bytes (GPU).
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import tempfile
import time

import numpy as np


def _host_devices(argv):
    """Make the CPU cores JAX devices for --devices (before JAX starts)."""
    for i, a in enumerate(argv):
        value = a.split("=", 1)[1] if a.startswith("--devices=") else (
            argv[i + 1] if a == "--devices" and i + 1 < len(argv) else None)
        if value:
            n = max(int(v) for v in value.split(",") if v)
            if n > 1 and "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
                os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                           f" --xla_force_host_platform_device_count={n}").strip()


_host_devices(sys.argv[1:])

import jax
import jax.numpy as jnp

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.dirname(HERE)]   # this checkout's fibrejax, not an installed one
import peer as peer_mod            # noqa: E402
import xla_stats                   # noqa: E402

from fibrejax.dem import system as dem              # noqa: E402
from fibrejax.dem.timestep import choose_time_step  # noqa: E402
from fibrejax.dem.params import DEMModel, DEMParams, Domain  # noqa: E402
from fibrejax.precision import set_precision        # noqa: E402
from fibrejax.runner import DEMProgram, advance, run_chunk  # noqa: E402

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
SKIN = 0.2                   # neighbour skin in sphere diameters, as the peer's
SCOPES = ("rebuild", "pairs", "walls", "bonds", "integrate")


def restitution_damping(e):
    """beta_c = -ln e / sqrt(pi^2 + ln^2 e) (seed paper section 3)."""
    return -math.log(e) / math.sqrt(math.pi ** 2 + math.log(e) ** 2)


# --------------------------------------------------------------------------- materials
def paper_params(E=E_TARGET, beta_c=None):
    """The case-10 fibres with the paper's materials (e = 0.95 contacts, e_b = 0.9 bonds)."""
    kw = {} if beta_c is None else {"beta_c": beta_c}
    return DEMParams.create(radius=D_SPHERE / 2, rho=500.0, E_c=E, E_b=E, **kw)


def peer_params():
    """The peer's materials (benchmarks/lammps params.lmp): e = 0.5 contacts, bond damping
    10 % of critical (beta_b = 0.1: c = beta_b sqrt(2 m_s K), LAMMPS' 0.2 sqrt(K m_s / 2))."""
    return DEMParams.create(radius=D_SPHERE / 2, rho=500.0, E_c=E_TARGET, E_b=E_TARGET,
                            nu_c=0.3, mu=0.485, beta_c=restitution_damping(0.5), beta_b=0.1)


def make_model(n_fibres, lengths, top_wall=True):
    return DEMModel(n_fibres=n_fibres, n_per_fibre=N_PER_FIBRE,
                    domain=Domain(lengths=tuple(float(v) for v in lengths), top_wall=top_wall),
                    skin=SKIN * D_SPHERE)


def box_for(n_fibres):
    area = n_fibres * AREA_PER_FIBRE
    lz = min(0.024, max(MIN_SIDE, math.sqrt(area)))
    lx = max(MIN_SIDE, area / lz)
    return [lx, BOX_HEIGHT, lz]


def tile_x(x, v, w, lengths, k):
    """k copies of a bed side by side along x (the bed is periodic in x)."""
    shift = np.array([lengths[0], 0.0, 0.0])
    x = np.concatenate([x + a * shift for a in range(k)])
    return x, np.concatenate([v] * k), np.concatenate([w] * k), [k * lengths[0], *lengths[1:]]


# --------------------------------------------------------------------------- own beds
def deposit_bed(n_fibres, cache_dir):
    """Settled bed of n_fibres fibres at the target modulus: (x, v, w, box lengths).

    The project's own deposition (fibrejax.jobs.deposition.deposit_bed): inserted
    at random in the whole box, fallen at E_SETTLE with strongly damped contacts (e = 0.3)
    until settled (rms speed below 1 cm/s, steady height, at least 0.25 s), then
    stiffened to E_TARGET in stages of sqrt(10), QUENCH_STEPS steps per quench cycle.
    Cached in cache_dir.
    """
    from fibrejax.config import from_dict
    from fibrejax.jobs.deposition import deposit_bed as deposit
    from fibrejax.progress import NullMeter
    from fibrejax.scene.build import build_scene
    path = os.path.join(cache_dir, f"bed_{n_fibres}f_E{E_TARGET:.0e}_v3.npz")
    if os.path.exists(path):
        z = np.load(path)
        return z["x"], z["v"], z["w"], list(z["lengths"])
    size = box_for(n_fibres)
    set_precision("float32")
    cfg = from_dict({
        "scene": {"name": "bench_dem", "seed": 12345},
        "fibres": {"n_fibres": n_fibres, "spheres_per_fibre": N_PER_FIBRE,
                   "sphere_diameter": D_SPHERE},
        "material": {"E_c": E_TARGET, "E_b": E_TARGET, "rho": 500.0,
                     "beta_c": restitution_damping(0.3)},
        "domain": {"size": size},
        "dem": {"chunk_steps": 2000},
        "deposition": {"time": 1.0, "settle_velocity": 0.01, "min_time": 0.25,
                       "modulus": E_SETTLE, "quench_steps": QUENCH_STEPS},
        "fidelity": {"precision": "float32"},
        "gas": {"enabled": False},
    })
    t0 = time.perf_counter()
    print(f"  depositing {n_fibres} fibres in {size} m at E = {E_SETTLE:g} Pa, then "
          f"stiffening to {E_TARGET:g} Pa", flush=True)
    scene = build_scene(cfg)
    state = deposit(scene, cfg.deposition, cfg.dem.chunk_steps, meter=NullMeter()).state
    s = state.spheres
    x, v, w = (np.asarray(a, np.float64) for a in (s.x, s.v, s.w))
    os.makedirs(cache_dir, exist_ok=True)
    np.savez(path, x=x, v=v, w=w, lengths=np.asarray(size))
    print(f"  bed ready in {time.perf_counter() - t0:.0f} s wall, cached in {path}", flush=True)
    return x, v, w, size


def rms(state):
    v = np.asarray(state.spheres.v)
    return float(np.sqrt(np.mean(np.sum(v * v, axis=-1))))


def settled_bed(n_spheres, cache_dir):
    n_fibres = max(1, int(round(n_spheres / N_PER_FIBRE)))
    if n_fibres <= 2 * BASE_FIBRES:
        return deposit_bed(n_fibres, cache_dir)
    return tile_x(*deposit_bed(BASE_FIBRES, cache_dir), int(round(n_fibres / BASE_FIBRES)))


def falling_bed(n_spheres, cache_dir):
    """The inserted fibres, all falling at 1 m/s (copies of the 1,728-fibre box above 2x)."""
    from fibrejax.scene.fibres import insert_fibres
    n_fibres = max(1, int(round(n_spheres / N_PER_FIBRE)))
    k = 1
    if n_fibres > 2 * BASE_FIBRES:
        k, n_fibres = int(round(n_fibres / BASE_FIBRES)), BASE_FIBRES
    size = box_for(n_fibres)
    x = insert_fibres(n_fibres, N_PER_FIBRE, D_SPHERE, size, seed=12345)
    v = np.zeros_like(x)
    v[..., 1] = -1.0
    return tile_x(x, v, np.zeros_like(x), size, k)


# --------------------------------------------------------------------------- a fibrejax run
class FibrejaxRun:
    """One configuration (bed, materials, precision), compiled once, timed from one state."""

    def __init__(self, label, x, v, w, lengths, params_fn, precision, steps, top_wall,
                 devices=1, evaluate="auto"):
        # "float32-plain": float32 without compensated positions (fibrejax/dem/integrate.py)
        self.real = precision.split("-")[0]
        set_precision(self.real)
        self.label, self.precision, self.steps = label, precision, steps
        self.devices, self.evaluate = devices, evaluate
        self.chunk = min(steps, 1000)
        params = params_fn()
        self.model = make_model(x.shape[0], lengths, top_wall)
        options = {k: v for k, v in (("evaluate", evaluate), ("devices", devices))
                   if v != {"evaluate": "auto", "devices": 1}[k]}   # (older versions: none)
        self.system = dem.make_system(self.model, params, skin=self.model.skin, **options)
        comp = {} if precision == self.real else {"compensated": False}
        self.state0 = dem.init_state(self.system, *(np.asarray(a, np.float64) for a in (x, v, w)),
                                     **comp)
        self.params = params
        self.program = DEMProgram.create(self.system, params, DT_TARGET)
        self.N = int(np.prod(x.shape[:2]))
        t0 = time.perf_counter()
        jax.jit(lambda p, s: run_chunk(p, s, self.chunk)).lower(
            self.program, self.state0).compile()
        self.compile_seconds = time.perf_counter() - t0
        warm = advance(self.program, self.state0, steps, chunk=self.chunk).state  # compiles
        jax.block_until_ready(warm)
        while dem.table_capacity(self.state0)[0] < dem.table_capacity(warm)[0]:
            self.state0 = self.program.regrow(self.state0)   # the table the run needs
        self.final = warm
        self.times = []
        self.rebuilds = int(warm.n_rebuilds) - int(self.state0.n_rebuilds)

    def time_once(self):
        set_precision(self.real)
        t0 = time.perf_counter()
        out = advance(self.program, self.state0, self.steps, chunk=self.chunk).state
        jax.block_until_ready(out)
        self.times.append(time.perf_counter() - t0)

    def details(self):
        s = self.final
        return dict(K=dem.table_capacity(s)[0], contacts=int(jnp.sum(s.contacts.mode != 0)),
                    wall_contacts=int(jnp.sum(s.walls.mode != 0)), rms=rms(s),
                    top=float(np.asarray(s.spheres.x)[..., 1].max()))

    def split(self, steps=200):
        """ms per step of each named scope of the compiled chunk (profile_split)."""
        set_precision(self.real)
        jitted = jax.jit(lambda p, s: run_chunk(p, s, steps))
        jax.block_until_ready(jitted(self.program, self.state0))
        parts = xla_stats.profile_split(jitted, (self.program, self.state0), SCOPES)
        return {k: v / steps * 1e3 for k, v in parts.items()}

    def counts(self):
        """XLA op counts of one jitted dem.step on this bed."""
        set_precision(self.real)
        step = jax.jit(lambda s, p: dem.step(s, self.system, p, DT_TARGET))
        return xla_stats.hlo_counts(step, self.state0, self.params)

    def memory(self):
        """Bytes of XLA's buffers for one compiled chunk (arguments + outputs + temporaries)."""
        set_precision(self.real)
        fn = jax.jit(lambda p, s: run_chunk(p, s, self.chunk))
        m = fn.lower(self.program, self.state0).compile().memory_analysis()
        if m is None:
            return float("nan")
        return (m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
                - m.alias_size_in_bytes)


def stats(times):
    return min(times), float(np.median(times))


def host_peak_mb():
    dev = jax.devices()[0]
    if dev.platform != "cpu":
        s = dev.memory_stats() or {}
        return s.get("peak_bytes_in_use", float("nan")) / 2 ** 20, "device peak"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "host max RSS"


# --------------------------------------------------------------------------- main
def parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="peer", help="peer, settled and/or falling (comma list)")
    ap.add_argument("--sizes", default="", help="sphere counts, comma list (default: 10368 for "
                    "peer, 1e3,1e4,1e5 for settled and falling)")
    ap.add_argument("--steps", type=int, default=2000, help="timed steps per run (default 2000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats (default 3)")
    ap.add_argument("--precision", default="float64,float32")
    ap.add_argument("--devices", default="1", help="devices the step is split over (comma list)")
    ap.add_argument("--evaluate", default="auto", help="auto and/or all (comma list)")
    ap.add_argument("--peer-dir", default=None, help="the peer's inputs (default "
                    "$FIBREJAX_PEER_DIR or ../shared/peer from the repository root)")
    ap.add_argument("--lammps-venv", default=None, help="venv with LAMMPS (default "
                    "$FIBREJAX_LAMMPS_VENV or .venv-lammps in the repository root)")
    ap.add_argument("--lammps-ranks", default="1,2", help="MPI ranks of the LAMMPS runs")
    ap.add_argument("--no-lammps", action="store_true", help="time fibrejax only")
    ap.add_argument("--no-profile", action="store_true", help="skip the split of a step")
    ap.add_argument("--cache", default=os.path.join(os.path.expanduser("~"), ".cache",
                                                    "fibrejax-bench"),
                    help="directory for the deposited beds")
    args = ap.parse_args(argv)
    args.scenes = [s for s in args.scene.split(",") if s]
    if not args.scenes or any(s not in ("peer", "settled", "falling") for s in args.scenes):
        ap.error(f"--scene must be peer, settled and/or falling, got {args.scene!r}")
    args.precisions = [p for p in args.precision.split(",") if p]
    if not args.precisions or any(p not in ("float32", "float64", "float32-plain")
                                  for p in args.precisions):
        ap.error("--precision must be float64, float32 (compensated positions) and/or "
                 f"float32-plain, got {args.precision!r}")
    try:
        args.size_list = [int(float(t)) for t in args.sizes.split(",") if t]
        args.device_list = [int(t) for t in args.devices.split(",") if t]
        args.ranks = [int(t) for t in args.lammps_ranks.split(",") if t]
    except ValueError:
        ap.error("--sizes and --lammps-ranks must be numbers separated by commas")
    if args.steps < 1 or args.repeat < 1:
        ap.error("--steps and --repeat must be >= 1")
    args.evaluations = [e for e in args.evaluate.split(",") if e]
    if not args.evaluations or any(e not in ("auto", "active", "all") for e in args.evaluations):
        ap.error(f"--evaluate must be auto, active and/or all, got {args.evaluate!r}")
    return args


def main(argv=None):
    args = parse(argv)
    print(f"jax {jax.__version__}, devices {jax.devices()}, cpus {os.cpu_count()}, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}, load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"case-10 fibres: {N_PER_FIBRE} x {D_SPHERE * 1e3:g} mm spheres, E = {E_TARGET:g} Pa, "
          f"dt = {DT_TARGET:g} s, {args.steps} steps per timed run, {args.repeat} repeats")
    runs, lammps = [], {}
    peer_dir = peer_mod.peer_dir(args.peer_dir)
    venv = peer_mod.lammps_venv(args.lammps_venv)
    for scene in args.scenes:
        sizes = args.size_list or ([10368] if scene == "peer" else [1000, 10000, 100000])
        for n in sizes:
            if scene == "peer":
                bed = peer_mod.read_bed(os.path.join(peer_dir, peer_mod.BED_FILE))
                k = max(1, int(round(n / (bed[0].shape[0] * N_PER_FIBRE))))
                bed = tile_x(*bed, k) if k > 1 else bed
                params_fn, top_wall = peer_params, False
            else:
                bed = (settled_bed if scene == "settled" else falling_bed)(n, args.cache)
                params_fn, top_wall = paper_params, True
            for prec in args.precisions:
                for devices in args.device_list:
                    for evaluate in args.evaluations:
                        label = scene + (f" {devices} dev" if devices > 1 else "") + (
                            f" {evaluate}" if evaluate != "auto" else "")
                        print(f"  compiling {bed[0].shape[0] * N_PER_FIBRE} spheres, {label}, "
                              f"{prec} ...", flush=True)
                        runs.append(FibrejaxRun(label, *bed, params_fn, prec, args.steps,
                                                top_wall, devices, evaluate))
    with_lammps = (not args.no_lammps and "peer" in args.scenes)
    if with_lammps and not peer_mod.lammps_available(venv):
        print(f"  (no LAMMPS in {venv}: bash benchmarks/lammps/run_peer.sh makes it; "
              "timing fibrejax only)")
        with_lammps = False
    workdir = tempfile.mkdtemp(prefix="fibrejax-lammps-")
    if with_lammps:
        data = peer_mod.prepare_workdir(workdir, peer_dir)
        lammps = {r: [] for r in args.ranks}
    # timed runs, interleaved: every configuration once per round, LAMMPS in the same round
    for rep in range(args.repeat):
        for r in runs:
            r.time_once()
        for ranks in lammps:
            _, atoms, steps, secs = peer_mod.lammps_run(workdir, venv, data, args.steps, ranks)
            lammps[ranks].append(secs)
        print(f"  round {rep + 1}/{args.repeat} done, load average "
              f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    print_table(runs, lammps, args.steps)
    for r in runs:
        d = r.details()
        c = r.counts()
        mem = r.memory()
        print(f"\n{r.label} {r.N} spheres {r.precision}: K = {d['K']} slots, {d['contacts']} pair "
              f"+ {d['wall_contacts']} wall contacts at the end, rms speed {d['rms']:.2g} m/s, "
              f"bed top {d['top'] * 1e3:.1f} mm, {r.rebuilds} rebuilds in {r.steps} steps")
        print(f"  one jitted dem.step: {c['fusions']} fusions, {c['while']} while loops, "
              f"{c['conditional']} conditionals, {c['gather']} gathers and {c['scatter']} "
              f"scatters outside fusions, {c['sort']} sorts")
        print(f"  memory: {mem / 2 ** 20:.1f} MB of XLA buffers for a {r.chunk}-step chunk, "
              f"{mem / r.N:.0f} bytes per sphere")
        print(f"  compiling the {r.chunk}-step chunk: {r.compile_seconds:.1f} s")
        if not args.no_profile:
            split = r.split()
            total = sum(split.values())
            print("  split of a step (ms): " + ", ".join(f"{k} {v:.3f}" for k, v in split.items())
                  + f"; sum {total:.3f}")
    mb, kind = host_peak_mb()
    print(f"\npeak memory: {mb:.0f} MB ({kind}, the whole process)")


def print_table(runs, lammps, steps):
    hdr = (f"{'code':<22}{'spheres':>8}  {'precision':<9}{'best sph-st/s':>14}{'median':>10}"
           f"{'best ms/step':>13}{'median':>8}{'rebuilds/step':>14}")
    print()
    print(hdr)
    print("-" * len(hdr))
    ref = {}
    for ranks, t in lammps.items():
        best, med = stats(t)
        N = 10368
        ref[ranks] = (best, med)
        print(f"{f'LAMMPS {ranks} rank' + ('s' if ranks > 1 else ''):<22}{N:>8}  {'float64':<9}"
              f"{N * steps / best:>14.3g}{N * steps / med:>10.3g}{best / steps * 1e3:>13.3f}"
              f"{med / steps * 1e3:>8.3f}")
    for r in runs:
        best, med = stats(r.times)
        print(f"{'fibrejax ' + r.label:<22}{r.N:>8}  {r.precision:<9}{r.N * steps / best:>14.3g}"
              f"{r.N * steps / med:>10.3g}{best / steps * 1e3:>13.3f}{med / steps * 1e3:>8.3f}"
              f"{r.rebuilds / r.steps:>14.2g}")
    peer_runs = [r for r in runs if r.label.startswith("peer") and r.N == 10368]
    for r in peer_runs:
        best, med = stats(r.times)
        for ranks, (lb, lm) in ref.items():
            print(f"fibrejax {r.label} {r.precision} / LAMMPS {ranks} rank{'s' if ranks > 1 else ''}: "
                  f"{lb / best:.2f}x (best), {lm / med:.2f}x (median)")


if __name__ == "__main__":
    sys.exit(main())

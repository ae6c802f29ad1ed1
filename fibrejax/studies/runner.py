"""Running a study: what is done, what is partial, what it will cost; one run at a time.

``fibrejax study FILE [--only X] [--status] [--runs DIR] [--summaries DIR]``:

- each unit (fibrejax.studies.spec) is *done* when its summary says "complete", *partial*
  when its run folder holds a checkpoint, or its resume pack does (fibrejax.studies.packs:
  the checkpoint compressed beside the summaries, so a run goes on on another machine; it
  is resumed with ``--resume``), *shared* when
  an earlier unit is the same model (fibrejax.studies.models.model_key: it is not run, and
  its summary is the other's, saying so), *waiting* when its velocities are multiples of a
  U_mf not found yet (``at_umf``: it runs as soon as that unit is done, ahead of the
  units still to run), else *missing*;
- before anything runs, the status table and the cost: per unit its sphere- and cell-steps
  and the wall time the measured rates make of them (the rates rescaled by the holds the
  study has already timed, the unit's own first, else those of its preset and fibre model:
  :func:`_scale_for`), and warnings for units that are the same model;
- every unit runs as its own ``python -m fibrejax run`` (so a stiff or float32 unit cannot
  change another's process), its output passed through; its summary is rewritten whenever
  its results.h5 changes (after every velocity) and at its end, so a stop loses at most
  the velocity under way, and that is in the checkpoint; its resume pack is written again
  after every hold (:class:`RollingPack`), so the summaries and packs committed mid-run
  carry it to another machine if this one is lost outright;
- Ctrl-C or SIGTERM reaches the run, which checkpoints and exits; the study then writes
  the partial summary and the run's resume pack, and exits with the run's status (130 /
  143). Started again, here or on a clone holding the summaries and packs, it resumes that
  run; a partial summary with neither checkpoint nor pack is run again from the start, and
  the status table says so (its holds "lost").

``--only`` picks units by index, id or case, so a scheduler's job array runs the same
study one unit per node (each writes only its own folder and summary); ``--jobs N`` runs N
units at a time on one machine.

Seeds batched (``[study] batch_seeds`` or ``--batch-seeds``: "yes", "no", or "auto", yes
where JAX's default backend is a GPU or TPU): the missing seeds of one entry run as one
``fibrejax sweep --vary scene.seed=...`` (one batched program: on a GPU the members cost
little more than one; on a CPU each process takes a core, so ``--jobs`` uses the cores as
well) into ``<runs>/<entry>-s<a>+<b>...``; each seed keeps its own summary (its member of
the file). A batch once started is always resumed as that batch, whatever the setting.

``--resummarize`` runs nothing: it writes the summaries again from the runs' results.h5
with the installed version (:func:`resummarize`), for summaries written by an older one.
"""
from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time

from ..errors import ConfigError
from .models import DEFAULT_RATES, measured_scale, model_key, run_size
from .packs import (HOLD_CHECKPOINT, drop_pack, pack_path, packed_runs, resumable, unpack,
                    write_pack)
from .spec import Study, Unit
from .summary import read_summary, summarize, write_summary



@dataclasses.dataclass
class UnitPlan:
    unit: Unit
    cfg: object
    key: str
    size: object
    state: str                    # done / partial / shared / missing
    shared_with: str = ""         # the unit id whose run this one shares
    summary: dict | None = None
    estimate_s: float = 0.0       # modelled wall seconds still to run
    overrides: tuple = ()         # the --set keys of its run (the unit's, and at_umf's)
    run_dir: str = ""             # the folder its run writes: its own, or its batch's
    member: int | None = None     # its member in a batched run's file (None: a run of its own)
    lost: int = 0                 # holds its partial summary counts whose checkpoint is gone


def _unit_dict(u: Unit, overrides=None) -> dict:
    return dict(id=u.id, case=u.case, preset=u.preset, seed=u.seed, label=u.label,
                config=os.path.relpath(u.config),
                overrides=list(u.overrides if overrides is None else overrides))


def plan(study: Study, units: list[Unit], runs: str, summaries: str) -> list[UnitPlan]:
    """The state of every unit of the study (all of them: sharing looks across ``--only``)
    and the modelled cost of what is left; ``units`` are returned, in their order."""
    from .. import config
    plans, first = [], {}
    try:
        run_names = sorted(os.listdir(runs))
    except OSError:
        run_names = []
    run_names = sorted(set(run_names) | set(packed_runs(summaries)))
    for u in study.units:
        overrides, waiting = list(u.overrides), ""
        if u.at_umf:
            velocities, waiting = _velocities_at_umf(u, summaries)
            if velocities:
                overrides.append(f"protocol.velocities={velocities}")
        try:
            cfg = config.load(u.config, overrides)
        except ConfigError as e:
            raise ConfigError(e.key, f"{str(e)[len(e.key) + 2:]} (study unit {u.id}, "
                                     f"{u.config})") from None
        if not cfg.gas.enabled:
            raise ConfigError("gas.enabled", f"study unit {u.id}: a study runs fluidization "
                                             "sweeps; this config is a dry deposition")
        key = model_key(cfg)
        summ = read_summary(u.summary_path(summaries))
        p = UnitPlan(unit=u, cfg=cfg, key=key, size=run_size(cfg), state="missing",
                     summary=summ, overrides=tuple(overrides), run_dir=u.run_dir(runs))
        if waiting:
            p.state, p.shared_with = "waiting", waiting
        elif key in first:
            p.state, p.shared_with = "shared", first[key].id
        else:
            first[key] = u
            batch = _batch_of(u, runs, run_names, summaries)
            if summ and summ.get("status") == "complete":
                p.state = "done"
            elif batch:
                p.state, p.run_dir, p.member = "partial", batch[0], batch[1]
            elif resumable(summaries, u.run_dir(runs)):
                p.state = "partial"
            else:
                # a partial summary whose run folder (and pack) is gone: it starts again
                p.lost = _holds_done(summ)
        plans.append(p)
    timed = _timed_holds(plans)
    for p in plans:
        if p.state in ("missing", "partial"):
            total = p.size.wall_seconds(**DEFAULT_RATES) * _scale_for(p, timed)
            done = (_holds_done(p.summary) - p.lost) / max(1, len(p.cfg.protocol.velocities))
            p.estimate_s = total * (1.0 - done)
    by_id = {p.unit.id: p for p in plans}
    return [by_id[u.id] for u in units]          # in the order asked for


def batch_dir(runs: str, entry_id: str, seeds) -> str:
    """The folder of a batched run of ``seeds`` of one entry: ``<entry>-s<a>+<b>...``."""
    return os.path.join(runs, f"{entry_id}-s{'+'.join(str(s) for s in seeds)}")


def _batch_of(u: Unit, runs: str, names: list[str], summaries: str):
    """(folder, member) of the started batched run (a checkpoint in it, or its pack)
    holding ``u``'s seed, or None; ``names``: the folders in ``runs`` and the packed runs."""
    head = f"{u.entry_id}-s"
    for name in names:
        tail = name[len(head):] if name.startswith(head) else ""
        seeds = tail.split("+")
        if "+" in tail and all(t.isdigit() for t in seeds) and str(u.seed) in seeds \
                and resumable(summaries, os.path.join(runs, name)):
            return os.path.join(runs, name), seeds.index(str(u.seed))
    return None


def batch_launches(todo: list[UnitPlan], every: dict, runs: str, batch: bool):
    """``todo`` as the runs to launch, in order: lists of plans, one list a process. A
    started batch is one launch (with all its members, also those ``--only`` left out);
    with ``batch``, the missing seeds of one entry (no at_umf) are one more; the rest run
    alone. A batch's plans get its folder and their member index."""
    groups, order = {}, []
    for p in todo:
        if p.member is not None:
            key = ("batch", p.run_dir)
        elif batch and p.state == "missing" and not p.unit.at_umf:
            key = ("entry", p.unit.entry_id)
        else:
            key = ("alone", p.unit.id)
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append(p)
    launches = []
    for key in order:
        plans = groups[key]
        if key[0] == "batch":
            plans = sorted([q for q in every.values() if q.run_dir == key[1]],
                           key=lambda q: q.member)
        elif key[0] == "entry" and len(plans) > 1:
            folder = batch_dir(runs, key[1], [q.unit.seed for q in plans])
            for k, q in enumerate(plans):
                q.run_dir, q.member = folder, k
        launches.append(plans)
    return launches


def batching_on(mode: str) -> bool:
    """Whether the seeds of an entry are batched: ``mode`` "yes", "no", or "auto" (yes where
    JAX's default backend is not the CPU: there one batched program costs little more than
    one member; on a CPU, side-by-side processes use the cores as well)."""
    if mode == "auto":
        import jax
        return jax.default_backend() != "cpu"
    return mode == "yes"


def _velocities_at_umf(u: Unit, summaries: str) -> tuple[str, str]:
    """(the TOML list of ``u``'s velocities, "") once the unit it takes U_mf from has
    found one; ("", what it waits for) before. The velocities come from that one seed's
    U_mf, rounded to 1 mm/s, so that they do not move once a run has started."""
    src = read_summary(os.path.join(summaries, f"{u.umf_source}.json"))
    umf = ((src or {}).get("scalars") or {}).get("U_mf")
    if not src or src.get("status") != "complete" or umf is None:
        return "", f"needs U_mf of {u.umf_source}"
    return "[" + ", ".join(f"{round(a * umf, 3):g}" for a in u.at_umf) + "]", ""


def _holds_done(summary) -> int:
    return int(((summary or {}).get("cost") or {}).get("holds_done") or 0)


def _scale_for(p: UnitPlan, timed) -> float:
    """Measured over modelled wall time (:func:`measured_scale`) from the holds most like
    ``p``'s: its own finished holds, else those of the runs at its preset with its fibre
    model (spheres, rigid, bonded), else of its fibre model, else every timed hold. Eq (C)'s
    two rates are one machine's; what a hold costs beside them differs by model and preset
    (the DEM's share: a `balanced` sphere bed takes 60 DEM sphere-steps per gas cell-step,
    a `fast` one 4), so one scale over all holds would price one by the others."""
    same = (lambda q: q is p,
            lambda q: (q.unit.preset, q.size.fibre_model) == (p.unit.preset, p.size.fibre_model),
            lambda q: q.size.fibre_model == p.size.fibre_model,
            lambda q: True)
    for like in same:
        pairs = [(m, e) for q, m, e in timed if like(q)]
        if pairs:
            return measured_scale(pairs)
    return 1.0


def _timed_holds(plans):
    """(plan, measured, modelled wall seconds) of every timed hold of the study's summaries."""
    out = []
    for p in plans:
        if p.state == "shared":          # its summary is another unit's run
            continue
        cost = (p.summary or {}).get("cost") or {}
        share = 1.0 / max(1, int(cost.get("members_in_run") or 1))   # a batch's members
        walls = [w * share for w in cost.get("hold_wall_s") or [] if w]
        hold = p.cfg.protocol.hold_time
        s = p.size
        model = (DEFAULT_RATES["c_dem"] * s.n_spheres * hold / s.dt_dem
                 + DEFAULT_RATES["c_gas"] * s.n_cells * hold / s.dt_gas)
        out += [(p, w, model) for w in walls if w]
    return out


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f}"


def status_table(plans: list[UnitPlan]) -> str:
    """One row per unit: index, id, state, model, size, steps, U_mf so far, cost."""
    rows = ["| # | unit | state | fibres | spheres | cells | dt_dem s | DEM steps | gas steps "
            "| holds done | U_mf m/s | wall h (measured) | wall h left (estimate) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in plans:
        s, summ = p.size, p.summary or {}
        walls = [w for w in (summ.get("cost") or {}).get("hold_wall_s") or [] if w]
        dep = (summ.get("cost") or {}).get("deposition_wall_s") or 0.0
        umf = (summ.get("scalars") or {}).get("U_mf")
        state = p.state + (f" ({p.shared_with})" if p.shared_with else "")
        if p.member is not None and p.state == "partial":
            state += f" (in {os.path.basename(p.run_dir)})"
        if p.lost:
            state += " (its checkpoint is gone: starts again)"
        n_u = len(p.cfg.protocol.velocities)
        holds = f"{_holds_done(summ) - p.lost}/{n_u}" + (f" ({p.lost} lost)" if p.lost else "")
        rows.append(f"| {p.unit.index} | {p.unit.id} | {state} | {s.fibre_model} | {s.n_spheres} "
                    f"| {s.n_cells} | {s.dt_dem:.3g} | {s.dem_steps:.3g} | {s.gas_steps:.3g} "
                    f"| {holds} | "
                    f"{'' if umf is None else f'{umf:.3f}'} | "
                    f"{_hours(sum(walls) + dep) if walls else ''} | "
                    f"{_hours(p.estimate_s) if p.estimate_s else ''} |")
    left = sum(p.estimate_s for p in plans)
    rows.append(f"\nleft to run: {sum(p.state in ('missing', 'partial') for p in plans)} "
                f"unit(s), about {_hours(left)} h on this machine (eq C of "
                "fibrejax/scene/cost.py at the measured rates)")
    return "\n".join(rows)


def warnings(plans: list[UnitPlan]) -> list[str]:
    """Units that are the same model as another (the preset made them so)."""
    out = []
    for p in plans:
        if p.state == "shared":
            out.append(f"{p.unit.id} is the same model as {p.shared_with} under preset "
                       f"{p.unit.preset!r} ({p.size.fibre_model} fibres: the keys that differ "
                       "do not reach the simulation); it is run once and its summary says so")
    return out


def _write_unit_summary(p: UnitPlan, runs: str, summaries: str, peak_gb=None) -> dict | None:
    results = os.path.join(p.run_dir or p.unit.run_dir(runs), "results.h5")
    if not os.path.exists(results):
        return None
    old = p.summary or {}
    before = (old.get("cost") or {}).get("peak_memory_gb")
    # the peak over every process of the run: a resumed run's last process may use less
    peak_gb = max((v for v in (peak_gb, before) if v is not None), default=None)
    try:
        summ = summarize(results, _unit_dict(p.unit, p.overrides),
                         len(p.cfg.protocol.velocities), peak_gb, series=bool(p.unit.at_umf),
                         member=p.member)
    except (OSError, ValueError, KeyError):
        return None          # a file being replaced, or one without a sweep yet
    carried = carry_earlier_holds(summ, old)
    write_summary(p.unit.summary_path(summaries), carried)
    p.summary = carried
    return carried


def carry_earlier_holds(new: dict, old: dict) -> dict:
    """``new`` with the gas profiles and series of the holds its results.h5 no longer has
    taken from ``old``, the unit's summary before: a run resumed on another machine from its
    pack records them from hold ``records_from_hold`` on (fibrejax.studies.packs). The holds
    are matched by U; ``new`` is returned as it is for any other run."""
    k = int((new.get("scalars") or {}).get("records_from_hold") or 0)
    if not k or not old:
        return new
    earlier = (new.get("per_U") or {}).get("U", [])[:k]
    out = dict(new)
    prof_old, prof_new = old.get("profiles"), new.get("profiles")
    if prof_old:
        rows = {}
        for prof in (prof_old, prof_new or {}):
            for i, u in enumerate(prof.get("U", [])):
                if prof is prof_new or u in earlier:
                    rows[u] = (prof["pressure"][i], prof["porosity"][i])
        order = [u for u in new["per_U"]["U"] if u in rows]
        out["profiles"] = dict(y_m=(prof_new or prof_old)["y_m"], U=order,
                               pressure=[rows[u][0] for u in order],
                               porosity=[rows[u][1] for u in order])
    if old.get("series") is not None and "series" in new:
        have = {rec["U"] for rec in new["series"]}
        kept = [rec for rec in old["series"] if rec["U"] in earlier and rec["U"] not in have]
        out["series"] = kept + new["series"]
    return out


def _write_shared(p: UnitPlan, source: dict, summaries: str) -> None:
    summ = dict(source, unit=_unit_dict(p.unit), same_model_as=p.shared_with,
                note=f"{p.unit.id} is the same model as {p.shared_with} under preset "
                     f"{p.unit.preset!r}: this is that run's summary (not run again)")
    write_summary(p.unit.summary_path(summaries), summ)


def _write_shared_units(plans: list[UnitPlan], summaries: str) -> list[UnitPlan]:
    """Write the summary of each shared unit of ``plans`` from its source's (where that has
    one); returns those written."""
    written = []
    for p in plans:
        if p.state == "shared":
            source = read_summary(os.path.join(summaries, f"{p.shared_with}.json"))
            if source:
                _write_shared(p, source, summaries)
                written.append(p)
    return written


class _Forward:
    """SIGTERM (and SIGINT) while units run: passed to every running unit, which checkpoints."""

    def __init__(self):
        self.procs, self.signum = [], None

    def __call__(self, signum, frame):
        self.signum = signum
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    proc.send_signal(signum)
                except ProcessLookupError:
                    pass


class _Running:
    """One process of the study: a unit's ``fibrejax run``, or a batch of seeds' ``fibrejax
    sweep --vary scene.seed=...``; the summaries of its units kept up to date."""

    def __init__(self, plans: list[UnitPlan], runs: str, summaries: str):
        self.plans, self.runs, self.summaries = plans, runs, summaries
        p = plans[0]
        out = p.run_dir or p.unit.run_dir(runs)
        if p.member is None:
            cmd = [sys.executable, "-m", "fibrejax", "run", p.unit.config, "--out", out]
            keys = p.overrides
        else:
            seeds = ",".join(str(q.unit.seed) for q in plans)
            cmd = [sys.executable, "-m", "fibrejax", "sweep", p.unit.config, "--vary",
                   f"scene.seed={seeds}", "--out", out]
            keys = [k for k in p.overrides if not k.startswith("scene.seed=")]
        for s in keys:
            cmd += ["--set", s]
        self.out = out
        if unpack(summaries, out):
            print(f"study: {p.unit.id}: its checkpoint unpacked from "
                  f"{pack_path(summaries, out)}", flush=True)
        if os.path.exists(os.path.join(out, "checkpoint.h5")):
            cmd.append("--resume")
        elif os.path.exists(os.path.join(out, "results.h5")):
            cmd.append("--overwrite")      # a results.h5 with no checkpoint: nothing to resume
        ids = ", ".join(q.unit.id for q in plans)
        print(f"study: {ids}: {' '.join(cmd[2:])}", flush=True)
        # its own process group: a Ctrl-C at the terminal reaches the study, which forwards it
        self.proc = subprocess.Popen(cmd, start_new_session=True)
        self.results = os.path.join(out, "results.h5")
        self.seen = None
        self.rolling = RollingPack(out, summaries)

    @property
    def name(self) -> str:
        return ", ".join(p.unit.id for p in self.plans)

    def _summaries(self, peak=None) -> None:
        for p in self.plans:
            _write_unit_summary(p, self.runs, self.summaries, peak_gb=peak)

    def _carry(self, code: int) -> None:
        """The run's pack: written when it stopped with its checkpoint saved (so that
        another machine resumes it), deleted when every unit of it is complete."""
        if all((p.summary or {}).get("status") == "complete" for p in self.plans):
            if drop_pack(self.summaries, self.out):
                print(f"study: {self.name}: complete; its resume pack deleted", flush=True)
        elif code in (130, 143):
            try:
                path = write_pack(self.out, self.summaries)
            except OSError as e:
                print(f"study: {self.name}: its resume pack was not written ({e})",
                      file=sys.stderr)
            else:
                if path:
                    print(_packed(self.name, path) + "; commit it with the summaries to "
                          "resume elsewhere", flush=True)

    def poll(self) -> int | None:
        """The run's exit status once it has ended (its summaries then written), else None."""
        pid, status, usage = os.wait4(self.proc.pid, os.WNOHANG)
        if pid:
            self.proc.returncode = os.waitstatus_to_exitcode(status)
            peak = usage.ru_maxrss / 1024 ** 2 if usage.ru_maxrss else None
            self._summaries(peak)
            code = self.proc.returncode
            code = 128 - code if code < 0 else code
            self._carry(code)
            return code
        try:
            mtime = os.stat(self.results).st_mtime
        except OSError:
            mtime = None
        if mtime and mtime != self.seen:
            self.seen = mtime
            self._summaries()
        try:
            self.rolling.refresh()
        except OSError as e:           # a full disk: the run goes on, the next hold retries
            print(f"study: {self.name}: its resume pack was not refreshed ({e})",
                  file=sys.stderr)
        return None


class RollingPack:
    """A running unit's resume pack, kept at its last finished hold.

    The run rewrites its hold checkpoint (atomically: a new file renamed over the old) at
    the end of its deposition and of every hold; :meth:`refresh` packs it again whenever
    it is a new file, so that summaries and packs committed while a run goes on lose at
    most the hold under way if the machine is lost outright (no signal, no checkpoint at
    the stop). A pack written mid-run is also what ``--pack`` would write after the stop.
    """

    def __init__(self, run_dir: str, summaries: str):
        self.run_dir, self.summaries = run_dir, summaries
        self.seen = self._stamp()          # a checkpoint there at the start is packed already
        # (or is the one just unpacked); only the run's new ones are packed

    def _stamp(self):
        try:
            st = os.stat(os.path.join(self.run_dir, HOLD_CHECKPOINT))
        except OSError:
            return None
        return st.st_ino, st.st_mtime_ns, st.st_size

    def refresh(self) -> str | None:
        """Pack the hold checkpoint if the run wrote a new one since the last look;
        returns the pack's path when it did."""
        stamp = self._stamp()
        if stamp is None or stamp == self.seen:
            return None
        self.seen = stamp
        return write_pack(self.run_dir, self.summaries)


def resummarize(study: Study, only: str | None = None, runs: str | None = None,
                summaries: str | None = None) -> int:
    """Write again, with this version's code, the summary of every selected run that has a
    results.h5 (a summary that grew, e.g. the gas ``profiles``), from the run's files alone;
    a run still going (its folder locked: fibrejax.io.runlock) is left to write its own.
    The units sharing a run are then written again from their source. Returns 0."""
    from ..io.runlock import FolderInUse, lock_folder
    runs = runs or study.runs
    summaries = summaries or study.summaries
    plans = plan(study, study.select(only), runs, summaries)
    try:
        names = sorted(os.listdir(runs))
    except OSError:
        names = []
    for p in plans:
        if p.state in ("shared", "waiting"):
            continue
        batch = _batch_of(p.unit, runs, names, summaries)
        if batch:
            p.run_dir, p.member = batch
        if not os.path.exists(os.path.join(p.run_dir, "results.h5")):
            continue
        try:
            lock = lock_folder(p.run_dir)
        except FolderInUse:
            print(f"study: {p.unit.id} is running: it writes its own summary")
            continue
        try:
            s = _write_unit_summary(p, runs, summaries)
        finally:
            lock.release()
        print(f"study: {p.unit.id}: " + (f"summary written again ({s['status']})" if s else
                                         "its results.h5 is unreadable: summary kept"))
    for p in _write_shared_units(plans, summaries):
        print(f"study: {p.unit.id}: summary written again (= {p.shared_with})")
    return 0


def pack_stopped(study: Study, only: str | None = None, runs: str | None = None,
                 summaries: str | None = None) -> int:
    """Write the resume pack (fibrejax.studies.packs) of every selected partial run from its
    last checkpoint, e.g. after a run was killed outright; a run still going (its folder
    locked) is left alone. Returns 0."""
    from ..io.runlock import FolderInUse, lock_folder
    runs = runs or study.runs
    summaries = summaries or study.summaries
    seen = set()
    for p in plan(study, study.select(only), runs, summaries):
        if p.state != "partial" or p.run_dir in seen \
                or not os.path.exists(os.path.join(p.run_dir, "checkpoint.h5")):
            continue
        seen.add(p.run_dir)
        try:
            lock = lock_folder(p.run_dir)
        except FolderInUse:
            print(f"study: {p.unit.id} is running: not packed (stop it first)")
            continue
        try:
            path = write_pack(p.run_dir, summaries)
        finally:
            lock.release()
        print(_packed(p.unit.id, path))
    return 0


def _packed(name: str, path: str) -> str:
    return f"study: {name}: checkpoint packed into {path} ({os.path.getsize(path) / 1e6:.1f} MB)"


def _ready_units(study: Study, waiting: list, all_plans: dict, runs: str, summaries: str,
                 batch: bool) -> tuple[list, list]:
    """(the launches of the waiting units whose U_mf source is done now, the units still
    waiting)."""
    ready = [p for p in plan(study, waiting, runs, summaries) if p.state in ("missing", "partial")]
    ids = {p.unit.id for p in ready}
    return batch_launches(ready, all_plans, runs, batch), [u for u in waiting if u.id not in ids]


def run_study(study: Study, only: str | None = None, runs: str | None = None,
              summaries: str | None = None, status_only: bool = False, jobs: int = 1,
              batch_seeds: str | None = None) -> int:
    """Print the status and cost, then run what is missing or partial (module docstring),
    ``jobs`` processes at a time (a unit, or a batch of seeds: on a CPU, one per core uses
    the machine without the cost of splitting one run); ``batch_seeds`` overrides the
    study's. Returns 0 when every selected unit is done, the stopping run's status
    otherwise."""
    from .spec import BATCH_SEEDS
    if not isinstance(jobs, int) or jobs < 1:
        raise ConfigError("--jobs", f"must be an integer >= 1, got {jobs!r}")
    mode = batch_seeds or study.batch_seeds
    if mode not in BATCH_SEEDS:
        raise ConfigError("--batch-seeds", f"must be one of {', '.join(BATCH_SEEDS)}, "
                                           f"got {mode!r}")
    runs = runs or study.runs
    summaries = summaries or study.summaries
    units = study.select(only)
    plans = plan(study, units, runs, summaries)
    print(f"study {study.name} ({study.path}): {len(plans)} unit(s); runs in {runs}, "
          f"summaries in {summaries}; {jobs} at a time")
    print(status_table(plans), flush=True)
    for w in warnings(plans):
        print(f"fibrejax: warning: {w}", file=sys.stderr)
    if status_only:
        return 0
    all_plans = {p.unit.id: p for p in plan(study, list(study.units), runs, summaries)}
    todo = [p for p in plans if p.state in ("missing", "partial")]
    batch = batching_on(mode) if todo else False
    todo = batch_launches(todo, all_plans, runs, batch)
    waiting = [p.unit for p in plans if p.state == "waiting"]
    forward = _Forward()
    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    failed, stopped, running = 0, 0, []
    try:
        while todo or running or waiting:
            if not todo and not running:
                # the units still waiting (their source may have been run by another node)
                ready, waiting = _ready_units(study, waiting, all_plans, runs, summaries, batch)
                if not ready:
                    break
                todo = ready
            while todo and len(running) < jobs and not forward.signum:
                launch = [p for p in todo.pop(0)
                          if (read_summary(p.unit.summary_path(summaries)) or {}).get("status")
                          != "complete"]      # finished meanwhile (another node of the study)
                if not launch:
                    continue
                running.append(_Running(launch, runs, summaries))
                forward.procs.append(running[-1].proc)
            if forward.signum:
                todo = []
            time.sleep(1.0 if forward.signum else 2.0)
            for r in list(running):
                code = r.poll()
                if code is None:
                    continue
                running.remove(r)
                forward.procs.remove(r.proc)
                for p in r.plans:
                    all_plans[p.unit.id].summary = p.summary
                if code in (130, 143) or forward.signum:
                    stopped = code or 128 + int(forward.signum)
                    print(f"study: stopped in {r.name} (status {code}); its checkpoint is "
                          "kept: run the study again to resume", file=sys.stderr)
                elif code != 0:
                    failed = code
                    print(f"study: {r.name} ended with status {code}; the study goes on",
                          file=sys.stderr)
                elif waiting:
                    # a unit held at its source's U_mf runs next, before the rest: it is
                    # short, and the figures at U_mf wait for it
                    ready, waiting = _ready_units(study, waiting, all_plans, runs, summaries,
                                                  batch)
                    todo = ready + todo
        if stopped:
            return stopped
        _write_shared_units(plans, summaries)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return failed

"""Ensembles: the members of a sweep run as one batched (vmapped) program.

Members differ only in traced values (parameters, initial states); they share the static
system, the time step and the shapes. Two pieces:

:class:`EnsembleProgram` (engine side, a pytree like the programs of :mod:`.programs`):
the member programs stacked on a leading *lane* axis; its ``step`` is the member step
under ``vmap``, and with a mesh the lanes are spread over the devices (``shard_map`` over
a ``jax.sharding.Mesh`` of one axis, each device running its own lanes; the inputs are
placed with a ``NamedSharding``). Under ``vmap`` the DEM's conds stay conds
(:mod:`fibrejax.batching`): the active-slot chunks are bounded by the fullest member of
a device's lanes, each member rebuilds its neighbour table only when it needs to. Its
host side answers the loop's questions for the whole batch: ``overflowed`` (any healthy
lane), ``regrow`` (every lane, to one common table size), ``check`` (raises
:class:`MemberFailure` naming the failing lanes).

:class:`Ensemble` (host side): which members run. A member that is not *live* (it failed,
or the job paused it, e.g. a settled bed waiting for the others) keeps its own state in
the job's records, and its lane computes a copy of a live member (the *donor*: its state
and its parameters), so it can neither poison the batch (NaN, runaway energy) nor change
what the others compute. Lanes beyond the members (the lane count is a multiple of the
device count) are such copies too. :meth:`Ensemble.advance` is :func:`.loop.advance` for
an ensemble: when members fail, they are reported (``Ensemble.on_failure``), masked, and
the chunk is redone from its start without them, so the others are exactly what a run
without the failed members computes.

:class:`Single` has the same interface for one plain run (no batch axis): the jobs are
written once for both (fibrejax/jobs/fluidization.py, deposition.py).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .._pytree import pytree_dataclass, static
from ..dem import system as dem
from ..errors import SimulationError
from .loop import ChunkReport, RunResult, advance
from .scan import SaveAt, concatenate_records

AXIS = "member"
"""Name of the mesh axis the lanes are spread over."""


class MemberFailure(SimulationError):
    """Lanes of an ensemble whose state failed the program's check: ``failures`` maps the
    lane index to the check's message."""

    def __init__(self, failures: dict[int, str]):
        self.failures = dict(failures)
        super().__init__("; ".join(f"member {b}: {m}" for b, m in sorted(failures.items())))


# --------------------------------------------------------------------------- pytrees of lanes
def lane(tree, b: int):
    """Lane ``b`` of a batched pytree (every leaf indexed on its leading axis)."""
    return jax.tree_util.tree_map(lambda a: a[b], tree)


def _dem_part(tree):
    if isinstance(tree, dem.DEMState):
        return tree
    return getattr(tree, "dem", None) if isinstance(getattr(tree, "dem", None), dem.DEMState) \
        else None


def _with_dem_part(tree, d):
    return d if isinstance(tree, dem.DEMState) else tree.replace(dem=d)


def common_tables(trees: list) -> list:
    """The trees with their DEM pair lists widened to the largest entries per sphere, cell
    capacity and partners per sphere among them (contents kept,
    fibrejax.dem.system.pad_table); others unchanged."""
    parts = [_dem_part(t) for t in trees]
    if any(p is None for p in parts):
        return list(trees)
    caps = [dem.table_capacity(p) for p in parts]
    common = tuple(max(c[k] for c in caps) for k in range(3))
    return [_with_dem_part(t, dem.pad_table(p, *common)) if c != common else t
            for t, p, c in zip(trees, parts, caps)]


def stack(trees: list, mesh: Mesh | None = None, strict: bool = False):
    """One batched pytree from equal-structured ones (leaves stacked on a new leading axis),
    placed lane-wise on ``mesh``.

    DEM tables are first widened to a common size (:func:`common_tables`). The static
    metadata is the first tree's; with ``strict`` it must be equal in all (programs: the
    same system, the same step structure), otherwise only the leaves must match (states:
    their pair lists' static sizes are made equal by :func:`common_tables`).
    """
    trees = common_tables(list(trees))
    flat = [jax.tree_util.tree_flatten(t) for t in trees]
    leaves0, treedef = flat[0]
    for k, (leaves, td) in enumerate(flat[1:], 1):
        if (strict and td != treedef) or len(leaves) != len(leaves0) or any(
                np.shape(a) != np.shape(b) for a, b in zip(leaves, leaves0)):
            raise ValueError(f"member {k} does not have the static structure of member 0 "
                             "(members may differ only in traced values)")
    out = jax.tree_util.tree_unflatten(
        treedef, [jnp.stack([f[0][i] for f in flat]) for i in range(len(leaves0))])
    return place(out, mesh)


def place(tree, mesh: Mesh | None):
    """``tree`` with every leaf's leading (lane) axis sharded over ``mesh`` (None: as is)."""
    if mesh is None:
        return tree
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec(AXIS)))


@jax.jit
def _gather_lanes(tree, src):
    return jax.tree_util.tree_map(lambda a: a[src], tree)


# --------------------------------------------------------------------------- the program
@pytree_dataclass
class EnsembleProgram:
    """Member programs stacked on a leading lane axis, run as one vmapped program.

    Attributes:
      members: a program of :mod:`.programs` (DEMProgram, CoupledProgram) whose every leaf
        has a leading lane axis [L, ...]; its static fields are the members' (one system).
      mesh: a one-axis ``jax.sharding.Mesh`` (axis :data:`AXIS`) the lanes are spread over
        (L a multiple of its size), or None (one device).
    """

    members: Any
    mesh: Any = static(default=None)

    @staticmethod
    def create(programs: list, mesh: Mesh | None = None) -> "EnsembleProgram":
        return EnsembleProgram(members=stack(programs, mesh, strict=True), mesh=mesh)

    @property
    def lanes(self) -> int:
        return int(jax.tree_util.tree_leaves(self.members)[0].shape[0])

    def member(self, b: int):
        """The program of lane ``b`` (an ordinary program)."""
        return lane(self.members, b)

    @property
    def dem_system(self):
        return self.members.dem_system

    def map(self, fn: Callable, *args):
        """``fn(member program, *member args)`` for every lane: vmap, per device with a mesh."""
        f = jax.vmap(fn)
        if self.mesh is not None:
            spec = PartitionSpec(AXIS)
            f = jax.shard_map(f, mesh=self.mesh, in_specs=(spec,) * (len(args) + 1),
                              out_specs=spec, check_vma=False)
        return f(self.members, *args)

    def prepare(self, state):
        return self.map(lambda p, s: p.prepare(s), state)

    def step(self, state, ctx=None):
        return self.map(lambda p, s, c: p.step(s, c), state, ctx)

    # -- host side --------------------------------------------------------------------------
    def failing(self, state, step_index: int = 0) -> dict[int, str]:
        """{lane: the member check's message} of the lanes whose state fails the check."""
        ok = np.asarray(_sane(self, state))
        out = {}
        for b in np.nonzero(~ok)[0]:
            b = int(b)
            try:
                self.member(b).check(lane(state, b), step_index)
                out[b] = "the state failed the ensemble's check"
            except SimulationError as e:
                out[b] = str(e)
        return out

    def overflowed(self, state) -> bool:
        """Whether the neighbour table of a lane whose state is sane overflowed (a failing
        lane's overflow is its failure's business: :meth:`check`)."""
        part = _dem_part(state)
        if part is None or getattr(self.members, "csys", None) is not None \
                and self.members.csys.frozen_bed:
            return False
        flags = np.asarray(part.nbrs.overflow).reshape(self.lanes, -1).any(axis=1)
        if not flags.any():
            return False
        bad = self.failing(state)
        return any(f and b not in bad for b, f in enumerate(flags))

    def regrow(self, state):
        """Every lane's table regrown (fibrejax.dem.system.regrow), then all widened to the
        largest: the lanes keep one shape."""
        lanes = [self.member(b).regrow(lane(state, b)) for b in range(self.lanes)]
        return stack(lanes, self.mesh)

    def check(self, state, step_index: int) -> None:
        """Raise :class:`MemberFailure` naming every lane whose state fails its member's check."""
        bad = self.failing(state, step_index)
        if bad:
            raise MemberFailure(bad)


@jax.jit
def _sane(program: EnsembleProgram, state):
    return program.map(lambda p, s: p.sane(s), state)


@dataclasses.dataclass(frozen=True)
class PerMember:
    """An observer of the member program applied to every lane (records get a lane axis
    after the record axis: [n_records, L, ...])."""

    fn: Callable

    def __call__(self, state, aux, program):
        return program.map(lambda p, s, a: self.fn(s, a, p), state, aux)


# --------------------------------------------------------------------------- host side
class Members:
    """Which members of a run are live, which failed (shared by :class:`Single` and
    :class:`Ensemble`).

    Attributes:
      size: number of members K.
      live: [K] bool, the members that run their own state now.
      failed: {member: message} of the members that failed (never live again).
      on_failure: called with (member, message) when a member fails.
    """

    def __init__(self, size: int):
        self.size = int(size)
        self.live = np.ones(self.size, bool)
        self.failed: dict[int, str] = {}
        self.on_failure: Callable[[int, str], None] = lambda m, msg: None

    def live_members(self) -> list[int]:
        return [int(m) for m in np.nonzero(self.live)[0]]

    def set_live(self, mask) -> None:
        """Members that run from now on (failed members stay out)."""
        mask = np.array(mask, bool).reshape(self.size)
        for m in self.failed:
            mask[m] = False
        self.live = mask

    def pause(self, m: int) -> None:
        self.live[m] = False


class Single(Members):
    """The members interface for one plain run: no batch axis, a failure stops the run."""

    lanes = 1
    mesh = None

    def __init__(self):
        super().__init__(1)

    def stack(self, trees: list):
        return trees[0]

    def program(self, programs: list):
        return programs[0]

    def member(self, tree, m: int):
        return tree

    def records(self, records: dict, m: int) -> dict:
        return records

    def observe(self, save: SaveAt | None) -> SaveAt | None:
        return save

    def advance(self, programs: list, state, n_steps: int, **kw) -> RunResult:
        """:func:`fibrejax.runner.advance` of the one program (a SimulationError stops it)."""
        return advance(programs[0], state, n_steps, **kw)


class Ensemble(Members):
    """The host side of an ensemble of ``size`` members spread over ``devices``.

    Args:
      size: number of members K.
      devices: the devices (default all of ``jax.devices()``); at most K are used, and
        the lane count L is K rounded up to a multiple of their number.
    """

    def __init__(self, size: int, devices=None):
        super().__init__(size)
        devs = list(jax.devices() if devices is None else devices)[:max(1, self.size)]
        self.devices = devs
        self.mesh = Mesh(np.array(devs), (AXIS,)) if len(devs) > 1 else None
        self.lanes = -(-self.size // len(devs)) * len(devs)

    # -- lanes ------------------------------------------------------------------------------
    def donor(self) -> int:
        live = self.live_members()
        if not live:
            raise SimulationError("every member of the ensemble has failed: "
                                  + "; ".join(f"member {m}: {msg}"
                                              for m, msg in sorted(self.failed.items())))
        return live[0]

    def sources(self) -> np.ndarray:
        """[L] member computed in each lane: the member itself if live, else the donor."""
        d = self.donor()
        return np.array([m if m < self.size and self.live[m] else d for m in range(self.lanes)],
                        np.int32)

    def stack(self, trees: list, strict: bool = False):
        """The batched tree of the K member trees (lanes of members not live: the donor's)."""
        return stack([trees[m] for m in self.sources()], self.mesh, strict)

    def program(self, programs: list) -> EnsembleProgram:
        """The EnsembleProgram of the K member programs (lanes not live: the donor's)."""
        return EnsembleProgram(members=self.stack(programs, strict=True), mesh=self.mesh)

    def view(self, tree):
        """A batched tree with the lanes of members not live replaced by the donor's."""
        return place(_gather_lanes(tree, jnp.asarray(self.sources())), self.mesh)

    def member(self, tree, m: int):
        return lane(tree, m)

    def records(self, records: dict, m: int) -> dict:
        return jax.tree_util.tree_map(lambda a: a[:, m], records)

    def observe(self, save: SaveAt | None) -> SaveAt | None:
        if save is None:
            return None
        return SaveAt(every=save.every, fns=tuple((n, PerMember(f)) for n, f in save.fns))

    # -- the loop ---------------------------------------------------------------------------
    def advance(self, programs: list, state, n_steps: int, *, chunk: int,
                save: SaveAt | None = None, hooks=(), stop=None, interrupt=None,
                max_regrow: int = 8, keep_records: bool = True, remat: bool = False) -> RunResult:
        """:func:`fibrejax.runner.advance` of the members' ``programs`` from the batched
        ``state`` (lanes as :meth:`stack` makes them; ``save`` as for one member, see
        :meth:`observe`).

        A chunk after which members fail (non-finite or runaway state) is redone from its
        start with them masked (:meth:`fail`); hooks and ``stop`` see only good chunks,
        with ``steps_done`` counted from this call's start. Raises SimulationError when
        every member has failed.
        """
        hooks = tuple(hooks)
        kept: list[dict] = []
        # the last good chunk's state and step count; "base": steps before this attempt
        track = {"state": state, "done": 0, "base": 0, "stop": False}

        def hook(report: ChunkReport):
            report = dataclasses.replace(report, steps_done=track["base"] + report.steps_done,
                                         steps_total=n_steps)
            for h in hooks:
                h(report)
            if keep_records and report.records:
                kept.append(report.records)
            track["stop"] = bool(stop is not None and stop(report))
            track["state"] = report.state
            track["done"] = report.steps_done

        while True:
            start, done = self.view(track["state"]), track["done"]
            track["base"] = done
            try:
                res = advance(self.program(programs), start, n_steps - done, chunk=chunk,
                              save=self.observe(save), hooks=(hook,),
                              stop=lambda r: track["stop"], interrupt=interrupt,
                              max_regrow=max_regrow, keep_records=False, remat=remat)
            except MemberFailure as e:
                new = [b for b in e.failures if b < self.size and self.live[b]]
                if not new:                 # only copies or paused members: just redo
                    continue
                for b in new:
                    self.fail(b, e.failures[b])
                self.donor()                # raises when none is left
                continue
            return RunResult(state=res.state, records=concatenate_records(kept),
                             steps=track["done"], stopped=res.stopped)

    def fail(self, m: int, message: str) -> None:
        """Mark member ``m`` failed (never live again) and report it."""
        self.live[m] = False
        self.failed[m] = message
        self.on_failure(m, message)


__all__ = ["AXIS", "EnsembleProgram", "Ensemble", "Single", "Members", "MemberFailure",
           "PerMember", "stack", "lane", "place", "common_tables"]

"""What XLA made of a jitted function: op counts of the compiled program and a profile split.

:func:`hlo_counts` counts, in the optimised HLO of a compiled function (every computation,
loop bodies and branches included), the fusions (on a GPU each is a kernel launch), the
while loops and conditionals (on a GPU each iteration or branch decision is a
device-to-host round trip), and the gathers and scatters left outside fusions.

:func:`profile_split` runs a function under ``jax.profiler.trace`` and adds up the time of
every executed XLA operation by the named scope (``jax.named_scope``) its HLO metadata
records, e.g. ``pairs``, ``bonds``: the split of one compiled step as it really runs
(nothing is timed apart from the rest). Operations outside every named scope are
reported as "other".
"""
from __future__ import annotations

import collections
import glob
import gzip
import json
import os
import re
import shutil
import tempfile

import jax

_NAME = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s+=\s+")
_OPCODE = re.compile(r"\s([a-z][a-z0-9\-]*)\(")
_OPNAME = re.compile(r'op_name="([^"]*)"')


def _instructions(text: str):
    """(name, opcode, line) of every instruction line of an HLO module's text."""
    for line in text.splitlines():
        m = _NAME.match(line)
        if not m:
            continue
        op = _OPCODE.search(line, m.end() - 1)     # the shape before it has no "word("
        if op:
            yield m.group(1), op.group(1), line


def compiled_text(jitted, *args, **kwargs) -> str:
    return jitted.lower(*args, **kwargs).compile().as_text()


def hlo_counts(jitted, *args, **kwargs) -> dict:
    """Counts of fusions, while loops, conditionals, gathers and scatters in the optimised HLO.

    Instructions nested inside fusions (a gather fused into a loop) are not counted apart.
    """
    text = compiled_text(jitted, *args, **kwargs)
    counts = collections.Counter()
    in_fused = False
    for line in text.splitlines():
        if line and not line.startswith(" "):
            # a computation header: fused computations hold the insides of fusions
            in_fused = line.lstrip("%").startswith(("fused_", "wrapped_"))
            continue
        if in_fused:
            continue
        for _, opcode, _ in _instructions(line):
            counts[opcode] += 1
    return {"fusions": counts["fusion"], "while": counts["while"],
            "conditional": counts["conditional"], "gather": counts["gather"],
            "scatter": counts["scatter"], "sort": counts["sort"]}


def _op_scopes(text: str, scopes) -> dict:
    """Instruction name -> the first of ``scopes`` found in its op_name path."""
    out = {}
    for name, _, line in _instructions(text):
        op = _OPNAME.search(line)
        path = op.group(1).split("/") if op else []
        out[name] = next((s for s in path if s in scopes), "other")
    return out


def profile_split(jitted, args, scopes, repeats: int = 1) -> dict:
    """Seconds per named scope of ``jitted(*args)`` (mean over ``repeats`` profiled calls).

    ``jitted`` must already be compiled for ``args`` (call it once first). Control-flow
    operations (while, conditional, call) are containers: only the operations they run
    are counted, so that nothing is counted twice; a CPU "small call" (a loop XLA compiles
    as one function, whose insides the profiler does not see) counts as one operation.
    """
    text = compiled_text(jitted, *args)
    owner = _op_scopes(text, set(scopes))
    # a loop XLA hoists into a "small call" is compiled as one function: the profiler sees
    # the call only, so it is counted as an operation, not as a container
    containers = {name for name, kind, line in _instructions(text)
                  if kind in ("while", "conditional")
                  or (kind == "call" and "xla_cpu_small_call" not in line)}
    tmp = tempfile.mkdtemp(prefix="fibrejax-prof-")
    try:
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            for _ in range(repeats):
                jax.block_until_ready(jitted(*args))
        path = glob.glob(os.path.join(tmp, "**", "*.json.gz"), recursive=True)[0]
        with gzip.open(path) as f:
            trace = json.load(f)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    total = collections.Counter()
    for e in events:
        name = e.get("name")
        if e.get("ph") != "X" or name not in owner or name in containers:
            continue
        total[owner[name]] += e.get("dur", 0.0) * 1e-6 / repeats
    return {s: total.get(s, 0.0) for s in list(scopes) + ["other"]}

"""fibrejax's pair list against jax-md's cell-list neighbour list, an independent implementation.

fibrejax builds its own compact owner-sorted list (fibrejax/dem/neighbours.py, periodic in
x and z, walls in y); jax-md (jax_md.partition.neighbor_list, OrderedSparse format) builds
the same set of pairs within the cut-off by its own cell list. The y direction is made
non-periodic for jax-md by padding its box by more than a cut-off above the spheres.
"""
import jax.numpy as jnp
import numpy as np
import pytest

jax_md = pytest.importorskip("jax_md")
from jax_md import partition, space  # noqa: E402

from fibrejax.dem import neighbours as nb  # noqa: E402

R = 1.0e-3


def _fibrejax_pairs(x, lengths, skin):
    spec = nb.make_spec(lengths, R, skin, n_per_fibre=1)
    pairs = nb.allocate(jnp.asarray(x), spec)
    assert not bool(pairs.did_buffer_overflow)
    owner = np.asarray(pairs.owner).reshape(-1)
    idx = np.asarray(pairs.idx).reshape(-1)
    N = x.shape[0]
    return {(int(i), int(j)) for i, j in zip(owner, idx) if j < N}, spec.cutoff


def _jaxmd_pairs(x, lengths, cutoff):
    Lx, Ly, Lz = lengths
    box = jnp.asarray([Lx, Ly + 2.0 * cutoff, Lz])   # y: no image within reach
    displacement, _ = space.periodic(box)
    fn = partition.neighbor_list(displacement, box, cutoff, capacity_multiplier=2.0,
                                 format=partition.NeighborListFormat.OrderedSparse)
    nbrs = fn.allocate(jnp.asarray(x))
    assert not bool(nbrs.did_buffer_overflow)
    i, j = (np.asarray(a) for a in nbrs.idx)
    N = x.shape[0]
    return {(int(min(a, b)), int(max(a, b))) for a, b in zip(i, j) if a < N and b < N}


def _distance(x, lengths, i, j):
    d = x[j] - x[i]
    for a in (0, 2):
        d[a] -= lengths[a] * np.round(d[a] / lengths[a])
    return float(np.linalg.norm(d))


@pytest.mark.parametrize("seed", [0, 1])
def test_pair_list_holds_exactly_jaxmds_pairs_within_the_cutoff(seed):
    # 600 spheres of a dense random cloud in a 20 x 20 x 20 mm box periodic in x and z,
    # with spheres straddling the x and z boundaries. Every pair jax-md finds within the
    # cut-off must be in fibrejax's list; fibrejax may list candidates a little beyond the
    # cut-off (they carry no force), never miss one within it. Pairs whose distance is
    # within 1e-12 m of the cut-off are left out of the comparison (round-off decides).
    rng = np.random.default_rng(seed)
    lengths = (0.02, 0.02, 0.02)
    x = rng.uniform([0.0, R, 0.0], [lengths[0], lengths[1] - R, lengths[2]], size=(600, 3))
    ours, cutoff = _fibrejax_pairs(x, lengths, skin=0.4 * R)
    theirs = _jaxmd_pairs(x, lengths, cutoff)
    near = lambda p: abs(_distance(x, lengths, *p) - cutoff) < 1e-12
    inside = {p for p in ours if _distance(x, lengths, *p) < cutoff and not near(p)}
    theirs = {p for p in theirs if not near(p)}
    assert len(theirs) > 300                          # a dense cloud: many pairs
    assert theirs <= ours, sorted(theirs - ours)[:5]  # nothing within reach is missed
    assert inside == theirs
    wraps = [p for p in theirs if abs(x[p[0], 0] - x[p[1], 0]) > 0.5 * lengths[0]]
    assert wraps                                      # the periodic images were exercised

"""Building a scene: fibres of a given shape at random positions and orientations.

Random sequential addition (host-side numpy): a candidate fibre (random centre,
isotropic random axis, a random roll about it for shapes that are not straight;
shapes in :mod:`fibrejax.scene.shapes`) is accepted if all its spheres lie inside the insertion
slab and none comes closer than (1 + gap) d to a sphere of an accepted fibre
(minimum image in x and z). A uniform hash grid keeps each test local.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .shapes import FIBRE_SHAPES

# Random sequential addition of spheres jams near solid fraction 0.38 and of
# rods lower; above this fraction of the insertion volume we refuse at once.
MAX_INSERT_FRACTION = 0.30


def place(centre, axis, body, roll: float | None = None):
    """Sphere centres (m) of a fibre whose body-frame offsets ``body`` [n, 3] are turned so
    that the body's first axis is the unit vector ``axis`` (and its second axis is turned by
    ``roll`` radians about it), then moved to ``centre``."""
    if roll is None:                                   # a straight fibre needs no roll
        return centre[None, :] + body[:, 0:1] * axis[None, :]
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e2 = np.cross(axis, helper)
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(axis, e2)
    e2, e3 = math.cos(roll) * e2 + math.sin(roll) * e3, -math.sin(roll) * e2 + math.cos(roll) * e3
    return centre[None, :] + body @ np.stack([axis, e2, e3])


def random_unit_vectors(rng, m):
    v = rng.normal(size=(m, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def check_fits(n_fibres: int, n: int, d: float, lengths, insert_height: float):
    """Refuse a box smaller than a fibre and more fibres than can be inserted."""
    Lx, Ly, Lz = lengths
    L_f = n * d
    for name, L in (("x", Lx), ("z", Lz)):
        if L <= L_f + d:
            raise ConfigError(
                "domain.size", f"the box {name}-length {L:.4g} m must exceed the fibre length "
                f"plus one sphere diameter ({L_f + d:.4g} m) so a fibre never meets its periodic image")
    if insert_height <= L_f + d or Ly < insert_height:
        raise ConfigError(
            "domain.insert_height", f"insertion height {insert_height:.4g} m must be in "
            f"({L_f + d:.4g}, {Ly:.4g}] m (fibre length plus a diameter, up to the box height)")
    v_solid = n_fibres * n * math.pi / 6.0 * d ** 3
    v_box = Lx * Lz * insert_height
    max_f = int(MAX_INSERT_FRACTION * v_box / (n * math.pi / 6.0 * d ** 3))
    if v_solid > MAX_INSERT_FRACTION * v_box:
        raise ConfigError(
            "fibres.n_fibres", f"{n_fibres} fibres do not fit: random insertion needs a solid fraction "
            f"<= {MAX_INSERT_FRACTION} of the insertion volume, i.e. at most {max_f} fibres here")


def insert_fibres(n_fibres: int, n: int, d: float, lengths, insert_height: float | None = None,
                  seed: int = 0, gap: float = 0.02, max_tries_per_fibre: int = 2000,
                  shape: str = "straight", curvature: float = 0.0):
    """Positions [F, n, 3] (m) of non-touching fibres of ``shape`` in 0 < y < insert_height.

    Fibre positions are unwrapped (contiguous); their centres lie in the box.
    Raises ConfigError if the fibres cannot be placed.
    """
    Lx, Ly, Lz = (float(v) for v in lengths)
    H = Ly if not insert_height else float(insert_height)
    check_fits(n_fibres, n, d, (Lx, Ly, Lz), H)
    rng = np.random.default_rng(seed)
    body = FIBRE_SHAPES.get(shape)(n, d, curvature)
    r = d / 2.0
    dmin = (1.0 + gap) * d
    # hash cells at least dmin wide, so the 27 surrounding cells hold every close sphere
    ncx, ncy, ncz = max(1, int(Lx // dmin)), max(1, int(H // dmin)), max(1, int(Lz // dmin))
    csx, csy, csz = Lx / ncx, H / ncy, Lz / ncz
    cap = 16
    grid = -np.ones((ncx, ncy, ncz, cap), dtype=np.int64)
    fill = np.zeros((ncx, ncy, ncz), dtype=np.int64)
    pts = np.zeros((n_fibres * n, 3))
    count = 0
    period = np.array([Lx, 0.0, Lz])
    shifts = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    out = np.zeros((n_fibres, n, 3))
    lo_y, hi_y = r + gap * d, H - r - gap * d

    def cells(P):
        ix = np.floor(np.mod(P[:, 0], Lx) / csx).astype(int) % ncx
        iy = np.clip(np.floor(P[:, 1] / csy).astype(int), 0, ncy - 1)
        iz = np.floor(np.mod(P[:, 2], Lz) / csz).astype(int) % ncz
        return ix, iy, iz

    for f in range(n_fibres):
        for _ in range(max_tries_per_fibre):
            c = rng.uniform((0.0, 0.0, 0.0), (Lx, H, Lz))
            u = random_unit_vectors(rng, 1)[0]
            P = place(c, u, body, None if shape == "straight" else rng.uniform(0.0, 2 * math.pi))
            if P[:, 1].min() < lo_y or P[:, 1].max() > hi_y:
                continue
            ix, iy, iz = cells(P)
            cx = (ix[:, None] + shifts[None, :, 0]) % ncx
            cy = np.clip(iy[:, None] + shifts[None, :, 1], 0, ncy - 1)
            cz = (iz[:, None] + shifts[None, :, 2]) % ncz
            cand = grid[cx, cy, cz].reshape(n, -1)
            valid = cand >= 0
            if valid.any():
                q = pts[np.where(valid, cand, 0)]
                dv = q - P[:, None, :]
                dv -= period * np.round(dv / np.where(period > 0, period, 1.0))
                d2 = np.sum(dv * dv, axis=-1)
                if np.any(valid & (d2 < dmin * dmin)):
                    continue
            if np.any(fill[ix, iy, iz] >= cap):
                continue
            for s in range(n):
                grid[ix[s], iy[s], iz[s], fill[ix[s], iy[s], iz[s]]] = count
                fill[ix[s], iy[s], iz[s]] += 1
                pts[count] = P[s]
                count += 1
            out[f] = P
            break
        else:
            raise ConfigError(
                "fibres.n_fibres", f"could only insert {f} of {n_fibres} fibres without contact "
                f"after {max_tries_per_fibre} tries for the next one; use fewer fibres or a larger "
                "domain.insert_height / domain.size")
    return out

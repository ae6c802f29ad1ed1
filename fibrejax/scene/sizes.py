"""Sizes of a scene that follow from its config alone: sphere diameter, gas cells.

Plain arithmetic on the config (no arrays are made), so a scene can be sized, and
refused, before anything is allocated.
"""
from __future__ import annotations

import math

from ..config import Config
from ..errors import ConfigError
from ..dem.params import equal_volume_sphere_diameter


def sphere_diameter(cfg: Config) -> float:
    """Sphere diameter d_s (m): ``fibres.sphere_diameter``, else d_eq / n^(1/3) (Table 1)."""
    f = cfg.fibres
    if f.sphere_diameter > 0:
        return f.sphere_diameter
    return equal_volume_sphere_diameter(f.d_eq, f.spheres_per_fibre)


def grid_shape(cfg: Config, sphere_diameter: float) -> tuple[int, int, int]:
    """Gas cells (nx, ny, nz): ``grid.cells``, or cells of about ``grid.cell_size`` diameters.

    With ``grid.cells`` = (0, 0, 0) the count along each side is rounded down, so cells
    are at least cell_size sphere diameters (m) wide.
    """
    cells = cfg.grid.cells
    if all(c != 0 for c in cells):
        return tuple(int(c) for c in cells)
    if any(c != 0 for c in cells):
        raise ConfigError("grid.cells", "give all three counts (nx, ny, nz) or none (0, 0, 0)")
    h = cfg.grid.cell_size * sphere_diameter
    # 0.03 / 0.005 -> 6, not 5
    return tuple(max(1, int(math.floor(L / h * (1 + 1e-9)))) for L in cfg.domain.size)

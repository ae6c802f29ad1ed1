"""The scene config: one frozen dataclass per TOML section, and :class:`Config` holding them.

Every key is a :func:`fibrejax.config.fields.setting` with its default (the seed
paper's materials where it has one), unit, allowed range and one-line doc; the
key tables of ``docs/configs.md`` are generated from them
(``python -m fibrejax.config.docs``). Key names are the engine's names
(``material.nu_c`` is ``DEMParams.nu_c``).

Annotations here are real types (no ``from __future__ import annotations``):
:mod:`fibrejax.config.fields` reads a field's kind from its annotation.
"""
import dataclasses
from typing import ClassVar

from ..errors import ConfigError
from . import choices
from .fields import INF, Section, Table, setting


def _positive(default, unit, doc, **kw):
    return setting(default, unit=unit, lo=0.0, lo_open=True, doc=doc, **kw)


def _fraction(default, doc, **kw):
    return setting(default, lo=0.0, hi=1.0, doc=doc, **kw)


@dataclasses.dataclass(frozen=True)
class SceneSection(Section):
    NAME: ClassVar[str] = "scene"
    name: str = setting("scene", doc="label of the run in output files; the default output "
                        "directory is `runs/<name>`, and then it must be a plain file name "
                        "(not empty, `.` or `..`, no `/`, no control characters)")
    seed: int = setting(0, lo=0, doc="random seed of the fibre insertion (positions and "
                        "orientations)")
    job: str = setting("auto", choices=choices.jobs,
                       doc="the job `fibrejax run` runs: \"auto\" = `deposition` when "
                       "`gas.enabled` is false, else `fluidization` (a frozen bed with "
                       "`gas.frozen_bed`); or a job's name from the registry "
                       "(fibrejax/experiments/__init__.py)")


@dataclasses.dataclass(frozen=True)
class FibresSection(Section):
    NAME: ClassVar[str] = "fibres"
    n_fibres: int = setting(100, lo=1, doc="number of fibres N_f")
    spheres_per_fibre: int = setting(
        6, lo=1, hi=64, doc="spheres per fibre n; the fibre aspect ratio AR = n (touching "
        "spheres); n = 1 gives single spheres and no bonds")
    d_eq: float = _positive(
        3.969e-3, "m", "volume-equivalent fibre diameter; sphere diameter d_s = d_eq / n^(1/3), "
        "so fibres of any AR have the same volume (the paper's rule)")
    sphere_diameter: float = setting(
        0.0, unit="m", lo=0.0, doc="sphere diameter d_s directly; if > 0 it overrides "
        "`fibres.d_eq`")
    shape: str = setting("straight", choices=choices.fibre_shapes,
                         doc="shape of a fibre at insertion, stress-free (the bonds keep it): "
                         "a straight chain, or an arc of curvature `fibres.curvature` "
                         "(fibrejax/scene/shapes.py)")
    curvature: float = setting(0.0, unit="1/m", lo=0.0,
                               doc="curvature 1/R of the centre line of an \"arc\" fibre; "
                               "the chain must not close on itself: n d < 1.8 pi R")


@dataclasses.dataclass(frozen=True)
class MaterialSection(Section):
    NAME: ClassVar[str] = "material"
    rho: float = _positive(500.0, "kg/m^3", "fibre (sphere) density rho_f")
    E_c: float = _positive(4.4e9, "Pa", "Young's modulus of the Hertz contacts E_c")
    nu_c: float = setting(0.3, lo=0.0, hi=0.5, doc="Poisson ratio of the contacts; the paper "
                          "does not give it (0.3 assumed)")
    zeta: float = setting(0.3, lo=0.0, hi=0.5, doc="Poisson ratio of the bonds zeta, "
                          "G_b = E_b / (2 (1 + zeta)); the paper does not give it")
    mu: float = setting(0.485, lo=0.0, doc="sphere-sphere sliding friction coefficient "
                        "(Coulomb cap mu F_n)")
    mu_wall: float = setting(0.485, lo=0.0, doc="sphere-wall sliding friction coefficient "
                             "(bottom and top planes)")
    beta_c: float = _fraction(1.63e-2, "contact damping coefficient of eqs 2.7-2.8; 1.63e-2 "
                              "gives e = 0.95")
    E_b: float = _positive(4.4e9, "Pa", "bond Young's (bending) modulus E_b of eqs 2.1-2.4; "
                           "unused when n = 1")
    beta_b: float = _fraction(3.35e-2, "bond damping coefficient of eqs 2.9-2.12; 3.35e-2 "
                              "gives e_b = 0.9")


@dataclasses.dataclass(frozen=True)
class DomainSection(Section):
    NAME: ClassVar[str] = "domain"
    size: tuple[float, ...] = setting(
        (0.06, 0.15, 0.024), unit="m", lo=0.0, lo_open=True, length=3,
        doc="box (Lx, Ly, Lz); y is vertical, so the paper's l x b x h is (l, h, b); periodic "
        "in x and z, walls at y = 0 (gas inlet) and y = Ly (outlet)")
    insert_height: float = setting(0.0, unit="m", lo=0.0, doc="fibres are inserted at random "
                                   "in 0 < y < insert_height; 0 = the whole box")
    gravity: float = setting(9.81, unit="m/s^2", lo=0.0, doc="gravitational acceleration, "
                             "along -y")


@dataclasses.dataclass(frozen=True)
class DemSection(Section):
    NAME: ClassVar[str] = "dem"
    tangential: str = setting(
        "thornton-yin", choices=choices.tangential_models,
        doc="tangential contact model: Mindlin-Deresiewicz with Thornton & Yin (1991) loading "
        "history (the paper), or a no-slip Mindlin spring `8 G* a` with a Coulomb cap "
        "(simpler, no turning-point history)")
    dt_fraction: float = setting(0.4, lo=0.0, lo_open=True, hi=0.5,
                                 doc="DEM step as a fraction of dt_crit = min(eq 3.1 bond "
                                 "limit, Hertz/Rayleigh limit)")
    dt: float = setting(0.0, unit="s", lo=0.0, doc="explicit DEM step instead; refused above "
                        "0.5 dt_crit; 0 = use `dem.dt_fraction`")
    skin: float = setting(0.2, unit="sphere diameters", lo=0.0, lo_open=True, hi=2.0,
                          doc="neighbour-list skin: pairs closer than 2 r + skin are listed; "
                          "the list is rebuilt when a sphere has moved more than skin / 2")
    chunk_steps: int = setting(2000, lo=1, doc="DEM steps per compiled chunk of the deposition "
                               "between host checks (progress, settling, NaN, list overflow); "
                               "the fluidization checks once per `output.series_interval`")


@dataclasses.dataclass(frozen=True)
class DepositionSection(Section):
    NAME: ClassVar[str] = "deposition"
    time: float = _positive(0.5, "s", "maximum simulated time of the fall under gravity")
    settle_velocity: float = _positive(5e-3, "m/s", "settled (and the fall ends early) only "
                                       "when the rms sphere speed is below this, ...")
    min_time: float = setting(0.0, unit="s", lo=0.0,
                              doc="... not before this time; 0 = the free-fall time of the "
                              "highest sphere to the floor, sqrt(2 y_max / g) ...")
    height_tolerance: float = setting(0.02, unit="sphere diameters", lo=0.0, lo_open=True,
                                      doc="... and when the bed height (eq 4.1) changed by at "
                                      "most this between two checks (`dem.chunk_steps` apart)")
    modulus: float = setting(0.0, unit="Pa", lo=0.0,
                             doc="fall at contact and bond moduli capped at this (a larger "
                             "DEM step), then stiffen to [material] in stages of sqrt(10); "
                             "0 = fall at the material's moduli")
    quench_steps: int = setting(1000, lo=1, doc="DEM steps of one quench cycle of a "
                                "stiffening stage (velocities zeroed, then these steps)")
    quench_cycles: int = setting(2, lo=1, doc="quench cycles per stiffening stage (twice as "
                                 "many at the target moduli)")


@dataclasses.dataclass(frozen=True)
class GasSection(Section):
    NAME: ClassVar[str] = "gas"
    enabled: bool = setting(True, doc="false = dry run: deposition only, no gas phase, no sweep")
    rho_g: float = _positive(1.204, "kg/m^3", "gas density (the paper's value, air at 20 C and "
                             "1 atm)")
    mu_g: float = _positive(1.81e-5, "Pa s", "gas viscosity; the paper does not state it: air "
                            "at 20 C")
    kernel: str = setting("cic", choices=choices.mapping_kernels,
                          doc="sphere-grid mapping kernel for porosity, interpolation and force "
                          "spreading: trilinear cloud-in-cell (8 nodes) or triangular-shaped "
                          "cloud (27 nodes, smoother)")
    cfl: float = setting(0.3, lo=0.0, lo_open=True, hi=1.0,
                         doc="CFL number of the gas step (advective and viscous limits)")
    dt: float = setting(0.0, unit="s", lo=0.0,
                        doc="explicit gas step instead; rounded down to a whole number of DEM "
                        "steps; refused above the grid's stability limit (CFL 1 and the largest "
                        "stable viscous number at the sweep's largest gas speed), above half "
                        "`protocol.hold_time` and above `output.series_interval`; 0 = from "
                        "`gas.cfl`")
    frozen_bed: bool = setting(False, doc="true = the deposited bed is held fixed and only the "
                               "gas is solved (no DEM cost): gas through a packed bed")


@dataclasses.dataclass(frozen=True)
class DragSection(Section):
    NAME: ClassVar[str] = "drag"
    law: str = setting("di_felice", choices=choices.drag_laws,
                       doc="drag law: Di Felice (1994), the paper's eqs 2.17-2.20; or Gidaspow "
                       "(1994): Ergun below eps = 0.8, Wen & Yu above; `\"ergun_wen_yu\"` is "
                       "another name for the same law")
    constants: Table = setting((), doc="constants of the drag law, an inline table such as "
                               "`{ c0 = 0.63 }`; the names are those of the law's parameters "
                               "(table below); constants not given take the law's defaults")

    def check(self) -> None:
        if not self.constants:
            return
        allowed = choices.drag_law_constants(self.law)
        for name, value in self.constants:
            if name not in allowed:
                raise ConfigError(f"drag.constants.{name}", f"not a constant of drag law "
                                  f"{self.law!r}; allowed: {', '.join(allowed)}")
            lo, hi = allowed[name]["range"]
            if not lo <= value <= hi:
                raise ConfigError(f"drag.constants.{name}", f"must be in [{lo:g}, {hi:g}] "
                                  f"({allowed[name]['unit']}), got {value!r}")


@dataclasses.dataclass(frozen=True)
class GridSection(Section):
    NAME: ClassVar[str] = "grid"
    cells: tuple[int, ...] = setting(
        (0, 0, 0), unit="cells", lo=0, length=3,
        doc="gas cells (nx, ny, nz); give all three or none; [0, 0, 0] = from `grid.cell_size`")
    cell_size: float = setting(
        2.0, unit="sphere diameters", lo=1.0,
        doc="target gas cell size when `grid.cells` = [0, 0, 0]; the count along each side is "
        "rounded down, so cells are at least this large; cells smaller than a sphere are refused")


@dataclasses.dataclass(frozen=True)
class ProtocolSection(Section):
    NAME: ClassVar[str] = "protocol"
    velocities: tuple[float, ...] = setting(
        (0.2, 0.4, 0.6, 0.8, 1.0), unit="m/s", lo=0.0, lo_open=True,
        doc="superficial gas velocities U of the sweep, in ascending order")
    hold_time: float = _positive(0.5, "s", "simulated time at each U")
    average_time: float = _positive(0.25, "s", "averaging window at the end of each hold (means "
                                    "and the pdfs of `results.h5`)")
    mode: str = setting("ascending", choices=("ascending", "independent"),
                        doc="each U continues from the bed of the previous U (ascending), or "
                        "starts again from the deposited bed (independent)")


@dataclasses.dataclass(frozen=True)
class FidelitySection(Section):
    NAME: ClassVar[str] = "fidelity"
    precision: str = setting("float32", choices=("float32", "float64"),
                             doc="floating-point precision of every array")


@dataclasses.dataclass(frozen=True)
class OutputSection(Section):
    NAME: ClassVar[str] = "output"
    dir: str = setting("", doc="output directory; the command line's `--out` overrides it; "
                       "\"\" = `runs/<scene.name>`")
    snapshots: int = setting(10, lo=0, doc="particle snapshots written during the deposition")
    snapshot_interval: float = _positive(0.1, "s", "simulated time between particle and gas "
                                         "snapshots during the fluidization")
    series_interval: float = _positive(0.005, "s", "simulated time between time-series records; "
                                       "also the lag of the mixing rate (eq 4.2)")
    checkpoint_interval: float = _positive(60.0, "s (wall clock)", "wall-clock seconds between "
                                           "checkpoints (`--resume` continues from the last)")


def _section(cls):
    return dataclasses.field(default_factory=cls)


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated scene: one frozen section per TOML table (``cfg.material.E_c``)."""

    scene: SceneSection = _section(SceneSection)
    fibres: FibresSection = _section(FibresSection)
    material: MaterialSection = _section(MaterialSection)
    domain: DomainSection = _section(DomainSection)
    dem: DemSection = _section(DemSection)
    deposition: DepositionSection = _section(DepositionSection)
    gas: GasSection = _section(GasSection)
    drag: DragSection = _section(DragSection)
    grid: GridSection = _section(GridSection)
    protocol: ProtocolSection = _section(ProtocolSection)
    fidelity: FidelitySection = _section(FidelitySection)
    output: OutputSection = _section(OutputSection)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if not isinstance(getattr(self, f.name), f.type):
                raise ConfigError(f.name, f"must be a {f.type.__name__}, got "
                                          f"{type(getattr(self, f.name)).__name__}")


SECTIONS: dict[str, type[Section]] = {f.name: f.type for f in dataclasses.fields(Config)}
"""Section name -> section class, in file order."""

MOVED = {"material.nu": "material.nu_c", "gas.drag": "drag.law"}
"""Keys of earlier versions and where they live now (named in the unknown-key message)."""

__all__ = ["Config", "SECTIONS", "MOVED", "INF"] + [c.__name__ for c in SECTIONS.values()]

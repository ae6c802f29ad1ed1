"""The scene config: one frozen dataclass per TOML section, and :class:`Config` holding them.

Every key is a :func:`fibrejax.config.fields.setting` with its default (the seed
paper's materials where it has one), unit, allowed range and one-line doc; the
key tables of ``docs/configs.md`` are generated from them
(``python -m fibrejax.docgen``). Key names are the engine's names
(``material.nu_c`` is ``DEMParams.nu_c``).

Annotations here are real types (no ``from __future__ import annotations``):
:mod:`fibrejax.config.fields` reads a field's kind from its annotation.
"""
import dataclasses
from typing import ClassVar

from .. import defaults
from ..errors import ConfigError
from . import choices
from .fields import INF, Section, Table, meta_of, setting


def _positive(default, unit, doc, **kw):
    return setting(default, unit=unit, lo=0.0, lo_open=True, doc=doc, **kw)


def _fraction(default, doc, **kw):
    return setting(default, lo=0.0, hi=1.0, doc=doc, **kw)


def _module_names(names: tuple) -> str | None:
    """``scene.plugins``: every entry a dotted Python module name (``mypkg.models``)."""
    for name in names:
        if not all(part.isidentifier() for part in name.split(".")):
            return f"every entry must be a Python module name (mypkg.models), got {name!r}"
    return None


@dataclasses.dataclass(frozen=True)
class SceneSection(Section):
    NAME: ClassVar[str] = "scene"
    name: str = setting("scene", doc="label of the run in output files; the default output "
                        "directory is `runs/<name>`, and then it must be a plain file name "
                        "(not empty, `.` or `..`, no `/`, no control characters)")
    seed: int = setting(0, lo=0, doc="random seed of the fibre insertion (positions and "
                        "orientations)")
    job: str = setting("auto", choices=choices.jobs,
                       doc="the job `fibrejax run` runs: \"auto\" = `ensemble` when "
                       "`ensemble.vary` is set, else `deposition` when `gas.enabled` is "
                       "false, else `fluidization` (a frozen bed with `gas.frozen_bed`) "
                       "(fibrejax.jobs.auto_job); or a job's name from the registry "
                       "(fibrejax/jobs/__init__.py); \"fluidization\" needs "
                       "`gas.enabled` = true")
    plugins: tuple[str, ...] = setting(
        (), empty=True, rule=_module_names,
        doc="modules imported (once) before the names this file gives are checked: a user's "
        "models and jobs registered there can then be named here (docs/architecture.md, "
        "Plugins); an installed package can instead declare an entry point in the group "
        "`fibrejax.plugins`")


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
    model: str = setting("bonded", choices=choices.fibre_models,
                         doc="\"bonded\": spheres joined by the bonds of eqs 2.1-2.4 (the fibre "
                         "bends; the bond wave limit eq 3.1 sets the step); \"rigid\": each "
                         "fibre one rigid body (fibrejax/dem/rigid.py: no bonds, `material.E_b` "
                         "unused, the contacts alone set the step)")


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
    gravity: float = setting(9.81, unit="m/s^2", lo=0.0, lo_open=True,
                             doc="gravitational acceleration, along -y; > 0 (without it no "
                             "bed settles and none is fluidized)")


@dataclasses.dataclass(frozen=True)
class DemSection(Section):
    NAME: ClassVar[str] = "dem"
    normal: str = setting(
        defaults.NORMAL_LAW, choices=choices.normal_laws,
        doc="normal contact law: Hertz with the damping of eq 2.7 (the paper; its constants "
        "are `material.E_c`, `nu_c`, `beta_c`), or a linear spring-dashpot with its own "
        "stiffness and restitution (`dem.normal_constants`; a cheap model for exploration)")
    normal_constants: Table = setting(
        (), doc="constants of the normal law, an inline table such as `{ k_n = 2e5, e = 0.8 }`; "
        "the names are those of the law's parameters (table below); constants not given take "
        "the law's defaults")
    tangential: str = setting(
        defaults.TANGENTIAL_MODEL, choices=choices.tangential_models,
        doc="tangential contact model: Mindlin-Deresiewicz with Thornton & Yin (1991) loading "
        "history (the paper), or a no-slip Mindlin spring `8 G* a` with a Coulomb cap "
        "(simpler, no turning-point history)")
    tangential_constants: Table = setting(
        (), doc="constants of the tangential model, as `dem.normal_constants` (the registered "
        "models have none of their own: they use `material.mu`, `mu_wall`, `E_c`, `nu_c`, "
        "`beta_c`)")
    dt_fraction: float = setting(0.4, lo=0.0, lo_open=True, hi=0.5,
                                 doc="DEM step as a fraction of dt_crit = min(eq 3.1 bond "
                                 "limit, the normal contact law's limit: Rayleigh for Hertz)")
    dt: float = setting(0.0, unit="s", lo=0.0, doc="explicit DEM step instead; refused above "
                        "0.5 dt_crit; 0 = use `dem.dt_fraction`")
    impact_speed: float = setting(0.0, unit="m/s", lo=0.0,
                                  doc="the fastest impact speed expected; > 0 also caps the "
                                  "step at the normal law's contact time of a head-on "
                                  "impact at that speed over `dem.contact_steps` (soft "
                                  "contacts hit fast "
                                  "outlast only a few stable steps: docs/accuracy.md); 0 = off")
    contact_steps: int = setting(20, lo=2, doc="steps per contact at `dem.impact_speed` (the "
                                 "restitution error falls as 1 / steps^2: 20 gives ~1e-3)")
    skin: float = setting(0.2, unit="sphere diameters", lo=0.0, lo_open=True, hi=2.0,
                          doc="neighbour-list skin: pairs closer than 2 r + skin are listed; "
                          "the list is rebuilt when a sphere has moved more than skin / 2")
    chunk_steps: int = setting(2000, lo=1, hi=1_000_000,
                               doc="DEM steps per compiled chunk of the deposition "
                               "between host checks (progress, settling, NaN, list overflow; "
                               "Ctrl-C and SIGTERM wait for the chunk's end); at most the "
                               "fall's own steps; the fluidization checks once per "
                               "`output.series_interval`")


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
    quench_steps: int = setting(1000, lo=1, hi=1_000_000,
                                doc="DEM steps of one quench cycle of a "
                                "stiffening stage (velocities zeroed, then these steps, one "
                                "compiled chunk that Ctrl-C and SIGTERM wait for)")
    quench_cycles: int = setting(2, lo=1, doc="quench cycles per stiffening stage (twice as "
                                 "many at the target moduli)")


@dataclasses.dataclass(frozen=True)
class GasSection(Section):
    NAME: ClassVar[str] = "gas"
    enabled: bool = setting(True, doc="false = dry run: deposition only, no gas phase, no sweep")
    rho_g: float = _positive(defaults.RHO_G, "kg/m^3", "gas density (the paper's value, air at "
                             "20 C and 1 atm)")
    mu_g: float = _positive(defaults.MU_G, "Pa s", "gas viscosity; the paper does not state "
                            "it: air at 20 C")
    kernel: str = setting(defaults.MAPPING_KERNEL, choices=choices.mapping_kernels,
                          doc="sphere-grid mapping kernel for porosity, interpolation and force "
                          "spreading: trilinear cloud-in-cell (8 nodes) or triangular-shaped "
                          "cloud (27 nodes, smoother)")
    cfl: float = setting(defaults.GAS_CFL, lo=0.0, lo_open=True, hi=1.0,
                         doc="CFL number of the gas step (advective and viscous limits)")
    advection_damping: float = setting(
        defaults.ADVECTION_DAMPING, lo=0.0, hi=1.0,
        doc="kappa of the grid-scale (fourth-difference) dissipation added to the central "
        "advection where the gas is dilute (face porosity above 0.9: the freeboard): 1 = that "
        "of a third-order upwind scheme, 0 = central alone (the setting the trade table was "
        "measured with). Without it the freeboard's under-resolved shear layers (cell Reynolds "
        "~1e3) can grow until the step is unstable (a bonded AR 6 bed at 1.8 m/s went "
        "non-finite); with it every result of the accuracy study's sphere and AR 6 beds stayed "
        "within the seed-to-seed noise floor of the central scheme's (docs/gas.md, "
        "docs/accuracy.md)")
    dt: float = setting(0.0, unit="s", lo=0.0,
                        doc="explicit gas step instead; rounded down to a whole number of DEM "
                        "steps (refused below one DEM step); refused above the grid's stability limit (CFL 1 and the largest "
                        "stable viscous number at the sweep's largest gas speed), above half "
                        "`protocol.hold_time` and above `output.series_interval`; 0 = from "
                        "`gas.cfl`")
    frozen_bed: bool = setting(False, doc="true = the deposited bed is held fixed and only the "
                               "gas is solved (no DEM cost): gas through a packed bed")
    solid_volume_scale: float = _positive(
        1.0, "", "k_V: each sphere deposits k_V V_s of solid volume in the porosity mapping, "
        "eps = max(1 - k_V phi, 0.2) on every cell and face; 1 = its own volume (a porosity "
        "knob, fitted by `fibrejax calibrate`; docs/calibration.md)")
    porosity_scale: float = _positive(
        1.0, "", "s: the porosity the drag sees at each sphere (eqs 2.13, 2.17-2.20) becomes "
        "min(max(s eps_s + delta, 0.2), 1); the gas's own porosity is unchanged; 1 = "
        "unchanged (a porosity knob)")
    porosity_offset: float = setting(
        0.0, lo=-1.0, hi=1.0, lo_open=True, hi_open=True,
        doc="delta of `gas.porosity_scale`'s formula; 0 = unchanged (a porosity knob)")


@dataclasses.dataclass(frozen=True)
class DragSection(Section):
    NAME: ClassVar[str] = "drag"
    law: str = setting(defaults.DRAG_LAW, choices=choices.drag_laws,
                       doc="drag law: Di Felice (1994), the paper's eqs 2.17-2.20; or Gidaspow "
                       "(1994): Ergun below eps = 0.8, Wen & Yu above; `\"ergun_wen_yu\"` is "
                       "another name for the same law")
    constants: Table = setting((), doc="constants of the drag law, an inline table such as "
                               "`{ c0 = 0.63 }`; the names are those of the law's parameters "
                               "(table below); constants not given take the law's defaults")

    # the names and ranges of the constants are the law's (its Params pytree, in the
    # engine): fibrejax.scene.names.check_names checks them where the scene is built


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
    hold_time: float = _positive(0.5, "s", "simulated time at each U, run as whole records of "
                                 "`output.series_interval` (at least two; a hold they lengthen "
                                 "by more than 1 % is warned of)")
    average_time: float = _positive(0.25, "s", "averaging window at the end of each hold (means "
                                    "and the pdfs of `results.h5`); at most `protocol.hold_time`, "
                                    "at least one record of `output.series_interval`")
    mode: str = setting("ascending", choices=("ascending", "independent"),
                        doc="each U continues from the bed of the previous U (ascending), or "
                        "starts again from the deposited bed (independent)")


def _modulus_cap(modulus: str, limit: str):
    return setting(0.0, unit="Pa", lo=0.0, doc=f"the simulation uses min(material.{modulus}, "
                   f"this): a softer modulus buys a step ~ {modulus}^(-1/2) where {limit} "
                   f"set it; 0 = the material's {modulus}")


@dataclasses.dataclass(frozen=True)
class FidelitySection(Section):
    NAME: ClassVar[str] = "fidelity"
    preset: str = setting("", choices=("", "paper", "balanced", "fast"),
                          doc="a measured trade of accuracy for speed (docs/accuracy.md, "
                          "fibrejax.config.presets): sets the keys it names that the file "
                          "does not set itself; \"\" = none, every key its own default")
    precision: str = setting("float32", choices=("float32", "float64"),
                             doc="floating-point precision of every array; the command line "
                             "runs a config at this precision, not at `FIBREJAX_PRECISION`'s "
                             "(that variable is for `import fibrejax` in Python; a run it "
                             "contradicts warns)")
    compensated_positions: bool = setting(
        True, doc="float32 only: every position stored as two float32 numbers x + x_lo "
        "(fibrejax/dem/integrate.py), so that contact overlaps and drifts far below the "
        "float32 spacing of the coordinate (7.5e-9 m at 0.12 m) are resolved as in float64; "
        "ignored in float64 and for rigid fibres; false = plain float32 positions")
    contact_modulus_cap: float = _modulus_cap("E_c", "the contacts (spheres, rigid and "
                                              "flexible fibres)")
    bond_modulus_cap: float = _modulus_cap("E_b", "eq 3.1 (stiff bonded fibres)")
    rigid_above: float = setting(
        0.0, unit="Pa", lo=0.0, doc="bonded fibres whose E_b (after bond_modulus_cap) is at "
        "least this run as rigid bodies (fibres.model = \"rigid\": no eq 3.1 step limit); "
        "0 = never")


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


POROSITY_KNOBS = ("solid_volume_scale", "porosity_scale", "porosity_offset")
"""The [gas] porosity knobs a calibration may fit besides the drag law's constants."""

POROSITY_KNOB_RANGES = {f.name: (meta_of(f).lo, meta_of(f).hi)
                        for f in dataclasses.fields(GasSection) if f.name in POROSITY_KNOBS}
"""(low, high) of each porosity knob, read from its [gas] setting: the one table of their
ranges (the calibration's bounds too; the drag constants' are their laws' Params)."""


@dataclasses.dataclass(frozen=True)
class CalibrationSection(Section):
    NAME: ClassVar[str] = "calibration"
    data: str = setting("", doc="target data: a CSV file (columns `U`, `pressure_drop`, "
                        "optional `uncertainty`, header line first) or an HDF5 file (datasets "
                        "`U`, `pressure_drop`, optional `uncertainty`, at the root or in "
                        "/summary; a fluidization's results.h5 gives `pressure_drop_plenum` "
                        "or `pressure_drop` as `calibration.pressure` says, its "
                        "`pressure_drop_std` is a fluctuation, not used), which replaces the "
                        "inline points; \"\" = the inline `calibration.velocities` and "
                        "`calibration.pressure_drop`")
    pressure: str = setting("plenum", choices=("plenum", "face"),
                            doc="which pressure drop the data are and the model gives: "
                            "\"plenum\" = from a plenum below the distributor (the inlet-face "
                            "pressure plus rho_g U^2 <1/eps_in - 1>, what a rig's manometer "
                            "reads and the fluidization job's plateau uses, results.h5's "
                            "/summary/pressure_drop_plenum); \"face\" = at the inlet face "
                            "(/summary/pressure_drop); both less the gas head")
    velocities: tuple[float, ...] = setting(
        (), unit="m/s", lo=0.0, lo_open=True, empty=True,
        doc="superficial gas velocities U of inline target data")
    pressure_drop: tuple[float, ...] = setting(
        (), unit="Pa", lo=0.0, lo_open=True, empty=True,
        doc="the bed's pressure drop at each U (the one `calibration.pressure` names, minus "
        "the outlet's, gas head excluded)")
    uncertainty: tuple[float, ...] = setting(
        (), unit="Pa", lo=0.0, lo_open=True, empty=True,
        doc="one standard deviation of each pressure drop; [] = equal relative weights (and "
        "standard errors scaled by the residual)")
    max_velocity: float = setting(0.0, unit="m/s", lo=0.0,
                                  doc="target points at larger U are left out (e.g. the "
                                  "fluidized points of a sweep); 0 = none left out")
    parameters: tuple[str, ...] = setting(
        ("c0", "c1"), doc="what is fitted: constants of `drag.law` (table below `[drag]`) "
        "and the [gas] porosity knobs `solid_volume_scale`, `porosity_scale`, "
        "`porosity_offset`; the others keep their configured values")
    lower: Table = setting((), doc="lower bounds of fitted parameters, e.g. `{ c0 = 0.3 }`; "
                           "intersected with the law's range")
    upper: Table = setting((), doc="upper bounds of fitted parameters; a parameter bounded on "
                           "both sides is fitted through a logistic map, one bounded below "
                           "only through a log, an unbounded one as it is")
    optimizer: str = setting("adam", choices=("adam", "lbfgs"),
                             doc="optax's Adam, or optax's L-BFGS direction with a "
                             "backtracking (Armijo) line search")
    steps: int = setting(200, lo=1, doc="maximum optimizer steps")
    learning_rate: float = _positive(0.05, "", "Adam's step size in the fitted coordinates "
                                     "(log for positive constants: 0.05 ~ 5 %); unused by "
                                     "lbfgs")
    tolerance: float = setting(1e-9, lo=0.0, doc="stop when a step lowers the loss by less "
                               "than this fraction of it (or the loss is 0)")
    bed: str = setting("deposit", doc="the frozen bed: \"deposit\" = deposited from this "
                       "config (`[deposition]`) and kept as `bed.h5` in the output folder; or "
                       "the path of a results.h5 or bed.h5 (its last deposition snapshot, else "
                       "its last fluidization snapshot) or of a checkpoint.h5 (the deposited "
                       "bed it holds)")
    beds: int = setting(1, lo=1, hi=64, doc="beds the fit is made on at once: with "
                        "`calibration.bed` = \"deposit\", this many deposited from the seeds "
                        "`scene.seed`, `scene.seed` + 1, ... (one batched deposition; kept as "
                        "`beds/seed_<seed>.h5` when more than one), the loss the mean over the "
                        "beds (one vmapped program), and the standard errors given with the "
                        "between-bed scatter of the packing beside the one-bed (noise only) "
                        "figure")
    bed_files: tuple[str, ...] = setting(
        (), empty=True, doc="the frozen beds of a fit on several beds, as files (results.h5, "
        "bed.h5 or checkpoint.h5 each, as `calibration.bed`; every bed with as many spheres): "
        "instead of `calibration.bed` and `calibration.beds`; [] = those")
    umf: float = setting(0.0, unit="m/s", lo=0.0,
                         doc="a measured minimum fluidization velocity fitted with the "
                         "pressure drops: the model's U_mf is where its frozen bed's pressure "
                         "drop (the one `calibration.pressure` names) reaches the buoyant "
                         "weight per area; needs `calibration.umf_uncertainty` and the "
                         "pressure drops' uncertainties; 0 = not fitted")
    umf_uncertainty: float = setting(0.0, unit="m/s", lo=0.0,
                                     doc="one standard deviation of `calibration.umf`")
    steady_tolerance: float = setting(
        0.0, lo=0.0, hi=0.01, doc="the gas counts as steady when one gas step changes no "
        "velocity by more than this times U (and no pressure by more than this times the "
        "inlet pressure); 0 = 1e-7 in float64, 1e-4 in float32")
    max_gas_steps: int = setting(3000, lo=1, doc="gas steps allowed to reach the steady state "
                                 "at each U")
    cfl: float = setting(0.9, lo=0.0, lo_open=True, hi=1.0,
                         doc="CFL number of the gas steps towards the steady state (which "
                         "does not depend on it; larger = fewer steps)")

    def check(self) -> None:
        n = len(self.velocities)
        if len(self.pressure_drop) != n:
            raise ConfigError("calibration.pressure_drop", f"needs one value per "
                              f"calibration.velocities entry ({n}), got "
                              f"{len(self.pressure_drop)}")
        if self.uncertainty and len(self.uncertainty) != n:
            raise ConfigError("calibration.uncertainty", f"needs one value per "
                              f"calibration.velocities entry ({n}) or none, got "
                              f"{len(self.uncertainty)}")
        for name, bounds in (("lower", self.lower), ("upper", self.upper)):
            for k, _ in bounds:
                if k not in self.parameters:
                    raise ConfigError(f"calibration.{name}.{k}", "bounds a parameter that is "
                                      f"not fitted; calibration.parameters = "
                                      f"{list(self.parameters)}")
        if self.bed_files and (self.bed != "deposit" or self.beds != 1):
            raise ConfigError("calibration.bed_files", "gives the beds as files: leave "
                              "calibration.bed (\"deposit\") and calibration.beds (1) unset")
        if self.beds > 1 and self.bed != "deposit":
            raise ConfigError("calibration.beds", f"deposits {self.beds} beds, but "
                              f"calibration.bed = {self.bed!r} reads one: set calibration.bed = "
                              "\"deposit\", or give the beds' files as calibration.bed_files")
        if self.umf > 0 and not self.umf_uncertainty > 0:
            raise ConfigError("calibration.umf_uncertainty", "must be > 0 when calibration.umf "
                              "is fitted (a joint fit weighs U_mf by its uncertainty)")
        if self.umf_uncertainty > 0 and not self.umf > 0:
            raise ConfigError("calibration.umf_uncertainty", "is given without calibration.umf")
        hi = dict(self.upper)
        for k, lo in self.lower:
            if k in hi and not lo < hi[k]:
                raise ConfigError(f"calibration.lower.{k}", f"must be below "
                                  f"calibration.upper.{k} = {hi[k]:g}, got {lo:g}")

    def check_with(self, cfg) -> None:
        """Rules that need another section, checked when a calibration starts (any law's
        config stays loadable with the default names): the fitted names against
        ``drag.law``."""
        allowed = tuple(choices.drag_law_constants(cfg.drag.law)) + POROSITY_KNOBS
        for name in self.parameters:
            if name not in allowed:
                raise ConfigError("calibration.parameters", f"{name!r} is not a constant of "
                                  f"drag law {cfg.drag.law!r} or a porosity knob; allowed: "
                                  f"{', '.join(allowed)}")
def ensemble_key_problem(key: str) -> str | None:
    """Why ``key`` cannot name an ensemble's ``vary``, by its form (None if it can): a key
    of a section (``section.key``), or a constant of a table (``drag.constants.<name>``).
    Which keys are traced parameters is derived from the parameter pytrees where the scene
    is built (:func:`fibrejax.scene.sweepable.check_vary`; the config imports no engine)."""
    if not key:
        return None
    section, _, rest = key.partition(".")
    name, _, constant = rest.partition(".")
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])} if section in SECTIONS \
        else {}
    if name not in fields or bool(constant) != (fields[name].type is Table) \
            or "." in constant:
        return ("not a key an ensemble can vary: expected section.key (e.g. material.E_b) "
                "or a law's constant (e.g. drag.constants.c0)")
    return None


def _ensemble_key(key: str):
    problem = ensemble_key_problem(key)
    return f"{key!r}: {problem}" if problem else None


@dataclasses.dataclass(frozen=True)
class EnsembleSection(Section):
    NAME: ClassVar[str] = "ensemble"
    vary: str = setting("", rule=_ensemble_key,
                        doc="the key that differs between the members of an ensemble "
                        "(`fibrejax sweep`, job `ensemble`): a leaf of the traced parameters "
                        "(checked where the scene is built, `fibrejax.scene.sweepable`): a "
                        "[material] key, `domain.gravity`, `gas.rho_g`, `gas.mu_g`, a law's "
                        "constant (`drag.constants.<name>`, `dem.normal_constants.<name>`), "
                        "`protocol.velocities` (one U per member: independent runs), or "
                        "`scene.seed` (the initial state); \"\" = no ensemble")
    values: tuple[float, ...] = setting((), empty=True,
                                        doc="its value in each member, one member per entry, "
                                        "in the key's own unit and range")
    devices: int = setting(0, lo=0, doc="devices the members are spread over (the member "
                           "axis sharded with jax.sharding); 0 = every device")

    def check(self) -> None:
        if self.vary and not self.values:
            raise ConfigError("ensemble.values", f"give the values of {self.vary} in the "
                              "members (one per member)")
        if self.values and not self.vary:
            raise ConfigError("ensemble.vary", "name the key the values are for")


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
    calibration: CalibrationSection = _section(CalibrationSection)
    ensemble: EnsembleSection = _section(EnsembleSection)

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
